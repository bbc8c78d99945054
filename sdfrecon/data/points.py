"""Point-cloud datasets for fitting a neural SDF: ``bunny``, ``mesh``, ``scene`` and ``points``.

Every loader returns a :class:`PointCloud` in the input's *original* coordinates, with a training
set, a held-out set for evaluation, optional normals and whatever ground truth exists (a mesh, or
an analytic SDF). :class:`Normalization` maps original coordinates into the network's working box
([-1, 1]³, the shape filling ``box_fill`` of it) and back; tasks record it and report every output
in original coordinates.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.root import resolve_path
from sdfrecon.data.kinds import MIN_POINTS, as_settings
from sdfrecon.data.points_settings import (MeshPointsSettings, PointDatasetSettings, PointFileSettings,
                                           ScenePointsSettings)
from sdfrecon.geometry.mesh import Mesh, load_mesh

POINT_SUFFIXES = (".npy", ".npz", ".ply", ".xyz", ".txt")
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
    in original coordinates. ``gt_sdf`` maps original points (K, 3) to exact signed distances."""

    name: str
    points: np.ndarray
    normals: np.ndarray | None = None
    held_out: np.ndarray | None = None
    held_out_normals: np.ndarray | None = None
    gt_mesh: Mesh | None = None
    gt_sdf: Callable[[np.ndarray], np.ndarray] | None = field(default=None, repr=False)
    source: str = ""

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal of the ground truth (mesh, else all points)."""
        if self.gt_mesh is not None:
            return self.gt_mesh.bbox_diagonal()
        pts = self.points if self.held_out is None else np.vstack([self.points, self.held_out])
        return float(np.linalg.norm(pts.max(0) - pts.min(0)))


def _check_points(arr: Any, where: str) -> np.ndarray:
    """Validate an (N, 3) or (N, 6) array of finite numbers; return float64."""
    a = np.asarray(arr)
    if a.dtype.kind not in "fiu":
        raise ConfigError(where, f"expected numeric points, got dtype {a.dtype}")
    if a.size == 0:
        raise ConfigError(where, f"the point set is empty (an array of shape {a.shape})")
    if a.ndim != 2 or a.shape[1] not in (3, 6):
        raise ConfigError(where, f"expected an array of shape (N, 3) or (N, 6), got {a.shape}")
    if a.shape[0] < MIN_POINTS:
        raise ConfigError(where, f"only {a.shape[0]} points; at least {MIN_POINTS} are needed")
    a = a.astype(np.float64)
    bad = ~np.isfinite(a).all(1)
    if bad.any():
        raise ConfigError(where, f"{int(bad.sum())} point(s) contain NaN or Inf (first at row {int(np.argmax(bad))})")
    if float(np.ptp(a[:, :3], axis=0).max()) <= 0:
        raise ConfigError(where, "all points coincide")
    return a


def _resolve(path: Any, field_name: str = "dataset.path") -> Path:
    if path is None or str(path) == "":
        raise ConfigError(field_name, "no file given")
    p = resolve_path(path)
    if not p.is_file():
        raise ConfigError(field_name, f"{p}: file not found")
    return p


def read_points(path: str | Path, key: str | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Read raw points (and normals if present) from .npy, .npz, .ply, .xyz/.txt.

    Returns ``(points (N, 3), normals (N, 3) or None)``; raises ConfigError naming the file.
    """
    p = Path(path)
    suf = p.suffix.lower()
    where = f"{p}"
    normals = None
    try:
        if suf == ".npy":
            arr = np.load(p, allow_pickle=False)
        elif suf == ".npz":
            with np.load(p, allow_pickle=False) as z:
                keys = list(z.keys())
                k = key or next((c for c in ("points", "verts", "vertices", "xyz") if c in keys), None)
                if k is None or k not in keys:
                    raise ConfigError("dataset.key", f"{p}: no array {key or 'points/verts'!r}; "
                                      f"the file holds {keys}")
                where = f"{p}[{k!r}]"
                arr = z[k]
                if "normals" in keys:
                    normals = _check_points(z["normals"], f"{p}['normals']")[:, :3]
        elif suf == ".ply":
            import pyvista as pv
            poly = pv.read(str(p))
            arr = np.asarray(poly.points)
            for name in ("Normals", "normals"):
                if name in poly.point_data:
                    normals = np.asarray(poly.point_data[name], dtype=np.float64)
        elif suf in (".xyz", ".txt"):
            with warnings.catch_warnings():  # an empty file: our error says so, not numpy's warning
                warnings.simplefilter("ignore", UserWarning)
                arr = np.loadtxt(p, ndmin=2)
        else:
            raise ConfigError("dataset.path", f"{p}: unsupported point file type {suf!r}; "
                              f"expected one of {POINT_SUFFIXES}")
    except ConfigError:
        raise
    except Exception as e:
        raise ConfigError("dataset.path", f"{p}: cannot read points ({type(e).__name__}: {e})") from e
    a = _check_points(arr, where)
    if a.shape[1] == 6:
        a, normals = a[:, :3], a[:, 3:]
    if normals is not None:
        if normals.shape != a.shape:
            raise ConfigError(where, f"normals have shape {normals.shape}, points {a.shape}")
        normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    return a, normals


def _split(points: np.ndarray, normals: np.ndarray | None, mode: str
           ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]:
    if mode == "alternate":  # the assignment trains on [::2]; the other half is held out
        tr, ho = slice(0, None, 2), slice(1, None, 2)
        return points[tr], None if normals is None else normals[tr], points[ho], \
            None if normals is None else normals[ho]
    return points, normals, points, normals  # none (the settings allow no other mode)


def load_point_cloud(cfg: Any, scene_cfg: Any = None, seed: int = 0) -> PointCloud:
    """Return the point cloud described by a ``dataset`` config (a dict, DictConfig or
    :class:`~sdfrecon.data.points_settings.PointDatasetSettings`; ``kind``: bunny | points | mesh |
    scene), its samples drawn with ``seed``. ``scene_cfg`` is the scene config used by
    ``kind: scene``."""
    s = as_settings(PointDatasetSettings, cfg)
    name = s.name if s.name is not None else s.kind  # type: ignore[attr-defined]
    rng = np.random.default_rng(int(seed))
    if isinstance(s, PointFileSettings):  # bunny, points
        path = _resolve(s.path)
        pts, nrm = read_points(path, s.key)
        tr, trn, ho, hon = _split(pts, nrm, s.split)
        if len(tr) < MIN_POINTS:
            raise ConfigError("dataset.split", f"{path}: only {len(tr)} training points after the split")
        return PointCloud(name, tr, trn, ho, hon, source=str(path))
    if isinstance(s, MeshPointsSettings):  # a mesh file, or procedural:<name> (sdfrecon.data.procedural)
        from sdfrecon.data.procedural import PREFIX, load_mesh_source

        spec = s.path
        if isinstance(spec, str) and spec.strip().startswith(PREFIX):
            mesh, path = load_mesh_source(spec, "dataset.path")
        else:
            path = _resolve(spec)
            if path.suffix.lower() not in MESH_SUFFIXES:
                raise ConfigError("dataset.path", f"{path}: unsupported mesh type {path.suffix!r}; "
                                  f"expected one of {MESH_SUFFIXES}")
            try:
                mesh = load_mesh(path)
            except (ValueError, FileNotFoundError) as e:
                raise ConfigError("dataset.path", str(e)) from e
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
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    k = int(min(max(k, 3), len(pts)))
    _, idx = cKDTree(pts).query(pts, k=k, workers=-1)
    nb = pts[idx] - pts[idx].mean(axis=1, keepdims=True)            # (N, k, 3) centred neighbourhoods
    _, vecs = np.linalg.eigh(np.einsum("nki,nkj->nij", nb, nb))     # ascending eigenvalues
    return vecs[:, :, 0].astype(np.float32)
