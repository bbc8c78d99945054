"""``dataset=scan``'s file: a simulated scan of a mesh, written once and read back as a user's.

:func:`scan_file` returns the path of the scan file of a :class:`~sdfrecon.data.points_settings.ScanSettings`
and a seed, scanning the mesh (:func:`~sdfrecon.data.scan_capture.simulate_scan`) only when no
file of the same key exists. The key is a SHA-256 of the mesh's vertex and face bytes, every
scan option, the cameras and the seed; the file is ``<name>-<key>.<format>`` under ``cache_dir``
(default ``~/.cache/sdfrecon/scans``) with a ``.json`` beside it (what the scan holds per view).
Both are written atomically, so an interrupted scan leaves no file.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from sdfrecon.data.points_settings import ScanSettings
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.records.atomic import atomic_write_json

DEFAULT_SCAN_DIR = Path("~/.cache/sdfrecon/scans")
SCAN_VERSION = 1


def scan_key(s: ScanSettings, mesh: Mesh, seed: int) -> str:
    """The cache key (hex) of a scan of ``mesh`` by settings ``s`` with noise seed ``seed``."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    opts = {"version": SCAN_VERSION, "camera": vars(s.camera), "noise": s.noise, "up": list(s.up),
            "max_incidence_deg": s.max_incidence_deg, "origins": s.origins, "format": s.format, "seed": int(seed)}
    h.update(json.dumps(opts, sort_keys=True, default=str).encode())
    return h.hexdigest()


def scan_file(s: ScanSettings, mesh: Mesh, seed: int) -> Path:
    """The scan file of ``mesh`` (world units) by ``s``, simulated and written if not cached."""
    from sdfrecon.data.mesh_views import bounding_sphere, mesh_view_cameras
    from sdfrecon.data.scan_capture import simulate_scan
    from sdfrecon.data.scan_io import write_scan

    name = (s.name or "scan").replace("/", "_")
    root = Path(s.cache_dir if s.cache_dir is not None else DEFAULT_SCAN_DIR).expanduser()
    path = root / f"{name}-{scan_key(s, mesh, seed)[:20]}.{s.format}"
    if path.is_file():
        return path
    center, half = bounding_sphere(mesh)
    cams = mesh_view_cameras(s.camera, center, half, s.up)
    scan, stats = simulate_scan(mesh, cams, s.noise, seed, s.max_incidence_deg)
    root.mkdir(parents=True, exist_ok=True)
    atomic_write_json(path.with_suffix(".json"), {
        "points": stats.points, "points_per_view": list(stats.points_per_view), "pixels_hit": stats.pixels_hit,
        "grazing_dropped": stats.grazing_dropped, "unrefined_dropped": stats.unrefined_dropped,
        "noise_frac": s.noise, "sensors": [c.center.tolist() for c in cams]})
    write_scan(path, scan.points, origins=scan.origins if s.origins else None)
    return path
