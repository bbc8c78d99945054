"""The fitter of ``task=fit_images`` (:class:`ImageFitter`): the field, optimiser and training rays of
one fit, its start shape and one optimisation step (photometric, mask, background-match, eikonal,
curvature and off-surface terms); its evaluation is :class:`~sdfrecon.tasks.image_eval.ImageEvaluation`.
See :mod:`sdfrecon.tasks.fit_images` for the task."""
from __future__ import annotations

import math
import time
from dataclasses import InitVar, dataclass, field
from typing import Any

import torch
from omegaconf import DictConfig
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.root import to_plain
from sdfrecon.config.settings_base import as_settings
from sdfrecon.data.split import ViewSplit, load_multiview
from sdfrecon.geometry.mask_edges import near_mask_edge
from sdfrecon.models.field import SurfaceField
from sdfrecon.models.sdf import set_step
from sdfrecon.models.settings import sdf_settings
from sdfrecon.render.occupancy import OccupancyGrid, density_band
from sdfrecon.render.settings import Rays, RendererSettings
from sdfrecon.render.volume import ray_sphere_near_far
from sdfrecon.render.volume_renderer import VolumeRender, render_rays
from sdfrecon.tasks.image_eval import ImageEvaluation
from sdfrecon.tasks.images_settings import ImageTaskSettings, ImageTrainSettings
from sdfrecon.training.checkpoint import CheckpointMixin
from sdfrecon.training.loop import NanGuard
from sdfrecon.training.losses import curvature_loss, eikonal_loss, finite_differences, off_surface_loss
from sdfrecon.training.optim import make_optimizer, make_scheduler, ramp


def mask_keep(masks: Tensor, edge_px: int) -> Tensor:
    """Per pixel of coverage ``masks`` (N, H, W): 1.0 where the mask term applies, 0.0 within
    ``edge_px`` pixels (Chebyshev) of a coverage edge (:func:`~sdfrecon.geometry.mask_edges.near_mask_edge`:
    a step of at least ½); all ones for 0.

    A binary mask decides an edge pixel by its centre alone, while a volume-rendered ray that
    grazes a surface gathers opacity from a band a few β wide: matching such rays to 0 or 1 pulls
    the surface inward by a few β (−0.5% of the diagonal on the torus at 5 min). The silhouette is
    left to the photometric term there; the mask term still carves blobs away from the edges."""
    return (~near_mask_edge(masks, edge_px)).float()


@dataclass
class ImageFitter(ImageEvaluation, CheckpointMixin):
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
        """The curvature weight's schedule: 1 until ``curvature_decay[0]``, then linear to
        ``curvature_floor`` at ``curvature_decay[1]`` (constant 1 without one): smooth early, let
        detail in late. Steps of the schedule (:meth:`ImageTrainSettings.schedule_step`: a time
        budget's share of them)."""
        return self._decay(self.train.curvature_decay, self.train.curvature_floor)

    def volume_factor(self) -> float:
        """The volume weight's schedule, as :meth:`curvature_factor`'s over ``volume_decay``."""
        return self._decay(self.train.volume_decay)

    def view_factor(self) -> float:
        """The colour's view dependence: 0 until ``view_ramp[0]``, then linear to 1 at ``view_ramp[1]``
        (1 without a ramp), on the schedule's steps as :meth:`curvature_factor`."""
        return 1.0 if self.train.view_ramp is None else 1.0 - self._decay(self.train.view_ramp)

    def _decay(self, decay: tuple[int, int] | None, final: float = 0.0) -> float:
        if decay is None:
            return 1.0
        return ramp(self.train.schedule_step(self.step_count, self.train_seconds), *decay, final=final)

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
        w["volume"] *= self.volume_factor()
        self.field.color_net.set_view_weight(self.view_factor())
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
        pts, near = [], None
        if n_uni:
            pts.append(torch.rand(n_uni, 3, device=self.device) * 2 - 1)  # the network's box
        if n_near and out.points is not None and out.points.shape[0]:
            k = torch.randint(0, out.points.shape[0], (n_near,), device=self.device)
            near = self.field.to_net(out.points[k].detach())
            pts.append(near)
        if w["volume"] > 0 and near is not None:
            # a small inward pressure on the surface (the occupancy of the renderer's samples,
            # whose gradient lives within a few τ of the zero level): where the images say
            # nothing — the depth of a textureless face, a slot the silhouettes cannot carve, the
            # visual hull's fill between fins — the surface sinks until a term that sees it
            # (photometric, mask) holds it, instead of keeping the start's surplus volume
            tau = t.volume_width if t.volume_width is not None else self.fd_step()
            losses["volume"] = torch.sigmoid(-net(near) / tau).mean()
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

    # -- checkpoints --------------------------------------------------------------------------
    def module(self) -> SurfaceField:
        """The trained field (for :class:`~sdfrecon.training.checkpoint.CheckpointMixin`)."""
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
    split = load_multiview(to_plain(cfg.dataset), cfg.get("scene"), seed=int(cfg.seed),
                           progress=bool(cfg.get("progress", True)))
    return ImageFitter(split, to_plain(cfg.model), settings.train, to_plain(cfg.renderer), device)
