"""``task=fit_images``: fit a neural SDF and a colour field to posed images by volume rendering.

The SDF becomes a density through ``model.density`` (VolSDF: σ = α·Ψβ(−d)); rays are rendered by
``sdfrecon.render.volume_renderer.render_rays`` with the settings of ``renderer`` (``conf/renderer/
volume.yaml``, read once into a :class:`~sdfrecon.render.settings.RendererSettings`); the ``task``
node is read once too, into an :class:`~sdfrecon.tasks.images_settings.ImageTaskSettings`. Loss
(weights in ``task.train.weights``): photometric (L1 or MSE) on a batch of training rays; eikonal
(‖∇d‖ − 1)² on points uniform in the bounding box and on points the renderer evaluated (near the
surface); optionally the assignment's off-surface exp(−100·|d|) and a mask term |opacity −
coverage| (the images' alpha, or the synthetic renders' hit masks).

Every ``task.eval.every_steps`` steps (and at ``task.eval.at_seconds`` of training time, which
excludes evaluation): PSNR and SSIM on the full evaluation views and, where the dataset has an
exact surface, Chamfer and F-score of a marching-cubes mesh; rows in ``metrics.jsonl``.

Outputs in the run directory: ``mesh.ply``; where the dataset has an exact surface, its per-vertex
distance to it ``mesh_error.npy`` and the ground truth ``gt_mesh.ply`` (:mod:`sdfrecon.mesh_error`,
for the results viewer); ``turntable_color.gif`` (volume-rendered) and
``turntable_geometry.gif`` (the mesh); ``eval/<view>.png`` (ground truth | prediction | depth |
normal per evaluation view); ``checkpoint.pt`` (exact resume with ``resume=<run dir>``).
"""
from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, field
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor
from tqdm import tqdm

from sdfrecon.cameras import Camera, orbit_poses
from sdfrecon.config import to_plain
from sdfrecon.data.split import ViewSplit, load_multiview
from sdfrecon.data.settings import MultiViewSettings
from sdfrecon.errors import ConfigError
from sdfrecon.losses import curvature_loss, eikonal_loss, finite_differences, off_surface_loss
from sdfrecon.mesh import Mesh
from sdfrecon.mesh_error import GroundTruth
from sdfrecon.meshing import MeshingError, extract_mesh
from sdfrecon.silhouette_level import SilhouetteLevel, silhouette_level
from sdfrecon.metrics import psnr, ssim, surface_metrics
from sdfrecon.models.field import SurfaceField
from sdfrecon.models.sdf import set_step
from sdfrecon.models.settings import sdf_settings
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.render.occupancy import OccupancyGrid, density_band
from sdfrecon.render.settings import Rays, RendererSettings
from sdfrecon.render.volume_renderer import VolumeRender, render_rays
from sdfrecon.runs import RunRecord
from sdfrecon.settings_base import as_settings
from sdfrecon.tasks.fit_settings import MetricsSettings
from sdfrecon.tasks.images_settings import ImageMeshSettings, ImageTaskSettings, ImageTrainSettings
from sdfrecon.tasks.fit_run import FitRun
from sdfrecon.train import CheckpointMixin, NanGuard, make_optimizer, make_scheduler, ramp


def mask_keep(masks: Tensor, edge_px: int) -> Tensor:
    """Per pixel of coverage ``masks`` (N, H, W): 1.0 where the mask term applies, 0.0 within
    ``edge_px`` pixels (Chebyshev) of a coverage edge (a step of at least 0.5); all ones for 0.

    A binary mask decides an edge pixel by its centre alone, while a volume-rendered ray that
    grazes a surface gathers opacity from a band a few β wide: matching such rays to 0 or 1 pulls
    the surface inward by a few β (−0.5% of the diagonal on the torus at 5 min). The silhouette is
    left to the photometric term there; the mask term still carves blobs away from the edges."""
    if edge_px <= 0:
        return torch.ones_like(masks)
    k = 2 * int(edge_px) + 1
    m = masks.float().unsqueeze(1)
    hi = torch.nn.functional.max_pool2d(m, k, stride=1, padding=edge_px)
    lo = -torch.nn.functional.max_pool2d(-m, k, stride=1, padding=edge_px)
    return ((hi - lo) < 0.5).float().squeeze(1)


@dataclass
class ViewRender:
    """A full rendered view: ``rgb`` (H, W, 3), ``depth`` (H, W) world units along the ray,
    ``normal`` (H, W, 3) world unit normals (zero where not computed), ``opacity`` (H, W)."""

    rgb: Tensor
    depth: Tensor
    normal: Tensor
    opacity: Tensor


@dataclass
class ImageFitter(CheckpointMixin):
    """The field, optimiser and training rays of one fit; ``step()`` advances by one step.
    ``train``: the ``task.train`` settings (an :class:`ImageTrainSettings`, or a dict / DictConfig
    of its keys, checked on construction). ``render_cfg``: the ``renderer`` config node (a mapping)
    or its :class:`RendererSettings`, kept as ``renderer`` (replace it to render with other
    settings)."""

    split: ViewSplit
    model_cfg: dict
    train: ImageTrainSettings
    render_cfg: InitVar[Any]
    device: torch.device
    renderer: RendererSettings = field(init=False)  # before `field`, which shadows dataclasses.field here
    field: SurfaceField = field(init=False)
    step_count: int = 0
    train_seconds: float = 0.0
    pretrained: bool = False

    def __post_init__(self, render_cfg: Any) -> None:
        self.train = t = as_settings(ImageTrainSettings, self.train)
        self.renderer = render_cfg if isinstance(render_cfg, RendererSettings) else \
            RendererSettings.from_config(render_cfg)
        ds = self.split.full
        self.has_masks = self.split.train.masks is not None
        self.field = SurfaceField.from_config(self.model_cfg, ds.bound_center.float(), ds.bound_radius,
                                              self.has_masks, ds.background).to(self.device)
        self.start = self.start_shape()
        oc = self.renderer.occupancy
        self.occupancy: OccupancyGrid | None = None
        if oc.enabled:
            self.occupancy = OccupancyGrid(ds.bound_center, ds.bound_radius, oc.resolution, oc.lipschitz,
                                           oc.dilate, self.device, oc.never_starve, oc.update_every)
        self.background = torch.tensor(ds.background, dtype=torch.float32, device=self.device)
        # every training ray, precomputed once; rays that miss the bounding sphere see only the
        # background whatever the field, so they teach nothing and are left out
        o, d, rgb = self.split.train.rays_of(device=self.device)
        near, far, hit = ray_sphere_near_far(o, d, ds.bound_center, ds.bound_radius)
        tr = self.split.train
        # coverage per pixel (the dataset's alpha or hit mask); without one, "not the constant
        # background" — or, when the background is learned (an unmasked capture), unknown: every
        # ray may hit, none is skipped, and the mask term is off
        if tr.masks is not None:
            mask = tr.masks.reshape(-1).to(self.device)
        elif self.field.background_net is not None:
            mask = torch.ones(rgb.shape[0], device=self.device)
        else:
            mask = ((rgb - self.background).abs().amax(-1) > 1e-3).float()
        if self.field.background_net is not None:
            # a learned background learns from the rays that miss the sphere too (only they see it
            # unoccluded while the initial sphere fills the bound); they render it alone
            use = torch.ones_like(hit)
        else:
            use = hit
        self.rays = {"o": o[use], "d": d[use], "rgb": rgb[use], "near": near[use], "far": far[use],
                     "mask": mask[use], "mask_keep": mask_keep(mask.reshape(tr.images.shape[:3]),
                                                               t.mask_edge_px).reshape(-1)[use]}
        self.n_rays_total = int(o.shape[0])
        hf = t.hit_fraction
        # the training rays whose pixel is (mostly) covered by the object, and the share of each
        # batch drawn from them beside the uniform draws, so that hit rays make up at least
        # ``hit_fraction`` of it: nothing where the object covers that much of the rays already
        self.hit_rays = (self.rays["mask"] >= 0.5).nonzero().squeeze(-1) if hf else \
            torch.zeros(0, dtype=torch.long, device=self.device)
        self.coverage = self.hit_rays.numel() / max(int(self.rays["mask"].shape[0]), 1)
        self.hit_draw = max(0.0, (float(hf or 0.0) - self.coverage) / max(1.0 - self.coverage, 1e-9)) \
            if self.hit_rays.numel() else 0.0
        if not int(hit.sum()):
            raise ConfigError("dataset.bound_radius", "no training ray meets the bounding sphere")
        # the grids' learning rate is this times lr (an MLP has no grids: 1)
        lr_factor = sdf_settings(self.model_cfg["sdf"]).lr_factor
        self.opt = make_optimizer(self.field.param_groups(t.lr, lr_factor), t)
        self.sched = make_scheduler(self.opt, t, t.steps, clock=lambda count: t.schedule_step(count, self.train_seconds))
        self.guard = NanGuard(t.max_nan_steps)
        self.last_losses: dict[str, float] = {}

    def fd_step(self) -> float:
        """The finite-difference step of numerical gradients, network units: ``task.train.fd_step``
        or the SDF's finest grid cell in use."""
        if self.train.fd_step is not None:
            return self.train.fd_step
        cell = getattr(self.field.sdf_net, "cell_size", None)
        if cell is None:
            raise ConfigError("task.train.fd_step", f"model.sdf={sdf_settings(self.model_cfg['sdf']).name} has no grid "
                              "to take the step from: give task.train.fd_step or use gradient=autograd")
        return float(cell())

    def curvature_factor(self) -> float:
        """The curvature weight's schedule: 1 until ``curvature_decay[0]``, then linear to 0 at
        ``curvature_decay[1]`` (constant 1 without one): smooth early, let detail in late. Steps of
        the schedule (:meth:`ImageTrainSettings.schedule_step`: a time budget's share of them)."""
        decay = self.train.curvature_decay
        if decay is None:
            return 1.0
        return ramp(self.train.schedule_step(self.step_count, self.train_seconds), *decay)

    # -- rendering ----------------------------------------------------------------------------
    def render(self, o: Tensor, d: Tensor, near: Tensor, far: Tensor, training: bool,
               normals: bool | None = None, skippable: Tensor | None = None) -> VolumeRender:
        """Render world rays ``o + t·d`` (R, 3; unit ``d``) over ``[near, far]`` (R,) with the
        settings of a training step (early on, the coarse phase's fewer samples: the field is still
        blurry and they resolve it as well) or of evaluation (no jitter, the ``eval_*`` counts; a
        full view is rendered about 64k samples a chunk, which keeps each MLP layer's activations
        near the cache: 2× faster on this CPU than 4096 rays of 128 samples). ``normals`` (None:
        only where the colour net needs them) and ``skippable`` (R,) as in :func:`render_rays`."""
        f = self.field
        want_normals = f.needs_normals if normals is None else (normals or f.needs_normals)
        settings = self.renderer.for_training(self.step_count) if training else self.renderer.for_evaluation()
        self.refresh_occupancy()
        return render_rays(f.sdf, f.color, f.density, Rays(o, d, near, far, skippable),
                           settings=settings.replace(normals=want_normals), occupancy=self.occupancy,
                           background=self.background_of(d))

    def background_of(self, d: Tensor) -> Tensor:
        """What rays of directions ``d`` (R, 3) see beyond the bounding sphere: the learned
        directional background (R, 3), or the dataset's constant colour (3,)."""
        bg = self.field.background_net
        return self.background if bg is None else bg(d)

    def refresh_occupancy(self, force: bool = False) -> None:
        """Rebuild the occupancy grid from the current SDF on its own schedule (every
        ``update_every`` steps, :meth:`OccupancyGrid.update_every_n_steps`) or when forced; a
        no-op without a grid."""
        if self.occupancy is not None:
            self.occupancy.update_every_n_steps(
                self.step_count, self.field.sdf,
                density_band(self.field.density, self.renderer.occupancy.band_scale), force)

    @torch.no_grad()
    def render_camera(self, cam: Camera, normals: bool = False) -> ViewRender:
        """Render a whole camera view (no gradients); see :class:`ViewRender`."""
        ds = self.split.full
        o, d = cam.rays(device=self.device)
        near, far, _ = ray_sphere_near_far(o, d, ds.bound_center, ds.bound_radius)
        self.field.eval()
        try:
            # normals take the SDF's spatial gradient; the renderer enables autograd for just that
            out = self.render(o, d, near, far, training=False, normals=normals)
        finally:
            self.field.train()
        h, w = cam.height, cam.width
        return ViewRender(out.rgb.detach().reshape(h, w, 3).clamp(0, 1).cpu(), out.depth.detach().reshape(h, w).cpu(),
                          out.normal.detach().reshape(h, w, 3).cpu(), out.opacity.detach().reshape(h, w).cpu())

    # -- initialisation -----------------------------------------------------------------------
    def start_shape(self) -> dict[str, Any]:
        """Give the SDF its start shape (``task.train.start``): the training masks' visual hull,
        written into the network as its prior, or the sphere of ``model.sdf.init_radius``; returns
        what was done (``kind``, and for a hull its vertex share ``fraction`` and ``seconds``),
        for the run's summary. ``auto`` takes the hull where the views have masks and the SDF can
        hold a prior (the grid SDFs); ``hull`` without either is a ConfigError."""
        t, net = self.train, self.field.sdf_net
        holds = hasattr(net, "set_prior")
        want = t.start
        if want == "auto":
            want = "hull" if self.has_masks and holds else "sphere"
        if want == "sphere":
            return {"kind": "sphere"}
        if not self.has_masks:
            raise ConfigError("task.train.start", "hull needs masks (the dataset has none; use start=sphere or auto)")
        if not holds:
            raise ConfigError("task.train.start", f"hull needs a grid SDF (model.sdf={sdf_settings(self.model_cfg['sdf']).name} "
                              "cannot hold a prior; use start=sphere or auto)")
        from sdfrecon.data.visual_hull import visual_hull
        t0 = time.perf_counter()
        ds, tr, h = self.split.full, self.split.train, t.hull
        hull = visual_hull(tr.cameras, tr.masks, ds.bound_center, ds.bound_radius, h.resolution, h.min_votes,
                           h.dilate_px, h.threshold, h.min_seen)
        net.set_prior(torch.from_numpy(hull.signed_distance()))
        net.to(self.device)
        return {"kind": "hull", "fraction": round(hull.fraction, 6), "seconds": round(time.perf_counter() - t0, 3)}

    def pretrain_sphere(self) -> None:
        """The assignment's initialisation: regress the SDF of a sphere (once; not on resume)."""
        steps, rad = self.train.pretrain_sphere_steps, self.train.pretrain_radius
        if steps <= 0 or self.pretrained:
            self.pretrained = True
            return
        net = self.field.sdf_net
        opt = torch.optim.Adam(net.parameters(), lr=1e-4)
        for _ in range(steps):
            x = torch.rand(4096, 3, device=self.device) * 2 - 1
            loss = (net(x) - (x.norm(dim=-1) - rad)).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        self.pretrained = True

    # -- training -----------------------------------------------------------------------------
    def step(self) -> dict[str, float]:
        """One optimisation step on a random batch of training rays; returns the loss terms and
        the batch PSNR (a skipped NaN step returns them too)."""
        t = self.train
        set_step(self.field, self.step_count)  # coarse-to-fine networks use more levels as steps pass
        w = t.weights.as_dict()
        w["curvature"] *= self.curvature_factor()
        n = self.rays["o"].shape[0]
        n_batch = min(t.batch_rays, n)
        k_hit = int(round(self.hit_draw * n_batch)) if self.hit_rays.numel() else 0
        idx = torch.randint(0, n, (n_batch - k_hit,), device=self.device)
        if k_hit:
            # rays whose pixel shows the object, drawn apart: an object covering a few percent of
            # the pixels (thin parts) would otherwise get a few percent of the photometric signal
            # and be carved away with the empty space around it
            pick = torch.randint(0, self.hit_rays.numel(), (k_hit,), device=self.device)
            idx = torch.cat([idx, self.hit_rays[pick]])
        b = {k: v[idx] for k, v in self.rays.items()}
        # only rays whose target is pure background may be left to the background untrained
        out = self.render(b["o"], b["d"], b["near"], b["far"], training=True, skippable=b["mask"] <= 0.0)
        diff = out.rgb - b["rgb"]
        mse = (diff ** 2).mean()
        losses = {"rgb": diff.abs().mean() if t.photometric == "l1" else mse}
        if w["mask"] > 0 and (self.has_masks or self.field.background_net is None):
            # opacity against the coverage: a surface the colour of the background (white on
            # white) is invisible to the photometric loss but not to this one. Binary cross-
            # entropy in optical depth: −log(1 − opacity) = Στ, whose gradient does not vanish
            # inside a thick solid (1 − opacity's does), so a blob the colour of the background
            # is carved away, not just thinned; −log(opacity) pulls empty rays that should hit
            m = b["mask"].clamp(0.0, 1.0)
            if t.mask_loss == "bce":
                tau = out.optical_depth.clamp(max=50.0)
                # + 1e-4, not a clamp: a ray that should hit but sees (almost) nothing keeps a
                # gradient (bounded by 1e4) that grows the surface back; a clamp would zero it
                miss = -torch.log((out.opacity + 1e-4) / (1.0 + 1e-4))  # 0 at opacity 1
                losses["mask"] = ((m * miss + (1 - m) * tau) * b["mask_keep"]).mean()
            else:
                losses["mask"] = ((out.opacity - m).abs() * b["mask_keep"]).mean()
        if w["background_match"] > 0 and self.field.background_net is not None and not self.has_masks:
            # no masks: a pixel the learned background (seen along its ray) already explains is
            # a pseudo-miss, so a surface painted the background's colour (filling a hole, a
            # leftover of the starting sphere) costs optical depth; the weight fades with the
            # colour difference (σ = 0.05), and neither the background nor the weight learns here
            with torch.no_grad():
                seen = self.field.background_net(b["d"])
                p_bg = torch.exp(-((seen - b["rgb"]) ** 2).sum(-1) / (2 * 0.05 ** 2))
            losses["background_match"] = (p_bg * out.optical_depth.clamp(max=50.0)).mean()
        net = self.field.sdf_net
        n_uni, n_near = t.n_eik_uniform, t.n_eik_near
        pts = []
        if n_uni:
            pts.append(torch.rand(n_uni, 3, device=self.device) * 2 - 1)  # the network's box
        if n_near and out.points is not None and out.points.shape[0]:
            k = torch.randint(0, out.points.shape[0], (n_near,), device=self.device)
            pts.append(self.field.to_net(out.points[k].detach()))
        if w["volume"] > 0 and n_near and len(pts) and out.points is not None and out.points.shape[0]:
            # a small inward pressure on the surface (the occupancy of the renderer's samples,
            # whose gradient lives within a few τ of the zero level): where the images say
            # nothing — the depth of a textureless face, a slot the silhouettes cannot carve, the
            # visual hull's fill between fins — the surface sinks until a term that sees it
            # (photometric, mask) holds it, instead of keeping the start's surplus volume
            tau = t.volume_width if t.volume_width is not None else self.fd_step()
            losses["volume"] = torch.sigmoid(-net(pts[-1]) / tau).mean()
        if pts and (w["eikonal"] > 0 or w["off_surface"] > 0 or w["curvature"] > 0):
            x = torch.cat(pts)
            if t.numerical:
                # central differences one finest-grid cell wide (Neuralangelo): the step shrinks
                # as finer levels join, and curvature comes from the same six samples
                g, lap = finite_differences(net, x, self.fd_step(), laplacian=w["curvature"] > 0)
                if w["eikonal"] > 0:
                    losses["eikonal"] = eikonal_loss(g)
                if w["curvature"] > 0:
                    # on the points near the surface only: far from it an SDF's level sets (and
                    # Δf) are those of whatever surface is nearest, uniform points teach nothing
                    losses["curvature"] = curvature_loss(lap[n_uni:] if lap.shape[0] > n_uni else lap)
                dist = net(x[:n_uni]) if w["off_surface"] > 0 and n_uni else None
            elif w["eikonal"] > 0:
                dist, g = net.sdf_and_gradient(x)
                losses["eikonal"] = eikonal_loss(g)
            else:
                dist = net(x)
            if w["off_surface"] > 0 and n_uni and dist is not None:
                losses["off_surface"] = off_surface_loss(dist[:n_uni], t.off_surface_scale)
        total = sum(w[k] * v for k, v in losses.items())
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        if self.guard.check(total.detach(), self.field, self.step_count):
            self.opt.step()
        self.sched.step()
        self.step_count += 1
        m = float(mse.detach())
        self.last_losses = {k: float(v.detach()) for k, v in losses.items()} | {
            "loss": float(total.detach()), "psnr_batch": 10 * math.log10(1.0 / max(m, 1e-12)),
            **self.field.density.log_values(), "sdf_evals_per_ray": out.sdf_evals / max(len(idx), 1),
            **({"occupied": self.occupancy.fraction()} if self.occupancy is not None else {})}
        return self.last_losses

    # -- evaluation ---------------------------------------------------------------------------
    def evaluate_views(self, n_views: int | None = None, normals: bool = False
                       ) -> tuple[dict[str, float], list[tuple[str, Tensor, ViewRender]]]:
        """Render the evaluation views (``n_views`` of them evenly spaced, all when None) and return
        (mean ``psnr``/``ssim`` and per-view lists, [(name, ground truth (H, W, 3), render)])."""
        ev = self.split.eval
        k = len(ev) if n_views is None else min(int(n_views), len(ev))
        ps, ss, renders = [], [], []
        t0 = time.perf_counter()
        for i in (len(ev) * j // k for j in range(k)):  # a test split's views follow a path: spread them
            out = self.render_camera(ev.cameras[i], normals=normals)
            gt = ev.images[i]
            ps.append(psnr(out.rgb, gt))
            ss.append(ssim(out.rgb, gt))
            renders.append((ev.names[i], gt, out))
        return {"psnr": float(np.mean(ps)), "ssim": float(np.mean(ss)), "psnr_views": ps, "ssim_views": ss,
                "eval_render_seconds": time.perf_counter() - t0, "eval_view_count": k}, renders

    def mesh_level(self, level: str | float) -> SilhouetteLevel:
        """The isosurface to mesh (world units): ``level`` itself when a number, else (``auto``)
        the level whose silhouettes best match the training views' masks
        (:func:`~sdfrecon.silhouette_level.silhouette_level`, at most 5% of the bounding radius
        from zero; the zero level when the views have no masks)."""
        if level != "auto":
            return SilhouetteLevel(float(level), reason="given")
        tr = self.split.train
        self.field.eval()
        try:
            return silhouette_level(self.field.sdf_only, tr.cameras, tr.masks, tr.near_far,
                                    limit=0.05 * self.split.full.bound_radius, device=self.device)
        finally:
            self.field.train()

    def mesh(self, resolution: int, mesh_cfg: ImageMeshSettings | Mapping[str, Any],
             level: SilhouetteLevel | None = None) -> tuple[Mesh, Any]:
        """Marching-cubes mesh of the SDF in the bounding sphere's cube (world coordinates;
        ``mesh_cfg``: the ``task.mesh`` settings, or a mapping of some of its keys) at ``level``
        (None: :meth:`mesh_level` of ``mesh_cfg.level``)."""
        ms = as_settings(ImageMeshSettings, mesh_cfg)
        if level is None:
            level = self.mesh_level(ms.level)
        c = self.split.full.bound_center.numpy()
        r = self.split.full.bound_radius * ms.box
        self.field.eval()
        try:
            return extract_mesh(self.field.sdf_only, resolution=resolution, lo=tuple(c - r), hi=tuple(c + r),
                                block=ms.block, skip_factor=ms.skip_factor, device=self.device,
                                largest_component=ms.largest_component, fill_cavities=ms.fill_cavities,
                                level=level.level)
        finally:
            self.field.train()

    def evaluate_geometry(self, resolution: int, mesh_cfg: ImageMeshSettings | Mapping[str, Any],
                          metrics_cfg: MetricsSettings | Mapping[str, Any], n_samples: int | None = None,
                          level: SilhouetteLevel | None = None) -> tuple[Mesh | None, dict[str, Any]]:
        """Mesh the SDF and, where the dataset has an exact surface, score it (Chamfer, F-score at
        1 % and 0.5 % of the diagonal, normal consistency; ``n_samples``: None, the metrics' own;
        ``mesh_cfg`` and ``metrics_cfg``: the settings, or mappings of some of their keys); a
        failed extraction is reported as ``mesh_error``. ``level``: the isosurface (None: that of
        ``mesh_cfg.level``, :meth:`mesh_level`), recorded as ``mesh_level`` with the silhouette
        agreement (``silhouette_error``, and ``silhouette_error_zero`` of the zero level). With a ground-truth mesh
        (``split.gt_mesh``) accuracy is the exact
        point-to-mesh distance and the diagonal is that of the mesh's bounding box; otherwise the
        diagonal is that of the ground-truth points' box."""
        metrics = as_settings(MetricsSettings, metrics_cfg)
        if level is None:
            level = self.mesh_level(as_settings(ImageMeshSettings, mesh_cfg).level)
        try:
            m, stats = self.mesh(resolution, mesh_cfg, level)
        except MeshingError as e:
            return None, {"mesh_error": str(e), **level.as_record()}
        res: dict[str, Any] = {"mesh_seconds": stats.seconds, "mesh_vertices": m.n_vertices,
                               "cavities_filled": stats.cavities_filled, **level.as_record()}
        s = self.split
        if s.gt_points is not None:
            gt_mesh = s.gt_mesh
            diag = (gt_mesh.bbox_diagonal() if gt_mesh is not None
                    else float(np.linalg.norm(s.gt_points.max(0) - s.gt_points.min(0))))
            res.update(surface_metrics(m, gt_points=s.gt_points, gt_normals=s.gt_normals,
                                       gt_mesh=gt_mesh, gt_sdf=s.full.gt_sdf, diagonal=diag,
                                       tau_frac=metrics.tau_frac, n_samples=int(n_samples or metrics.n_samples)))
        return m, res

    # -- checkpoints --------------------------------------------------------------------------
    def module(self) -> SurfaceField:
        """The trained field (for :class:`~sdfrecon.train.CheckpointMixin`)."""
        return self.field

    def extra_state(self) -> dict[str, Any]:
        """The occupancy grid and when it was built (a resumed run must see the same grid)."""
        if self.occupancy is None:
            return {}
        return {"occupancy": self.occupancy.state_dict()}

    def load_state(self, st: dict[str, Any]) -> None:
        super().load_state(st)
        if self.occupancy is not None and "occupancy" in st:
            self.occupancy.load_state_dict(st["occupancy"])
            if "occupancy_step" in st:  # a checkpoint from before the grid kept its own schedule
                self.occupancy.last_step = int(st["occupancy_step"])


def build_fitter(cfg: DictConfig, device: torch.device, settings: ImageTaskSettings | None = None) -> ImageFitter:
    """Load ``cfg.dataset`` (and ``cfg.scene`` for synthetic views) and build an :class:`ImageFitter`
    (``settings``: those of ``cfg.task``, read and checked here when not given)."""
    settings = settings or ImageTaskSettings.from_config(cfg.task)
    split = load_multiview(to_plain(cfg.dataset), cfg.get("scene"), seed=int(cfg.seed))
    return ImageFitter(split, to_plain(cfg.model), settings.train, to_plain(cfg.renderer), device)


def turntable_cameras(split: ViewSplit, n_frames: int, size: int, up: Any,
                      elevation_deg: float = 30.0) -> list[Camera]:
    """Cameras on a ring around the bounding sphere's centre at the training cameras' mean
    distance and field of view, for a colour turntable of ``size × size`` frames."""
    ds = split.train
    c = ds.bound_center.double()
    dist = float(np.mean([float((cam.c2w[:3, 3].double() - c).norm()) for cam in ds.cameras]))
    cam0 = ds.cameras[0]
    fov = 2 * math.degrees(math.atan(cam0.width / (2 * cam0.fx)))
    up_axis = {(0.0, 0.0, 1.0): "z", (0.0, 1.0, 0.0): "y", (1.0, 0.0, 0.0): "x"}.get(
        tuple(float(u) for u in up), "z")
    poses = orbit_poses(n_frames, dist, elevation_deg, up_axis, c.tolist())
    return [Camera.from_fov(size, size, fov, p) for p in poses]


def _side_by_side(gt: Tensor, out: ViewRender) -> np.ndarray:
    """Ground truth | prediction | depth | normal, one (H, 4W, 3) uint8 strip."""
    from sdfrecon.viz import colorize, to_uint8

    mask = out.opacity.numpy() > 0.5
    depth = to_uint8(colorize(out.depth.numpy(), mask))
    normal = to_uint8(np.where(mask[..., None], (out.normal.numpy() + 1) / 2, 1.0))
    return np.concatenate([to_uint8(gt.numpy()), to_uint8(out.rgb.numpy()), depth, normal], axis=1)


class ImageFitRun(FitRun):
    """``task=fit_images``: fit, evaluate held-out views (and the geometry, where the truth is
    known) during training, then every evaluation view beside its ground truth, the mesh (with
    vertex colours when ``task.mesh.vertex_colors``) in the input's world, its metrics, the colour
    and geometry turntables, and last the collapse rule (:mod:`sdfrecon.collapse`): a collapsed
    fit is recorded as ``summary.collapsed`` with its ``collapse_reason`` and, when
    ``task.eval.fail_on_collapse``, raises :class:`~sdfrecon.train.CollapseError` (the run is
    recorded as failed) once everything is written."""

    SETTINGS = ImageTaskSettings

    def build_fitter(self) -> ImageFitter:
        return build_fitter(self.cfg, self.device, self.settings)

    def subject(self) -> str:
        return self.fitter.split.full.name

    def describe(self) -> dict[str, Any]:
        f = self.fitter
        return dict(views=f.split.describe(), training_rays=int(f.rays["o"].shape[0]), pixels=f.n_rays_total,
                    parameters=sum(p.numel() for p in f.field.parameters()), start=f.start)

    @staticmethod
    def postfix(x: dict[str, float]) -> dict[str, str]:
        return {"psnr": f"{x['psnr_batch']:.1f}", **{k: f"{x[k]:.3g}" for k in ("beta", "s") if k in x},
                "loss": f"{x['loss']:.2e}"}

    def evaluate(self, tag: str) -> dict[str, Any]:
        s, f = self.settings, self.fitter
        m, _ = f.evaluate_views(s.eval.n_views)
        row = {k: v for k, v in m.items() if not k.endswith("_views")}
        row["sdf_evals_per_ray"] = f.last_losses.get("sdf_evals_per_ray")
        if s.eval.geometry and f.split.gt_points is not None:
            mesh, g = f.evaluate_geometry(s.eval.resolution, s.mesh, s.metrics, s.eval.n_samples)
            row.update(g)
            if s.eval.save_meshes and mesh is not None:  # the surface as it forms, in the input's world
                w = f.split.full.world_from_scene
                self.record.add_artifact((mesh if w is None else mesh.similarity(w)).save_ply(
                    self.out_dir / "eval" / f"mesh_{tag.replace(' ', '')}.ply"), "eval_mesh")
            if s.eval.zero_level:  # the same fit at the zero level: task.mesh.level's ablation, free of
                # the spread between runs
                _, g0 = f.evaluate_geometry(s.eval.resolution, s.mesh, s.metrics, s.eval.n_samples,
                                            SilhouetteLevel(0.0))
                row.update({f"{k}_zero_level": v for k, v in g0.items()
                            if not k.startswith(("mesh_level", "silhouette"))})
        return {**f.field.density.log_values(), **row}

    def empty_scene_psnr(self) -> float:
        """The held-out PSNR of an empty scene (the background alone, a learned one seen along
        each evaluation ray): the floor a diverged run sits at (the collapse rule)."""
        f, device = self.fitter, self.device
        with torch.no_grad():
            return float(np.mean([psnr(f.background_of(c.rays(device=device)[1]).cpu().expand(
                img.shape[0] * img.shape[1], 3).reshape(img.shape), img)
                for c, img in zip(f.split.eval.cameras, f.split.eval.images)]))

    def finish(self) -> None:
        from sdfrecon.collapse import collapse_message
        from sdfrecon.models.field import vertex_colors
        from sdfrecon.train import CollapseError
        from sdfrecon.viz import save_png, to_uint8

        fitter, split, s, record = self.fitter, self.fitter.split, self.settings, self.record
        mesh_cfg, ev, gif = s.mesh, s.eval, s.gif
        rule = ev.collapse_rule()
        # final evaluation: every evaluation view with normals, saved beside its ground truth
        views, renders = fitter.evaluate_views(None, normals=True)
        for name, gt, out in renders:
            record.add_artifact(save_png(self.out_dir / "eval" / f"{name}.png", _side_by_side(gt, out)), "image")
        final: dict[str, Any] = {k: v for k, v in views.items()}
        empty = final["psnr_empty_scene"] = self.empty_scene_psnr()
        mesh, geo = fitter.evaluate_geometry(mesh_cfg.resolution, mesh_cfg, s.metrics)
        if mesh is not None and mesh_cfg.vertex_colors:
            # the colour net as seen head-on from outside, per vertex (in the images' colour space)
            mesh.colors = vertex_colors(fitter.field, mesh, self.device)
        final.update(geo)
        self.log_row("final", {**fitter.field.density.log_values(),
                               **{k: v for k, v in final.items() if not k.endswith("_views")}})
        if mesh is not None:
            # in the input's world coordinates (a loader's normalisation undone), for the user's own tools
            known = split.gt_points is not None and "diagonal" in geo
            self.save_mesh(mesh, GroundTruth(split.gt_mesh, split.full.gt_sdf, split.gt_points) if known else None,
                           geo.get("diagonal"), split.full.world_from_scene)
        coarse = {}
        if mesh is not None and mesh.n_faces and split.gt_points is not None:
            coarse["collapse_recall"] = rule.coarse_recall(mesh, split.gt_points)
        reasons = rule.reasons(views["psnr"], empty, mesh, geo.get("mesh_error"), split.full.bound_radius,
                               coarse.get("collapse_recall"))
        record.data["summary"].pop("collapse_reason", None)  # a resumed run's earlier verdict is stale
        self.close_summary(**fitter.field.density.log_values(), **final, **coarse, collapsed=bool(reasons),
                           **({"collapse_reason": "; ".join(reasons)} if reasons else {}))
        if gif.frames > 1:
            up = MultiViewSettings.from_config(self.cfg.dataset).up  # (a 3-vector; an axis name in the YAML)
            cams = turntable_cameras(split, gif.frames, gif.size, up, gif.elevation_deg)
            frames = [to_uint8(fitter.render_camera(c).rgb.numpy())
                      for c in tqdm(cams, desc="turntable", disable=not self.cfg.progress, unit="frame")]
            self.save_turntable("turntable_color.gif", frames)
            if mesh is not None:
                self.mesh_turntable("turntable_geometry.gif", mesh=mesh, up=up)
        # every output is written: only now may a collapsed fit stop the run
        if reasons:
            message = collapse_message(reasons, fitter.field.density.log_values(),
                                       fitter.occupancy.fraction() if fitter.occupancy is not None else None,
                                       fitter.step_count, mesh, failing=ev.fail_on_collapse)
            if ev.fail_on_collapse:
                raise CollapseError(message)
            print(f"warning: {message}", file=sys.stderr)
        if mesh is None:
            raise MeshingError(f"final mesh: {geo['mesh_error']}")


def run(cfg: DictConfig, record: RunRecord) -> None:
    """Fit, evaluate during training, and write the final mesh, metrics, images and GIFs
    (:class:`ImageFitRun`)."""
    ImageFitRun(cfg, record).run()
