"""COLMAP's camera models (https://colmap.github.io/cameras.html): their ids in the binary format,
their parameter counts, and the ones this project traces rays through (``SUPPORTED``: pinhole, and
radial-tangential distortion as :class:`~sdfrecon.geometry.camera.Camera` models it). Shared by the
model reader (:mod:`sdfrecon.data.colmap`) and structure-from-motion's options (:mod:`sdfrecon.data.sfm`),
which must not import each other's settings.
"""
from __future__ import annotations

#: model id → (name, number of parameters)
MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
          4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5),
          8: ("SIMPLE_RADIAL_FISHEYE", 4), 9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12)}
N_PARAMS = {name: n for name, n in MODELS.values()}
#: the models whose cameras the reader builds (rays through the distortion model)
SUPPORTED = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")
