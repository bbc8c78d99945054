"""Point-cloud datasets for fitting a neural SDF: ``bunny``, ``mesh``, ``scene`` and ``points``.

Every loader returns a :class:`PointCloud` in the input's *original* coordinates, with a training
set, a held-out set for evaluation, optional normals and whatever ground truth exists (a mesh, or
an analytic SDF). :class:`Normalization` maps original coordinates into the network's working box
([-1, 1]³, the shape filling ``box_fill`` of it) and back; tasks record it and report every output
in original coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.root import resolve_path
from sdfrecon.data.kinds import MIN_POINTS, as_settings
from sdfrecon.data.points_settings import (MeshPointsSettings, PointDatasetSettings, PointFileSettings,
                                           ScanSettings, ScenePointsSettings)
from sdfrecon.data.scan_io import SCAN_SUFFIXES, read_scan
from sdfrecon.geometry.mesh import Mesh, load_mesh

POINT_SUFFIXES = SCAN_SUFFIXES
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".vtk", ".vtp", ".off")


@dataclass
class Normalization:
    """``x_net = (x − center)·scale``; ``x = x_net / scale + center``."""

    center: np.ndarray
    scale: float

    @classmethod
    def fit(cls, points: np.ndarray, box_fill: float = 0.8) -> "Normalization":
        """Centre the bounding box of ``points`` and scale its largest half-extent to ``box_fill``."""
        lo, hi = points.min(0), points.max(0)
        half = float((hi - lo).max()) / 2
        return cls(((lo + hi) / 2).astype(np.float64), box_fill / max(half, 1e-12))

    def to_net(self, x: np.ndarray) -> np.ndarray:
        """Original → normalised coordinates."""
        return (np.asarray(x, dtype=np.float64) - self.center) * self.scale

    def to_original(self, x: np.ndarray) -> np.ndarray:
        """Normalised → original coordinates."""
        return np.asarray(x, dtype=np.float64) / self.scale + self.center

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly form, for run records and checkpoints."""
        return {"center": self.center.tolist(), "scale": self.scale,
                "formula": "x_net = (x - center) * scale"}


@dataclass
class PointCloud:
    """Training points (N, 3) with optional normals, held-out points (M, 3) and ground truth, all
    in original coordinates. ``gt_sdf`` maps original points (K, 3) to exact signed distances;
    ``origins`` (N, 3), where the data has them, the sensor position each training point was seen
    from (a scan: free space lies between the two)."""

    name: str
    points: np.ndarray
    normals: np.ndarray | None = None
    held_out: np.ndarray | None = None
    held_out_normals: np.ndarray | None = None
    gt_mesh: Mesh | None = None
    gt_sdf: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)
    source: str = ""
    origins: np.ndarray | None = field(default=None, repr=False)  # (N, 3): each training point's sensor

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal of the ground truth (mesh, else all points)."""
        if self.gt_mesh is not None:
            return self.gt_mesh.bbox_diagonal()
        pts = self.points if self.held_out is None else np.vstack([self.points, self.held_out])
        return float(np.linalg.norm(pts.max(0) - pts.min(0)))


def _resolve(path: Any, field_name: str = "dataset.path") -> Path:
    if path is None or str(path) == "":
        raise ConfigError(field_name, "no file given")
    p = resolve_path(path)
    if not p.is_file():
        raise ConfigError(field_name, f"{p}: file not found")
    return p


def read_points(path: str | Path, key: str | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Read raw points (N, 3) and their unit normals (N, 3) or None from any file
    :func:`~sdfrecon.data.scan_io.read_scan` reads; raises ConfigError naming the file."""
    scan = read_scan(path, key)
    return scan.points, scan.normals


def _split(mode: str) -> tuple[slice, slice]:
    """The training and held-out rows of a split ``mode``."""
    if mode == "alternate":  # the assignment trains on [::2]; the other half is held out
        return slice(0, None, 2), slice(1, None, 2)
    return slice(None), slice(None)  # none (the settings allow no other mode)


def load_mesh_spec(spec: Any, field_name: str = "dataset.path") -> tuple[Mesh, Path]:
    """The mesh of ``spec``: a mesh file (MESH_SUFFIXES) or ``procedural:<name>``
    (:mod:`sdfrecon.data.procedural`), and its path; a ConfigError naming ``field_name``."""
    from sdfrecon.data.procedural import PREFIX, load_mesh_source

    if isinstance(spec, str) and spec.strip().startswith(PREFIX):
        return load_mesh_source(spec, field_name)
    path = _resolve(spec, field_name)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ConfigError(field_name, f"{path}: unsupported mesh type {path.suffix!r}; expected one of {MESH_SUFFIXES}")
    try:
        return load_mesh(path), path
    except (ValueError, FileNotFoundError) as e:
        raise ConfigError(field_name, str(e)) from e


def load_point_cloud(cfg: Any, scene_cfg: Any = None, seed: int = 0) -> PointCloud:
    """Return the point cloud described by a ``dataset`` config (a dict, DictConfig or
    :class:`~sdfrecon.data.points_settings.PointDatasetSettings`; ``kind``: bunny | points | mesh |
    scene | scan), its samples (and a scan's noise) drawn with ``seed``. ``scene_cfg`` is the scene config used by
    ``kind: scene``."""
    s = as_settings(PointDatasetSettings, cfg)
    name = s.name if s.name is not None else s.kind  # type: ignore[attr-defined]
    rng = np.random.default_rng(int(seed))
    if isinstance(s, PointFileSettings):  # bunny, points
        path = _resolve(s.path)
        scan = read_scan(path, s.key, s.columns, s.sensor)
        tr, ho = _split(s.split)
        nrm, org = scan.normals, scan.origins
        if len(scan.points[tr]) < MIN_POINTS:
            raise ConfigError("dataset.split", f"{path}: only {len(scan.points[tr])} training points after the split")
        return PointCloud(name, scan.points[tr], None if nrm is None else nrm[tr], scan.points[ho],
                          None if nrm is None else nrm[ho], source=str(path),
                          origins=None if org is None else org[tr])
    if isinstance(s, ScanSettings):
        from sdfrecon.data.scan_dataset import scan_file

        mesh, _ = load_mesh_spec(s.path)
        path = scan_file(s, mesh, seed)
        scan = read_scan(path)
        ho, hon = mesh.sample(s.n_held_out, rng)
        return PointCloud(name, scan.points, scan.normals, ho, hon, gt_mesh=mesh, source=str(path), origins=scan.origins)
    if isinstance(s, MeshPointsSettings):  # a mesh file, or procedural:<name> (sdfrecon.data.procedural)
        mesh, path = load_mesh_spec(s.path)
        pts, nrm = mesh.sample(s.n_points, rng)
        ho, hon = mesh.sample(s.n_held_out, rng)
        return PointCloud(name, pts, nrm if s.use_normals else None, ho, hon, gt_mesh=mesh, source=str(path))
    return _scene_points(s, scene_cfg, rng, name)  # type: ignore[arg-type]


def _scene_points(s: ScenePointsSettings, scene_cfg: Any, rng: np.random.Generator, name: str) -> PointCloud:
    """Sample points on an analytic scene's surface by projecting random points along the SDF
    gradient (p ← p − d·∇d) until |d| < 1e-6; normals are the gradient there."""
    import torch

    from sdfrecon.scenes.build import build_scene

    if scene_cfg is None:
        raise ConfigError("scene", "dataset kind 'scene' needs a scene config")
    scene = build_scene(scene_cfg)
    c, r = scene.bound_center.numpy(), scene.bound_radius

    def sample(k: int) -> tuple[np.ndarray, np.ndarray]:
        out_p, out_n = [], []
        total = 0
        for _ in range(100):
            # candidates near the surface: uniform in the bounds, projected a few times
            p = torch.tensor(c + (rng.random((4 * k, 3)) * 2 - 1) * r, dtype=torch.float32)
            for _ in range(8):
                d = scene.sdf(p)
                g = scene.normals(p)
                p = p - d[:, None] * g
            d = scene.sdf(p).abs()
            ok = d < 1e-5
            out_p.append(p[ok].double().numpy())
            out_n.append(scene.normals(p[ok]).double().numpy())
            total += int(ok.sum())
            if total >= k:
                break
        pts, nrm = np.vstack(out_p)[:k], np.vstack(out_n)[:k]
        if len(pts) < k:
            raise ConfigError("dataset", f"could only place {len(pts)} of {k} points on scene {scene.name!r}")
        return pts, nrm

    pts, nrm = sample(s.n_points)
    ho, hon = sample(s.n_held_out)

    def gt_sdf(x: np.ndarray) -> np.ndarray:
        return scene.sdf(torch.as_tensor(x, dtype=torch.float32)).double().numpy()

    return PointCloud(name, pts, nrm if s.use_normals else None, ho, hon, gt_sdf=gt_sdf, source=f"scene:{scene.name}")


def estimate_normals(points: np.ndarray, k: int = 16) -> np.ndarray:
    """Unit normals (N, 3), up to sign, of points (N, 3): the direction of least variance of each
    point's ``k`` nearest neighbours (itself included; principal component analysis)."""
    return estimate_normals_and_planarity(points, k)[0]


def estimate_normals_and_planarity(points: np.ndarray, k: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """:func:`estimate_normals` (N, 3) and each neighbourhood's planarity (N,), 1 − λ₀/λ₁ ∈ [0, 1]
    (the least variance over the middle one): near 1 on a patch of surface; low on a line (a rod a
    few points across, whose least-variance direction is any around it) or where the noise
    outgrows the spacing, where the normal means nothing. Both float32."""
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    k = int(min(max(k, 3), len(pts)))
    _, idx = cKDTree(pts).query(pts, k=k, workers=-1)
    nb = pts[idx] - pts[idx].mean(axis=1, keepdims=True)            # (N, k, 3) centred neighbourhoods
    lam, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))   # ascending eigenvalues
    planar = 1.0 - np.maximum(lam[:, 0], 0.0) / np.maximum(lam[:, 1], 1e-30)
    return vecs[:, :, 0].astype(np.float32), np.clip(planar, 0.0, 1.0).astype(np.float32)
