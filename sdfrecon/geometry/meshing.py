"""Marching cubes over an SDF, coarse to fine: blocks no surface can cross are never refined.

The SDF is first evaluated at the centre of each block of ``block``³ voxels. A block whose
centre distance exceeds ``skip_factor`` × its half-diagonal holds no surface (an SDF changes by
at most the distance moved; ``skip_factor`` > 1 leaves room for a learnt SDF whose gradient norm
exceeds 1 in places). Such a block is filled with its centre value, which has the right sign
everywhere inside it, and only the remaining blocks are evaluated voxel by voxel, in chunks.
Marching cubes (scikit-image) then runs only over the evaluated blocks.

A part thinner than a grid cell can fall between the grid points and vanish from the mesh (a wing
with holes, a rod cut in pieces). :func:`part_thickness` probes how thick the solid is behind given
surface points (the data of a points fit) and :func:`resolution_for` picks the resolution that puts
``cells_across`` cells across the thinnest part.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError, SdfreconError
from sdfrecon.geometry.mesh import Mesh


class MeshingError(SdfreconError):
    """Marching cubes found no surface (the SDF has no zero crossing in the box)."""


@dataclass
class MeshingStats:
    """What extraction cost: grid points evaluated (of the total) and seconds; what it filled."""

    resolution: int
    evaluated_points: int
    total_points: int
    seconds: float
    cavities_filled: int = 0  # closed bubbles inside the solid made solid (``fill_cavities``)

    @property
    def evaluated_fraction(self) -> float:
        return self.evaluated_points / max(self.total_points, 1)


@torch.no_grad()
def _evaluate(sdf: Callable[[Tensor], Tensor], pts: np.ndarray, device: torch.device, chunk: int) -> np.ndarray:
    out = np.empty(len(pts), dtype=np.float32)
    for s in range(0, len(pts), chunk):
        p = torch.as_tensor(pts[s:s + chunk], dtype=torch.float32, device=device)
        out[s:s + chunk] = sdf(p).float().cpu().numpy()
    return out


def extract_mesh(sdf: Callable[[Tensor], Tensor], resolution: int = 256,
                 lo: Sequence[float] = (-1.0, -1.0, -1.0), hi: Sequence[float] = (1.0, 1.0, 1.0),
                 block: int = 8, skip_factor: float = 1.5, chunk: int = 65536,
                 device: torch.device | str = "cpu", largest_component: bool = False,
                 level: float = 0.0, fill_cavities: bool = False) -> tuple[Mesh, MeshingStats]:
    """Return the ``level`` isosurface of ``sdf`` in the box [lo, hi] sampled by ``resolution``
    points per axis, and extraction statistics. The mesh is in the coordinates ``sdf`` takes
    (vertices (V, 3), faces (F, 3) with outward winding, unit normals pointing to increasing
    SDF). With ``fill_cavities`` the regions of positive distance that the box's outside cannot
    reach (closed bubbles inside the solid: :func:`_fill_cavities`) are meshed as solid. Raises
    :class:`MeshingError` when no surface crosses the box."""
    if isinstance(resolution, bool) or not isinstance(resolution, int) or resolution < 8:
        raise ConfigError("mesh.resolution", f"must be an integer ≥ 8, got {resolution!r}")
    if int(block) < 1:
        raise ConfigError("mesh.block", f"must be a positive integer, got {block!r}")
    if not skip_factor >= 1.0:
        raise ConfigError("mesh.skip_factor", f"must be ≥ 1 (1 is exact for a true SDF), got {skip_factor!r}")
    from skimage.measure import marching_cubes

    t0 = time.perf_counter()
    device = torch.device(device)
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    if lo_a.shape != (3,) or hi_a.shape != (3,) or not (hi_a > lo_a).all():
        raise ConfigError("mesh.box", f"expected lo < hi (3-vectors), got {lo!r}, {hi!r}")
    n = int(resolution)
    axes = [np.linspace(lo_a[i], hi_a[i], n) for i in range(3)]
    step = (hi_a - lo_a) / (n - 1)
    b = int(block)
    nb = math.ceil((n - 1) / b)
    # coarse pass: block centres
    centers_idx = (np.arange(nb) * b + np.minimum(b, (n - 1) - np.arange(nb) * b) / 2.0)
    cc = [lo_a[i] + centers_idx * step[i] for i in range(3)]
    gx, gy, gz = np.meshgrid(*cc, indexing="ij")
    dc = _evaluate(sdf, np.stack([gx, gy, gz], -1).reshape(-1, 3), device, chunk).reshape(nb, nb, nb) - level
    half_diag = 0.5 * float(np.linalg.norm(step * b))
    active_blocks = np.abs(dc) <= skip_factor * half_diag
    # fine pass: grid points of active blocks (a point on a block face belongs to both blocks)
    i = np.arange(n)
    own = np.minimum(i // b, nb - 1)
    prev = np.clip((i - 1) // b, 0, nb - 1)
    active = np.zeros((n, n, n), dtype=bool)
    for ax_ in (own, prev):
        for ay_ in (own, prev):
            for az_ in (own, prev):
                active |= active_blocks[np.ix_(ax_, ay_, az_)]
    vol = dc[np.ix_(own, own, own)].astype(np.float32)
    idx = np.nonzero(active)
    n_eval = int(len(idx[0]))
    if n_eval:
        pts = np.stack([axes[0][idx[0]], axes[1][idx[1]], axes[2][idx[2]]], -1)
        vol[idx] = _evaluate(sdf, pts, device, chunk) - level
    if n_eval == 0 or not (vol.min() < 0 < vol.max()):
        raise MeshingError(
            f"no surface in the box {lo_a.tolist()}–{hi_a.tolist()}: the SDF ranges over "
            f"[{float(vol.min()):.4g}, {float(vol.max()):.4g}] with no zero crossing")
    if not np.isfinite(vol).all():
        raise MeshingError(f"the SDF is NaN or Inf at {int((~np.isfinite(vol)).sum())} grid points")
    cavities = 0
    if fill_cavities:
        cavities = _fill_cavities(vol)
    try:
        verts, faces, normals, _ = marching_cubes(vol, level=0.0, spacing=tuple(step),
                                                  gradient_direction="ascent", mask=active)
    except (ValueError, RuntimeError) as e:
        raise MeshingError(f"marching cubes failed: {e}") from e
    if len(faces) == 0:
        raise MeshingError("marching cubes found no surface (the zero crossing lies outside evaluated blocks)")
    # scikit-image's normals point down the gradient whatever gradient_direction says (that sets
    # the winding only); an SDF's outward normal is its gradient
    mesh = Mesh(verts.astype(np.float64) + lo_a, faces.astype(np.int64), -normals.astype(np.float64))
    mesh = _orient_outward(mesh)
    if largest_component:
        mesh = mesh.largest_component()
    return mesh, MeshingStats(n, n_eval, n ** 3, time.perf_counter() - t0, cavities)


def extract_tiled(sdf: Callable[[Tensor], Tensor], resolution: int, lo: Sequence[float], hi: Sequence[float],
                  tile: int = 256, block: int = 8, skip_factor: float = 1.5, device: torch.device | str = "cpu",
                  level: float = 0.0, fill_cavities: bool = False, progress: Callable | None = None
                  ) -> tuple[Mesh, MeshingStats]:
    """:func:`extract_mesh` over the box [lo, hi] (a cube) at ``resolution`` points per axis, in
    tiles of ``tile`` cells a side, so memory is bounded by one tile's grid (``(tile + 1)³``
    float32 and booleans, about 90 MB at 256) and the mesh, not by ``resolution³`` (1024³: 4 GiB
    of float32 alone). One tile when ``resolution − 1 ≤ tile``: exactly :func:`extract_mesh`.

    Tiles share the grid planes between them and the grid's global block alignment (``tile`` a
    multiple of ``block``), so a vertex on a shared plane is interpolated from the same two exact
    values on both sides; such vertices are welded (positions equal to 10⁻⁶ of a cell). The last
    tile along an axis reaches beyond ``hi``; faces with a vertex beyond it are dropped, so the
    mesh covers the same box. ``fill_cavities`` fills the bubbles that lie within one tile (a
    positive region touching no tile face is enclosed by the solid: a cavity of the whole grid
    too); bubbles across tiles stay. ``progress(iterable, total=…)`` wraps the tile loop (a bar).
    Raises :class:`MeshingError` when no tile holds a surface."""
    n = int(resolution)
    if isinstance(resolution, bool) or not isinstance(resolution, int) or n < 8:
        raise ConfigError("mesh.resolution", f"must be an integer ≥ 8, got {resolution!r}")
    if int(tile) < 1 or int(tile) % int(block):
        raise ConfigError("mesh.tile", f"must be a positive multiple of the block ({block}), got {tile!r}")
    if n - 1 <= int(tile):
        return extract_mesh(sdf, n, lo, hi, block=block, skip_factor=skip_factor, device=device, level=level,
                            fill_cavities=fill_cavities)
    t0 = time.perf_counter()
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    step = (hi_a - lo_a) / (n - 1)
    t = int(tile)
    k = math.ceil((n - 1) / t)
    corners = [(i, j, m) for i in range(k) for j in range(k) for m in range(k)]
    verts, faces, normals = [], [], []
    offset, evaluated, filled = 0, 0, 0
    for c in (progress(corners, total=len(corners)) if progress else corners):
        t_lo = lo_a + np.asarray(c) * t * step
        try:
            m, st = extract_mesh(sdf, t + 1, t_lo, t_lo + t * step, block=block, skip_factor=skip_factor,
                                 device=device, level=level, fill_cavities=fill_cavities)
        except MeshingError:
            continue  # no surface in this tile
        evaluated += st.evaluated_points
        filled += st.cavities_filled
        verts.append(m.vertices)
        faces.append(m.faces + offset)
        normals.append(m.normals)
        offset += m.n_vertices
    if not verts:
        raise MeshingError(f"no surface in the box {lo_a.tolist()}–{hi_a.tolist()} at level {level:g}")
    v, f, nv = np.concatenate(verts), np.concatenate(faces), np.concatenate(normals)
    # weld the copies of vertices on shared tile planes
    key = np.round((v - lo_a) / (step * 1e-6)).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    v, nv, f = v[first], nv[first], inv.reshape(-1)[f]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    inside = (v <= hi_a + 1e-9 * step).all(1)
    mesh = Mesh(v, f, nv).subset_faces(inside[f].all(1))
    if mesh.n_faces == 0:
        raise MeshingError(f"no surface in the box {lo_a.tolist()}–{hi_a.tolist()} at level {level:g}")
    return mesh, MeshingStats(n, evaluated, n ** 3, time.perf_counter() - t0, filled)


def _fill_cavities(vol: np.ndarray) -> int:
    """Make the cavities of ``vol`` (R, R, R) solid in place and return how many there were.

    A cavity is a 6-connected region of positive distance that touches no face of the box: a
    bubble closed inside the solid. No camera sees it, so images neither make nor forbid it;
    volume rendering leaves the field behind an opaque surface unconstrained, and a learnt SDF
    grows such bubbles under its skin (each one a component of the mesh and a patch of surface
    a cell or two below the true one). Their values become −|d| (at least a tiny negative), so
    marching cubes finds no surface there. Nothing is filled when no positive region touches the
    box (no outside to tell a cavity by)."""
    from scipy import ndimage

    labels, n = ndimage.label(vol > 0)
    if n <= 1:
        return 0
    faces = np.concatenate([labels[[0, -1]].ravel(), labels[:, [0, -1]].ravel(), labels[:, :, [0, -1]].ravel()])
    outside = np.unique(faces[faces > 0])
    if not outside.size:
        return 0
    cavity = ~np.isin(labels, outside) & (labels > 0)
    vol[cavity] = -np.maximum(np.abs(vol[cavity]), 1e-6)
    return int(n - outside.size)


def part_thickness(sdf: Callable[[Tensor], Tensor], points: Tensor, max_depth: float, n_probe: int = 64,
                   chunk: int = 4096) -> np.ndarray:
    """The thickness (N,) of the solid behind each surface point (N, 3) of ``sdf``, in its units.

    From each point p, with n = ∇f(p)/‖∇f(p)‖ (outward), f is sampled at p − s·n for ``n_probe``
    depths s in (0, ``max_depth``]; the thickness is the depth at which f, negative inside, turns
    non-negative again (the far face, linearly interpolated). ``inf``: the solid is thicker than
    ``max_depth`` there; ``nan``: no interior behind the point (an open sheet, or a point off the
    surface)."""
    depths = torch.linspace(0.0, float(max_depth), int(n_probe) + 1, device=points.device)[1:]
    out = np.empty(len(points), dtype=np.float64)
    for s in range(0, len(points), chunk):
        p = points[s:s + chunk].detach()
        with torch.enable_grad():
            x = p.clone().requires_grad_(True)
            d = sdf(x)
            (g,) = torch.autograd.grad(d.sum(), x)
        n = g / g.norm(dim=-1, keepdim=True).clamp_min(1e-12)
        with torch.no_grad():
            q = p[:, None, :] - depths[None, :, None] * n[:, None, :]          # (M, K, 3)
            f = sdf(q.reshape(-1, 3)).reshape(len(p), -1).double().cpu().numpy()  # (M, K)
        dk = depths.double().cpu().numpy()
        neg = f < 0
        entered = neg.any(1)
        first_in = np.argmax(neg, 1)                        # the first depth inside
        after = np.arange(f.shape[1])[None] > first_in[:, None]
        out_again = (f >= 0) & after
        exits = out_again.any(1)
        k = np.argmax(out_again, 1)                         # the first depth outside again
        f0, f1 = f[np.arange(len(p)), np.maximum(k - 1, 0)], f[np.arange(len(p)), k]
        s0, s1 = dk[np.maximum(k - 1, 0)], dk[k]
        t = s0 + (s1 - s0) * (-f0) / np.maximum(f1 - f0, 1e-12)  # the zero crossing between them
        out[s:s + chunk] = np.where(~entered, np.nan, np.where(exits, t, np.inf))
    return out


def resolution_for(thickness: float, lo: Sequence[float], hi: Sequence[float], cells_across: float,
                   base: int, max_resolution: int) -> int:
    """The grid resolution (points per axis) over the box [lo, hi] whose cells fit ``cells_across``
    times across a part ``thickness`` thick, at least ``base`` and at most ``max_resolution``."""
    if not np.isfinite(thickness) or thickness <= 0 or cells_across <= 0:
        return int(base)
    extent = float(np.max(np.asarray(hi, dtype=np.float64) - np.asarray(lo, dtype=np.float64)))
    need = int(math.ceil(extent * float(cells_across) / float(thickness))) + 1
    return int(min(max(need, int(base)), int(max_resolution)))


def _orient_outward(mesh: Mesh) -> Mesh:
    """Flip the winding if the face normals disagree with the (outward) vertex normals."""
    if mesh.normals is None or mesh.n_faces == 0:
        return mesh
    fn = mesh.face_normals()
    vn = mesh.normals[mesh.faces].mean(1)
    if float((fn * vn).sum(1).mean()) < 0:
        return Mesh(mesh.vertices, mesh.faces[:, ::-1].copy(), mesh.normals)
    return mesh
