"""The visual hull of a capture's masks: the region no training camera sees as background.

A point of the scene lies in the object only if every camera that sees it finds it on the object's
silhouette; the **visual hull** — the intersection of the masks' back-projected cones — holds the
object whatever its shape, thin legs and separate parts included (only concavities that no
silhouette shows stay filled). It is what a capture has without ground truth, and it serves two
ends:

* **the start of a fit** (``task.train.start: hull``): the hull's signed distance, written into the
  SDF network as its fixed prior (:meth:`~sdfrecon.models.grid_sdf.EncodedSDF.set_prior`), so
  that a thin part exists at step 0 instead of having to be carved out of a sphere, which the
  photometric term cannot do once the part is a few pixels wide;
* **a bound** (:meth:`VisualHull.bounding_sphere`): the sphere around the hull, with a margin,
  where a benchmark must not take it from the true mesh.

Grid: ``resolution``³ vertices over the network's box [−1, 1]³ (world ``center + radius·x``),
indexed ``[i, j, k]`` along (x, y, z). A vertex is **carved** (outside) when at least
``min_votes`` cameras see it outside their mask (or every camera that sees it does, where fewer
see it), when fewer than ``min_seen`` of the cameras (a share) see it at all, or when it lies
outside the bounding sphere. ``min_seen`` matters at the edge of the frames: a point that only
cameras looking down on the object see lies in front of the object in each of them, and no
camera from the side is there to carve it; a part of the object seen by so few cameras is left
to training to grow. A mask pixel counts as object where its coverage exceeds ``threshold`` within
``dilate_px`` pixels (Chebyshev): soft edges and a leg one pixel wide survive, and a mask off by a
pixel does not carve the object. ``min_votes`` 2 lets no single bad mask cut a part away.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from scipy import ndimage
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.camera import Camera


@dataclass
class VisualHull:
    """``inside`` (R, R, R) bool over the vertices of [−1, 1]³ (network units, indexed along x, y,
    z), the world frame ``center`` (3,) and ``radius`` (world units per network unit), and
    ``n_views`` (the cameras that carved it)."""

    inside: np.ndarray
    center: np.ndarray
    radius: float
    n_views: int

    @property
    def resolution(self) -> int:
        return int(self.inside.shape[0])

    @property
    def spacing(self) -> float:
        """The vertex spacing in network units."""
        return 2.0 / (self.resolution - 1)

    @property
    def fraction(self) -> float:
        """The share of the grid's vertices inside the hull."""
        return float(self.inside.mean())

    def signed_distance(self) -> np.ndarray:
        """The hull's signed distance (R, R, R) float32 at the vertices, network units (negative
        inside), from Euclidean distance transforms: the surface halfway between an inside and an
        outside vertex, slopes of 1 away from it."""
        inside = self.inside
        if not inside.any():
            raise ConfigError("task.train.start", "the masks' visual hull is empty: no point of the bound is "
                              "inside every camera's mask (check the masks and the cameras' poses)")
        out_d = ndimage.distance_transform_edt(~inside)  # outside vertices: distance to the hull
        in_d = ndimage.distance_transform_edt(inside)    # inside vertices: distance to the outside
        d = np.where(inside, -(in_d - 0.5), out_d - 0.5) * self.spacing
        return d.astype(np.float32)

    def world_points(self) -> np.ndarray:
        """The inside vertices' world coordinates (M, 3)."""
        ii = np.argwhere(self.inside).astype(np.float64)
        return self.center + self.radius * (ii * self.spacing - 1.0)

    def bounding_sphere(self, margin: float = 1.15) -> tuple[np.ndarray, float]:
        """(centre (3,), radius) in world units: the sphere about the centre of the hull's box
        through its farthest inside vertex, widened by ``margin`` and by a vertex spacing (the hull
        is sampled at vertices)."""
        p = self.world_points()
        if not len(p):
            raise ConfigError("dataset.bound_margin", "the masks' visual hull is empty: no bound can be taken from it")
        c = 0.5 * (p.min(0) + p.max(0))
        r = float(np.linalg.norm(p - c, axis=1).max()) + self.spacing * self.radius
        return c, r * float(margin)


def _object_pixels(masks: Tensor, threshold: float, dilate_px: int) -> Tensor:
    """(N, H, W) bool: coverage above ``threshold`` within ``dilate_px`` pixels."""
    m = (masks.float() > threshold).float().unsqueeze(1)
    if dilate_px > 0:
        m = torch.nn.functional.max_pool2d(m, 2 * dilate_px + 1, stride=1, padding=dilate_px)
    return m.squeeze(1) > 0.5


@torch.no_grad()
def visual_hull(cameras: Sequence[Camera], masks: Tensor, center: Sequence[float] | Tensor, radius: float,
                resolution: int = 128, min_votes: int = 2, dilate_px: int = 1, threshold: float = 0.05,
                min_seen: float = 0.25, chunk: int = 1 << 18) -> VisualHull:
    """Carve the visual hull of ``masks`` (N, H, W) coverage in [0, 1] seen by ``cameras`` (N) over
    the ``resolution``³ vertices of the box about ``center`` (world) of half-size ``radius`` (see
    the module docstring for the rule). Runs on the CPU in float32: about a second for 60 views at
    128³ on 2 cores."""
    n = len(cameras)
    if n == 0 or masks is None or masks.shape[0] != n:
        raise ConfigError("task.train.start", f"the visual hull needs one mask per camera ({n} cameras, "
                          f"{None if masks is None else masks.shape[0]} masks)")
    if int(resolution) < 8:
        raise ConfigError("task.train.hull.resolution", f"must be ≥ 8, got {resolution!r}")
    r = int(resolution)
    c = torch.as_tensor(center, dtype=torch.float64).reshape(3)
    obj = _object_pixels(masks, threshold, int(dilate_px))
    lin = torch.linspace(-1.0, 1.0, r, dtype=torch.float64)
    gx, gy, gz = torch.meshgrid(lin, lin, lin, indexing="ij")
    net = torch.stack([gx, gy, gz], -1).reshape(-1, 3)
    in_sphere = net.norm(dim=-1) <= 1.0 + 1e-9
    idx = in_sphere.nonzero().squeeze(-1)
    world = (c + float(radius) * net[idx]).float()
    seen = torch.zeros(len(idx), dtype=torch.int32)
    out = torch.zeros(len(idx), dtype=torch.int32)
    for cam, ob in zip(cameras, obj):
        h, w = ob.shape
        w2c = torch.linalg.inv(cam.c2w).float()
        flat = ob.reshape(-1)
        for s in range(0, len(world), chunk):
            p = world[s:s + chunk] @ w2c[:3, :3].T + w2c[:3, 3]
            z = p[:, 2]
            front = z > 1e-6
            zs = torch.where(front, z, torch.ones_like(z))
            x, y = p[:, 0] / zs, p[:, 1] / zs
            if cam.distortion is not None:
                from sdfrecon.geometry.camera import distort
                x, y = distort(x, y, cam.distortion)
            u = torch.floor(cam.fx * x + cam.cx)
            v = torch.floor(cam.fy * y + cam.cy)
            vis = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            pix = (v.clamp(0, h - 1) * w + u.clamp(0, w - 1)).long()
            seen[s:s + chunk] += vis.int()
            out[s:s + chunk] += (vis & ~flat[pix]).int()
    carved = (seen < max(1.0, float(min_seen) * n)) | (out >= torch.clamp(seen, max=int(min_votes)))
    inside = torch.zeros(r ** 3, dtype=torch.bool)
    inside[idx] = ~carved
    return VisualHull(inside.reshape(r, r, r).numpy(), c.numpy(), float(radius), n)


def view_sphere(cameras: Sequence[Camera]) -> tuple[np.ndarray, float]:
    """The sphere every camera sees whole: its centre (3,) is the point nearest all optical axes
    (least squares), its radius the smallest over the cameras of distance × sin(half the narrower
    field of view) — what a capture aimed at one object tells of where the object is."""
    if not cameras:
        raise ConfigError("dataset", "no cameras to take a bound from")
    a = np.zeros((3, 3))
    b = np.zeros(3)
    axes = []
    for cam in cameras:
        c2w = cam.c2w.double().numpy()
        o, z = c2w[:3, 3], c2w[:3, 2] / np.linalg.norm(c2w[:3, 2])
        p = np.eye(3) - np.outer(z, z)  # projects onto the plane normal to the axis
        a += p
        b += p @ o
        axes.append((o, z))
    if np.linalg.matrix_rank(a) < 3:  # parallel axes (a single camera, a forward-facing rig): no point
        raise ConfigError("dataset.bound", "the cameras' optical axes do not meet: give the bound "
                          "(dataset.bound=truth or a layout's bound_center / bound_radius)")
    centre = np.linalg.solve(a, b)
    radius = np.inf
    for cam, (o, z) in zip(cameras, axes):
        depth = float(np.dot(centre - o, z))
        half = min(np.arctan(0.5 * cam.width / cam.fx), np.arctan(0.5 * cam.height / cam.fy))
        radius = min(radius, depth * np.sin(half))
    if not radius > 0:
        raise ConfigError("dataset.bound", "the point the cameras look at is behind one of them")
    return centre, float(radius)


def bound_from_views(cameras: Sequence[Camera], masks: Tensor | None, margin: float = 1.15,
                     resolution: int = 96) -> tuple[np.ndarray, float, str]:
    """A bounding sphere (centre (3,), radius, world units) from what a capture has: with
    ``masks``, the sphere about their visual hull (carved within :func:`view_sphere`: a capture
    aimed at an object has it whole in every view) widened by ``margin``; without, the :func:`view_sphere` itself. Returns also how it was
    found (``masks`` or ``cameras``)."""
    centre, radius = view_sphere(cameras)
    if masks is None:
        return centre, radius, "cameras"
    hull = visual_hull(cameras, masks, centre, radius, resolution=resolution)
    c, r = hull.bounding_sphere(margin)
    return c, r, "masks"
