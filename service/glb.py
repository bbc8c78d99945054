"""Mesh (PLY) → GLB (binary glTF 2.0) conversion with vertex normals and colours, cached on disk.

Vertex colours (a PLY's ``red green blue``, e.g. ``task=fit_images``' ``mesh.ply``) become the
glTF attribute ``COLOR_0`` (normalised unsigned bytes, RGBA with alpha 255 unless the file has one).
The PLY holds sRGB values, the colour space of the images they were learnt from; glTF defines
``COLOR_0`` as linear, so they are decoded from sRGB on the way (any glTF viewer then shows them
as the images did).

trimesh is imported on the first conversion only, so the service starts fast.
"""
from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path

from sdfrecon.records.atomic import atomic_file

CACHE_VERSION = "3"  # bump to invalidate every cached GLB when the conversion changes


class MeshConversionError(ValueError):
    """A mesh file that cannot be read or converted."""


def srgb_to_linear(c):
    """sRGB-encoded values in [0, 1] (a numpy array) → linear (IEC 61966-2-1), elementwise."""
    import numpy as np

    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def mesh_to_glb(src: str | os.PathLike) -> bytes:
    """Return the GLB bytes of the mesh file ``src`` (PLY, OBJ or STL), with per-vertex normals
    (from the file, else area-weighted face normals) and per-vertex colours (``COLOR_0``) if the
    file has them.

    A mesh without faces becomes a point cloud (its colours kept). Raises MeshConversionError if
    ``src`` is not a readable mesh.
    """
    import numpy as np
    import trimesh
    from trimesh.exchange.gltf import export_glb

    file_type = Path(src).suffix.lstrip(".").lower() or "ply"
    try:
        geom = trimesh.load(str(src), file_type=file_type, process=False)
    except Exception as e:  # trimesh raises many types for a bad file
        raise MeshConversionError(f"{Path(src).name}: not a readable PLY mesh ({e})") from e
    if isinstance(geom, trimesh.Scene):
        geom = geom.to_geometry() if hasattr(geom, "to_geometry") else geom.dump(concatenate=True)
    if getattr(geom, "visual", None) is not None and geom.visual.kind == "vertex":
        c = np.asarray(geom.visual.vertex_colors, dtype=np.float64)
        if c.ndim == 2 and c.shape[1] >= 3:  # a PLY without faces (a point cloud) may have none
            c[:, :3] = 255.0 * srgb_to_linear(c[:, :3] / 255.0)
            geom.visual.vertex_colors = np.rint(c).astype(np.uint8)
    if isinstance(geom, trimesh.Trimesh):
        if len(geom.faces) == 0:
            colors = geom.visual.vertex_colors if geom.visual.kind == "vertex" else None
            geom = trimesh.PointCloud(geom.vertices, colors=colors)
        else:
            _ = geom.vertex_normals  # computed (area-weighted) unless the file had them
    elif not isinstance(geom, trimesh.PointCloud):
        raise MeshConversionError(f"{Path(src).name}: unsupported geometry {type(geom).__name__}")
    if len(geom.vertices) == 0:
        raise MeshConversionError(f"{Path(src).name}: the mesh has no vertices")
    try:
        return export_glb(trimesh.Scene(geom), include_normals=True)
    except Exception as e:
        raise MeshConversionError(f"{Path(src).name}: GLB export failed ({e})") from e


class GlbCache:
    """GLB conversions of PLY files, cached in ``cache_dir`` by the source file's identity.

    A cached file is named by a hash of the source's real path, size and mtime, so an edited
    mesh is converted again; concurrent requests for the same mesh convert it once.
    """

    def __init__(self, cache_dir: str | os.PathLike):
        self.dir = Path(cache_dir)
        self.conversions = 0  # conversions done by this process (for tests and logs)
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()

    def key_for(self, src: Path) -> str:
        """Return the cache key of the current version of ``src``."""
        st = os.stat(src)
        ident = f"{os.path.realpath(src)}|{st.st_size}|{st.st_mtime_ns}|{CACHE_VERSION}"
        return hashlib.sha256(ident.encode()).hexdigest()[:32]

    def get(self, src: Path) -> Path:
        """Return the path of the cached GLB of ``src``, converting it first if needed."""
        key = self.key_for(src)
        out = self.dir / f"{key}.glb"
        if out.is_file():
            return out
        with self._guard:
            lock = self._locks.setdefault(key, threading.Lock())
        with lock:
            if out.is_file():
                return out
            data = mesh_to_glb(src)
            self.dir.mkdir(parents=True, exist_ok=True)
            with atomic_file(out) as f:
                f.write(data)
            self.conversions += 1
        with self._guard:
            self._locks.pop(key, None)
        return out
