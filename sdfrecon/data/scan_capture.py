"""Simulated depth scans of a mesh: what a depth sensor or a laser scanner gives a user.

:func:`simulate_scan` renders the mesh's depth buffer off-screen with VTK from each camera (a
:class:`~sdfrecon.geometry.camera.Camera`: OpenCV convention, world units), turns every pixel that
sees the mesh into a point on its ray, and adds what real scans have:

- **Only what the sensors see.** Nothing behind or underneath: the cameras' layout decides
  (``dataset.camera``: a Fibonacci spiral over a band of elevations, or a ring).
- **Noise along the view ray**: Gaussian, ``noise`` × the mesh's bounding-box diagonal (std).
- **Density falling with distance and incidence**: one point per pixel, so a far or oblique
  surface gets fewer; returns at more than ``max_incidence_deg`` from the surface normal are lost
  (sensors miss grazing returns).
- **The sensor origin of every point** (``ScanPoints.origins``), which readers of real scans get
  from a scan's pose (E57) or a per-point property (PLY); free space lies between the two.

Exactness. VTK's z-buffer places a point within about half a pixel of its pixel's ray (its
rasteriser's sample positions are not the pixel centres exactly). Each point is therefore
re-intersected with the mesh along the exact pixel ray (:meth:`Camera.rays`), in a short window
around the depth buffer's estimate, by a VTK cell locator: the noise-free point lies on the mesh
to rounding (tested). Pixels whose window holds no surface (silhouette edges) are dropped.

    python -m sdfrecon.data.scan_capture MESH OUT.ply --views 6 --noise 0.002   (a scan file)
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from sdfrecon.data.mesh_views import _check_camera, _plotter, _poly, bounding_sphere
from sdfrecon.data.scan_io import ScanPoints
from sdfrecon.data.settings import MeshRenderOptions
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.mesh import Mesh


@dataclass(frozen=True)
class ScanStats:
    """What a simulated scan holds: ``points`` per view and in all, ``pixels_hit`` (pixels whose
    depth buffer saw the mesh), ``grazing_dropped`` (returns beyond the incidence limit) and
    ``unrefined_dropped`` (silhouette pixels with no surface on their exact ray)."""

    points_per_view: tuple[int, ...]
    pixels_hit: int
    grazing_dropped: int
    unrefined_dropped: int

    @property
    def points(self) -> int:
        return int(sum(self.points_per_view))


def _depth_buffers(mesh: Mesh, cameras: Sequence[Camera], center: np.ndarray, radius: float) -> list[np.ndarray]:
    """Eye-space depth (H, W) along each camera's +z (world units; NaN: background) of ``mesh``,
    top row first, from VTK's z-buffer (no lighting; polygon offset off, so the depth is the
    triangles' own)."""
    from sdfrecon.render.viz import _pyvista

    pv = _pyvista()
    pl = _plotter(pv, cameras[0], 1, (0.0, 0.0, 0.0))
    out = []
    try:
        actor = pl.add_mesh(_poly(mesh, MeshRenderOptions()), color=(1.0, 1.0, 1.0), lighting=False)
        actor.mapper.SetResolveCoincidentTopologyToOff()
        for cam in cameras:
            c2w = cam.c2w.double().numpy()
            pos, down, fwd = c2w[:3, 3], c2w[:3, 1], c2w[:3, 2]
            dist = float(np.linalg.norm(center - pos))
            pl.camera_position = [tuple(pos), tuple(pos + fwd * max(dist, 1e-6)), tuple(-down)]
            pl.camera.view_angle = math.degrees(2.0 * math.atan(0.5 * cam.height / cam.fy))
            pl.camera.clipping_range = (max(dist - 1.02 * radius, 1e-4 * max(dist, radius)), dist + 1.02 * radius)
            pl.render()
            pl.screenshot(return_img=True)  # the first frame renders here
            z = np.asarray(pl.get_image_depth(fill_value=np.nan, reset_camera_clipping_range=False), np.float64)
            if z.shape != (cam.height, cam.width):
                raise RuntimeError(f"VTK returned a {z.shape[1]}×{z.shape[0]} depth buffer for a "
                                   f"{cam.width}×{cam.height} camera")
            out.append(-z)  # pyvista gives the camera-space z, negative in front of the camera
    finally:
        pl.close()
    return out


def _locator(mesh: Mesh) -> Any:
    """A VTK static cell locator over the mesh's triangles, for exact ray intersections."""
    import vtk

    poly = _poly(mesh, MeshRenderOptions())
    loc = vtk.vtkStaticCellLocator()
    loc.SetDataSet(poly)
    loc.BuildLocator()
    return loc


def simulate_scan(mesh: Mesh, cameras: Sequence[Camera], noise: float = 0.002, seed: int = 0,
                  max_incidence_deg: float = 80.0) -> tuple[ScanPoints, ScanStats]:
    """Scan ``mesh`` (world units) from ``cameras``; return the points (N, 3), their sensor
    origins (N, 3: each camera's centre; no normals, as a sensor gives) and what was kept.

    ``noise``: the std of the Gaussian error along each point's view ray, a fraction of the mesh's
    bounding-box diagonal (0: exact points); ``max_incidence_deg``: returns whose ray meets the
    surface further than this from its normal are lost (90: keep all); ``seed``: the noise's."""
    import vtk

    if not cameras:
        raise ValueError("simulate_scan: no cameras")
    for i, cam in enumerate(cameras):
        _check_camera(cam, i, "dataset.camera")
    center, half = bounding_sphere(mesh)
    depths = _depth_buffers(mesh, cameras, center, half)
    loc = _locator(mesh)
    tri = mesh.vertices[mesh.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
    cos_min = math.cos(math.radians(min(max(max_incidence_deg, 0.0), 90.0)))
    rng = np.random.default_rng(int(seed))
    sigma = float(noise) * 2.0 * half
    pts, origins, per_view = [], [], []
    hit_total = grazing = unrefined = 0
    t_ref, x_ref, pc_ref = vtk.reference(0.0), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    sub_ref, cell_ref = vtk.reference(0), vtk.reference(0)
    for cam, depth in zip(cameras, depths):
        o, d = (a.double().numpy() for a in cam.rays(dtype=cam.c2w.dtype))
        fwd = cam.c2w[:3, 2].double().numpy()
        z = depth.reshape(-1)
        hit = np.flatnonzero(np.isfinite(z))
        hit_total += len(hit)
        t_est = z[hit] / (d[hit] @ fwd)  # eye depth → distance along the unit ray
        # a window of ± 3 pixel footprints (and a floor): the z-buffer's sample is within a pixel
        win = 3.0 * t_est / min(cam.fx, cam.fy) + 1e-4 * half
        c = cam.center.double().numpy()
        kept_p, kept_t = [], []
        for j, t0, w in zip(hit, t_est, win):
            dj = d[j]
            p1, p2 = c + dj * (t0 - w), c + dj * (t0 + w)
            if not loc.IntersectWithLine(p1, p2, 0.0, t_ref, x_ref, pc_ref, sub_ref, cell_ref):
                unrefined += 1
                continue
            if abs(float(fn[int(cell_ref)] @ dj)) < cos_min:
                grazing += 1
                continue
            kept_p.append(j)
            kept_t.append((t0 - w) + float(t_ref) * 2.0 * w)
        idx = np.asarray(kept_p, dtype=np.int64)
        t = np.asarray(kept_t, dtype=np.float64)
        if sigma > 0:
            t = t + rng.normal(0.0, sigma, size=len(t))
        pts.append(c + d[idx] * t[:, None])
        origins.append(np.broadcast_to(c, (len(idx), 3)))
        per_view.append(len(idx))
    points = np.vstack(pts) if pts else np.zeros((0, 3))
    return (ScanPoints(points, None, np.vstack(origins).astype(np.float64)),
            ScanStats(tuple(per_view), hit_total, grazing, unrefined))


def main(argv: list[str] | None = None) -> None:
    """Write a simulated scan of a mesh file (or ``procedural:<name>``) to a .ply or .xyz file."""
    from sdfrecon.data.mesh_views import mesh_view_cameras
    from sdfrecon.data.procedural import PREFIX, load_mesh_source
    from sdfrecon.data.scan_io import write_scan
    from sdfrecon.geometry.mesh import load_mesh

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mesh", help="a mesh file or procedural:<name>")
    ap.add_argument("out", help="the scan file (.ply: with per-point sensor origins; .xyz)")
    ap.add_argument("--views", type=int, default=6)
    ap.add_argument("--min-elevation", type=float, default=-90.0, help="degrees (0: the upper hemisphere)")
    ap.add_argument("--size", type=int, default=128, help="pixels per side of each depth image")
    ap.add_argument("--noise", type=float, default=0.002, help="std along the ray, fraction of the diagonal")
    ap.add_argument("--up", default="z")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    mesh = load_mesh_source(args.mesh, "mesh")[0] if args.mesh.startswith(PREFIX) else load_mesh(args.mesh)
    center, half = bounding_sphere(mesh)
    cams = mesh_view_cameras({"n_views": args.views, "width": args.size, "height": args.size,
                              "min_elevation_deg": args.min_elevation}, center, half, args.up)
    scan, stats = simulate_scan(mesh, cams, args.noise, args.seed)
    write_scan(Path(args.out), scan.points, origins=scan.origins)
    print(f"{args.out}: {stats.points} points from {len(cams)} views {stats.points_per_view}")


if __name__ == "__main__":
    main()
