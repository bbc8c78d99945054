"""``task=fit_points``: fit a neural SDF to a point cloud, then mesh and score it.

Losses (weights in ``task.train.weights``): surface |f(p)| on the points; eikonal (‖∇f‖ − 1)² on
uniform samples of the box, on samples near the points and (optionally) on the points; the
assignment's off-surface exp(−100·|f|) on the uniform samples; free space, relu(δ − margin − |f|)
on the off-surface samples, δ their distance to the nearest data point (no surface where there is
no data: :func:`~sdfrecon.training.losses.free_space_loss`); a normal term where the data has normals
(or, with ``estimate_normals_k``, normals up to sign estimated from the points); optionally SAL's
sign-agnostic | |f| − δ | on the near samples. Without normals the eikonal weight decays
(``eikonal_raw``, :meth:`PointFitter.eikonal_factor`) so thin parts can sharpen. Any SDF network (``model/sdf``: the MLPs, or the grids of :mod:`sdfrecon.models.grid_sdf` with
their coarse-to-fine levels and grid learning rate). The network works in normalised coordinates
(:class:`~sdfrecon.data.points.Normalization`); meshes and metrics are reported in the input's
original coordinates.

Points with sensor origins (a scan, :mod:`sdfrecon.geometry.view_rays`): the noise estimated from the
points scales the margins, normals are estimated and turned toward their sensor (then oriented,
and trusted only on planar neighbourhoods the ray meets squarely),
samples on the view segments get the signed free-space bound, samples behind the points the bound
signed where the carving says outside (the term ``behind``, weighted by ``weights.rays``), and with
``rim_thickness`` the space past a plate's thickness read off its rim is outside (the term ``rim``,
:mod:`sdfrecon.geometry.rim_thickness`); the carving grid takes the free voxels the segments cross as
outside, and with ``block_hidden`` its flood skips the voxels no sensor saw (``task.train.scan``).

Outputs in the run directory: ``mesh.ply``, ``mesh_error.npy`` (each vertex's distance to the
ground truth, a fraction of its diagonal), ``mesh_support.npy`` (each vertex's distance to the
nearest input point, input units: where the fit closed unseen surface) and ``gt_mesh.ply`` (for the viewer's error colours and
overlay), ``turntable.gif`` (mesh), ``points.gif`` (input), ``checkpoint.pt``; ``metrics.jsonl``; the summary.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from scipy.spatial import cKDTree
from torch import Tensor, nn

from sdfrecon.config.root import to_plain
from sdfrecon.config.settings_base import as_settings
from sdfrecon.data.points import Normalization, PointCloud, estimate_normals, estimate_normals_and_planarity, load_point_cloud
from sdfrecon.data.points_settings import PointDatasetSettings
from sdfrecon.evaluation.mesh_error import GroundTruth, save_npy
from sdfrecon.evaluation.metrics import surface_metrics
from sdfrecon.evaluation.thickness import PlateProbe
from sdfrecon.geometry.carving import in_voxels, scan_carving
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.geometry.mesh_clean import drop_unsupported_components
from sdfrecon.geometry.meshing import MeshingError, extract_mesh, part_thickness, resolution_for
from sdfrecon.geometry.rim_thickness import rim_thickness
from sdfrecon.geometry.view_rays import ViewRays, estimate_noise
from sdfrecon.models.sdf import param_groups, sdf_from_config, set_step
from sdfrecon.models.settings import sdf_settings
from sdfrecon.records.runs import RunRecord
from sdfrecon.tasks.fit_run import FitRun
from sdfrecon.tasks.fit_settings import MetricsSettings
from sdfrecon.tasks.points_settings import MeshSettings, PointTaskSettings, PointTrainSettings
from sdfrecon.training.checkpoint import CheckpointMixin
from sdfrecon.training.loop import NanGuard
from sdfrecon.training.losses import (behind_plate_loss, curvature_loss, eikonal_loss, finite_differences, free_space_loss,
                                      normal_loss, off_surface_loss, surface_loss, unsigned_distance_loss)
from sdfrecon.training.optim import make_optimizer, make_scheduler, ramp


@dataclass
class PointFitter(CheckpointMixin):
    """The model, optimiser and data of one fit; ``step()`` advances training by one step.
    ``train``: the ``task.train`` settings (a :class:`PointTrainSettings`, or a dict / DictConfig
    of its keys, checked on construction)."""

    cloud: PointCloud
    norm: Normalization
    model_cfg: dict
    train: PointTrainSettings
    device: torch.device
    model: nn.Module = field(init=False)
    step_count: int = 0
    train_seconds: float = 0.0
    pretrained: bool = False

    def __post_init__(self) -> None:
        self.train = t = as_settings(PointTrainSettings, self.train)
        self.model = sdf_from_config(self.model_cfg).to(self.device)
        pts = self.norm.to_net(self.cloud.points)
        self.points = torch.as_tensor(pts, dtype=torch.float32, device=self.device)
        self.normals = None if self.cloud.normals is None else \
            torch.as_tensor(self.cloud.normals, dtype=torch.float32, device=self.device)
        # a raw scan: normals up to sign from the points' neighbourhoods, for the normal term in its
        # sign-agnostic form (1 − |cos|)
        k = t.estimate_normals_k
        self.oriented = self.normals is not None
        if self.normals is None and k:
            self.normals = torch.as_tensor(estimate_normals(pts, k), dtype=torch.float32, device=self.device)
        # nearest-data distances for the free-space term: a k-d tree over the points (network
        # units; queried on the CPU, a few thousand samples a step), and the sampling spacing (the
        # median distance from a point to its nearest neighbour) that scales its margin
        self.tree = cKDTree(pts)
        sub = pts[np.random.default_rng(0).permutation(len(pts))[:4096]]
        self.spacing = float(np.median(self.tree.query(sub, k=2)[0][:, 1]))
        self.free_margin = t.free_space_margin * self.spacing
        self.noise = self.rays = self.normal_weight = self.rim = None
        self.trusted_share = 1.0  # the share of the points whose normal the normal term uses (read once: no sync a step)
        self.reach = self.spacing
        self._plates: PlateProbe | None = None
        sc = t.scan
        if self.cloud.origins is not None and sc.used:
            self._use_origins(pts, sc)
        # occupancy carving: free space connected to the box's boundary is outside, where the
        # free-space term becomes signed (a raw scan's film between thin parts flips to outside)
        c, rays_sign = t.carve, sc.behind_sign == "rays"
        self.carving, crossed = scan_carving(
            self.tree, c.clearance * self.spacing, c.resolution, self.rays, self.spacing, self.reach,
            block_hidden=sc.block_hidden, unknown_pixels=sc.unknown_pixels, hidden_erode=sc.hidden_erode,
            hidden_enclosed=sc.hidden_enclosed, hidden_pairs=sc.hidden_pairs, bound_depth=sc.bound_depth * self.spacing if sc.hidden_bound else np.inf,
            near_walls=sc.near_walls, carve_rays=sc.carve_rays, want_crossed=rays_sign) if c.clearance else (None, None)
        # what signs the bound behind the points (None: the carving)
        self.behind_grid = torch.as_tensor(crossed, device=self.device) if rays_sign and crossed is not None else None
        # the grids' learning rate is this times lr (the dense grids, or an MLP's grid of offsets)
        lr_factor = sdf_settings(self.model_cfg).lr_factor
        # a residual grid (model.sdf.residual_resolution) moves only near the data, and only on a scan:
        # on clean samples the MLP alone is at the floor and the grid costs steps (README, The grid of offsets)
        for m in self.model.modules():
            if hasattr(m, "set_support"):
                if self.rays is not None and sc.residual:
                    m.set_support(self.points, t.residual_support)
                else:
                    m.switch_off()
        self.opt = make_optimizer(param_groups(self.model, t.lr, lr_factor), t)
        self.sched = make_scheduler(self.opt, t, t.steps, clock=lambda count: t.schedule_step(count, self.train_seconds))
        self.guard = NanGuard(t.max_nan_steps)
        self.last_losses: dict[str, float] = {}
        self.specks_dropped = 0  # components the last mesh lost to drop_unsupported_components

    def _use_origins(self, pts: np.ndarray, sc: Any) -> None:
        """A scan with sensor origins: the noise estimated from the points scales the margins; normals estimated,
        turned toward their sensor, trusted where planar and met squarely; the view segments (short of their points)."""
        self.noise = estimate_noise(pts, sc.normals_k)
        self.reach = reach = max(self.noise, self.spacing)
        self.free_margin = self.train.free_space_margin * reach
        self.rays = ViewRays(pts, self.norm.to_net(self.cloud.origins), sc.ray_stop * reach)
        if self.normals is None and sc.orient_normals:
            n, planar = estimate_normals_and_planarity(pts, sc.normals_k)
            n = self.rays.orient(n)
            # the normal term only where planar and met squarely (a rod's line, a grazing return: the other terms)
            trusted = (planar >= sc.normals_min_planarity) & (self.rays.facing(n) >= sc.normals_min_cos)
            self.normals = torch.as_tensor(n, dtype=torch.float32, device=self.device)
            self.normal_weight = torch.as_tensor(trusted, dtype=torch.float32, device=self.device)
            self.trusted_share = float(trusted.mean())
            self.oriented = True
            if sc.rim_thickness:  # the thickness behind each point, from the nearest closed rim (inf: none)
                h = rim_thickness(pts, n, trusted, self.noise, self.spacing)
                self.rim = [torch.as_tensor(a[np.isfinite(h)], dtype=torch.float32, device=self.device) for a in (pts, n, h)]

    def _hidden(self, x: Tensor) -> dict[str, Tensor | None]:
        """The free-space term's ``unknown`` and ``cap`` at samples x (N, 3) (:meth:`OutsideCarving.hidden_terms`)."""
        cap = self.train.scan.shadow_cap
        return {} if self.carving is None else self.carving.hidden_terms(x, None if cap is None else cap * self.reach)

    def describe_scan(self) -> dict[str, float]:
        """What the fit read off a scan (empty without origins): the noise and point spacing (input units), the shares
        of trusted normals, of usable view segments, of the box hidden from every sensor and of rim-measured points."""
        walls = None if self.carving is None or self.rays is None else self.carving.blocked
        return {} if self.rays is None else {
            "noise": self.noise / self.norm.scale, "spacing": self.spacing / self.norm.scale,
            "normals_trusted": self.trusted_share, "rays_usable": self.rays.usable,
            **({} if walls is None else {"hidden_frac": float(walls.mean())}),
            **({} if self.rim is None else {"rim_frac": len(self.rim[0]) / len(self.points)})}

    # -- initialisation ----------------------------------------------------------------------
    def pretrain_sphere(self) -> None:
        """The assignment's initialisation: regress the SDF of a sphere (once; not on resume)."""
        steps, r = self.train.pretrain_sphere_steps, self.train.pretrain_radius
        if steps <= 0 or self.pretrained:
            self.pretrained = True
            return
        opt = torch.optim.Adam(self.model.parameters(), lr=1e-4)
        for _ in range(steps):
            x = torch.rand(4096, 3, device=self.device) * 2 - 1
            loss = (self.model(x) - (x.norm(dim=-1) - r)).abs().mean()
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        self.pretrained = True

    # -- training ---------------------------------------------------------------------------
    def step(self) -> dict[str, float]:
        """One optimisation step; returns the loss terms (a skipped NaN step returns them too)."""
        t = self.train
        set_step(self.model, self.step_count)  # coarse-to-fine grids use more levels as steps pass
        w = t.weights.as_dict()
        w["eikonal"] *= self.eikonal_factor()
        n = self.points.shape[0]
        b = min(t.batch_points, n)
        idx = torch.randperm(n, device=self.device)[:b] if b < n else torch.arange(n, device=self.device)
        p = self.points[idx]
        n_near, n_uni = t.n_near, t.n_uniform
        off = []
        if n_near:
            src = p[torch.randint(0, b, (n_near,), device=self.device)]
            off.append(src + torch.randn_like(src) * t.near_sigma)
        if n_uni:
            off.append(torch.rand(n_uni, 3, device=self.device) * 2 - 1)
        want_normals = w["normal"] > 0 and self.normals is not None
        eik_surface = w["eikonal"] > 0 and t.eikonal_on_surface
        surface_grad = want_normals or eik_surface
        need_grad = w["eikonal"] > 0 or want_normals
        # spatial gradients (a double backward, ~3× a plain pass) only for points whose loss uses them
        if surface_grad:
            x = torch.cat([p] + off)
            d, g = self.model.sdf_and_gradient(x)
            d_s, d_off, g_s, g_off = d[:b], d[b:], g[:b], g[b:]
        else:
            d_s, g_s = self.model(p), None
            if off and need_grad:
                d_off, g_off = self.model.sdf_and_gradient(torch.cat(off))
            elif off:
                d_off, g_off = self.model(torch.cat(off)), None
            else:
                d_off = g_off = None
        losses = {"surface": surface_loss(d_s)}
        g_eik = [g for g in (g_s if eik_surface else None, g_off) if g is not None]
        if w["eikonal"] > 0 and g_eik:
            losses["eikonal"] = eikonal_loss(torch.cat(g_eik))
        if w["off_surface"] > 0 and n_uni:
            losses["off_surface"] = off_surface_loss(d_off[-n_uni:], t.off_surface_scale)
        if (w["free_space"] > 0 or w["unsigned"] > 0) and off:
            x_off = torch.cat(off).detach()
            # one thread: a few thousand queries take ~1.4 ms, less than starting a pool each step
            delta = torch.as_tensor(self.tree.query(x_off.cpu().numpy(), workers=1)[0], dtype=torch.float32,
                                    device=self.device)
            if w["free_space"] > 0:
                losses["free_space"] = free_space_loss(d_off, delta, self.free_margin, None if self.carving is None
                                                       else self.carving.outside(x_off), **self._hidden(x_off))
            if w["unsigned"] > 0 and n_near:  # the near samples come first in d_off
                losses["unsigned"] = unsigned_distance_loss(d_off[:n_near], delta[:n_near])
        n_rays = t.scan.ray_samples if self.rays is not None else 0
        if n_rays and w["rays"] > 0:
            # a scan's view segments are outside: the free-space bound, signed
            x_ray = self.rays.sample(n_rays, self.device)
            d_ray = self.model(x_ray)
            delta_r = torch.as_tensor(self.tree.query(x_ray.cpu().numpy(), workers=1)[0], dtype=torch.float32,
                                      device=self.device)
            # the cap: only the sign is sure on a segment, which may pass an unseen surface nearer than any point
            cap = None if t.scan.ray_cap is None else t.scan.ray_cap * self.reach
            losses["rays"] = free_space_loss(d_ray, delta_r, self.free_margin, torch.ones_like(delta_r, dtype=torch.bool),
                                             cap=cap)
        n_behind = t.scan.behind_samples if self.rays is not None else 0
        if n_behind and w["rays"] > 0:
            # behind a seen point nothing was seen: the free-space bound there, signed where the
            # carving's flood reached, keeps a surface seen from one side (a plate seen from
            # above) from growing a solid beneath it that no sample would otherwise visit
            x_b = self.rays.behind(n_behind, self.device, t.scan.behind_depth * self.reach)
            d_b = self.model(x_b)
            delta_b = torch.as_tensor(self.tree.query(x_b.cpu().numpy(), workers=1)[0], dtype=torch.float32,
                                      device=self.device)
            outside_b = None if self.carving is None else \
                self.carving.outside(x_b) if self.behind_grid is None else in_voxels(self.behind_grid, x_b)
            # behind_unsigned=false: no bound where nothing says outside
            losses["behind"] = free_space_loss(d_b, delta_b, self.free_margin, outside_b,
                                               outside_only=not t.scan.behind_unsigned, **self._hidden(x_b))
        if self.rim is not None and len(self.rim[0]) and t.scan.rim_samples and w["rays"] > 0:
            losses["rim"] = behind_plate_loss(self.model, *self.rim, self.reach, t.scan.rim_samples)
        if w["curvature"] > 0 and n_near:
            # mean |Δf| by central differences on the near samples: bumps cost, flat faces do not
            _, lap = finite_differences(self.model, off[0], t.curvature_step, laplacian=True)
            losses["curvature"] = curvature_loss(lap)
        if w["residual"] > 0:
            rough = [m.roughness() for m in self.model.modules() if hasattr(m, "roughness") and m.is_on]
            if rough:  # the grid of offsets, smooth unless the data asks (sdfrecon/models/residual_grid.py)
                losses["residual"] = sum(rough)
        if want_normals:
            losses["normal"] = normal_loss(g_s, self.normals[idx], oriented=self.oriented,
                                           weight=None if self.normal_weight is None else self.normal_weight[idx])
        total = sum(w["rays" if k in ("behind", "rim") else k] * v for k, v in losses.items())
        self.opt.zero_grad(set_to_none=True)
        total.backward()
        if self.guard.check(total.detach(), self.model, self.step_count):
            self.opt.step()
        self.sched.step()
        self.step_count += 1
        self.last_losses = {k: float(v.detach()) for k, v in losses.items()} | {"loss": float(total.detach())}
        return self.last_losses

    def eikonal_factor(self) -> float:
        """The eikonal weight's factor at this step: 1 with oriented normals and the normal term on (a scan's only when
        ``scan.hold_eikonal_share`` of them are trusted); else ``eikonal_raw`` = [a, b, f]: 1 until schedule step a, then
        linear to f at b (a strong eikonal shapes a clean SDF, a weak one lets thin parts sharpen, not balloon)."""
        sched = self.train.eikonal_raw
        # (the share is 1 where the normals are the data's own: held whatever the threshold)
        held = self.oriented and self.train.weights.normal > 0 and self.trusted_share >= self.train.scan.hold_eikonal_share
        if held or sched is None:
            return 1.0
        return ramp(self.train.schedule_step(self.step_count, self.train_seconds), *sched)

    # -- outputs ----------------------------------------------------------------------------
    def mesh(self, resolution: int, mesh_cfg: MeshSettings | Mapping[str, Any]) -> tuple[Mesh, Any]:
        """Marching-cubes mesh of the current SDF in the input's original coordinates
        (``mesh_cfg``: the ``task.mesh`` settings, or a mapping of some of its keys)."""
        ms = as_settings(MeshSettings, mesh_cfg)
        box = ms.box
        self.model.eval()
        try:
            m, stats = extract_mesh(self.model, resolution=resolution, lo=(-box,) * 3, hi=(box,) * 3,
                                    block=ms.block, skip_factor=ms.skip_factor, device=self.device,
                                    largest_component=ms.largest_component)
        finally:
            self.model.train()
        # specks raised around a few stray returns: the components almost no data point supports
        m, self.specks_dropped = drop_unsupported_components(
            m, self.points.cpu().numpy(), self.UNSEEN_REACH * max(self.noise or 0.0, self.spacing), ms.min_points)
        return m.transformed(1.0 / self.norm.scale, self.norm.center), stats

    def mesh_resolution(self, mesh_cfg: MeshSettings | Mapping[str, Any]) -> tuple[int, float]:
        """The final mesh's resolution and the thinnest part it was chosen for (network units;
        inf when every part is thicker than the probe): ``mesh.resolution``, raised until the
        thinnest part (5th percentile of the thickness behind the data points,
        :func:`~sdfrecon.geometry.meshing.part_thickness`) gets ``mesh.cells_across`` cells, at most
        ``mesh.max_resolution``. A part thinner than a cell can fall between the grid points."""
        ms = as_settings(MeshSettings, mesh_cfg)
        base, across, top, box = ms.resolution, ms.cells_across, ms.max_resolution, ms.box
        if not across or top <= base:
            return base, float("inf")
        sub = self.points[torch.randperm(len(self.points), generator=torch.Generator().manual_seed(0))[:4000]
                          .to(self.device)]
        self.model.eval()
        try:  # deeper than this, a part is resolved at the base resolution anyway
            t = part_thickness(self.model, sub, max_depth=4.0 * float(across) * 2.0 * box / base)
        finally:
            self.model.train()
        finite = t[np.isfinite(t)]
        # a few percent of the points must agree: single probes through a corner are not a part
        thin = float(np.percentile(finite, 5)) if len(finite) >= 0.02 * len(t) and len(finite) else float("inf")
        return resolution_for(thin, (-box,) * 3, (box,) * 3, float(across), base, top), thin

    def evaluate(self, resolution: int, mesh_cfg: MeshSettings | Mapping[str, Any],
                 metrics_cfg: MetricsSettings | Mapping[str, Any], n_samples: int | None = None
                 ) -> tuple[Mesh | None, dict[str, float]]:
        """Mesh the SDF and score it against the ground truth (``n_samples``: None, the metrics'
        own); a failed extraction is reported in the returned metrics as ``mesh_error`` instead
        of raising."""
        metrics = as_settings(MetricsSettings, metrics_cfg)
        try:
            m, stats = self.mesh(resolution, mesh_cfg)
        except MeshingError as e:
            return None, {"mesh_error": str(e)}  # type: ignore[dict-item]
        c = self.cloud
        gt = c.held_out if c.held_out is not None else c.points
        gtn = c.held_out_normals if c.held_out is not None else c.normals
        res = surface_metrics(m, gt_points=gt, gt_normals=gtn, gt_mesh=c.gt_mesh, gt_sdf=c.gt_sdf,
                              held_out=gt, diagonal=c.diagonal,
                              tau_frac=metrics.tau_frac, n_samples=int(n_samples or metrics.n_samples))
        res["mesh_seconds"] = stats.seconds
        res["specks_dropped"] = self.specks_dropped
        res["mesh_evaluated_fraction"] = stats.evaluated_fraction
        res["unseen_area_frac"] = float(self.support(m)[1])
        if c.gt_mesh is not None:
            if self._plates is None:  # the truth's plates, probed once
                self._plates = PlateProbe(c.gt_mesh, n_probe=2000)
            res |= self._plates.measure(m)
        return m, res

    #: a mesh point farther than this many × max(noise, spacing) from every data point is unseen
    UNSEEN_REACH = 3.0

    def support(self, mesh: Mesh) -> tuple[np.ndarray, float]:
        """Which parts of ``mesh`` (original coordinates) the data saw: each vertex's distance to
        the nearest data point (V,), original units, and the share of the mesh's area farther than
        :attr:`UNSEEN_REACH` × max(noise, spacing) from every point (surface the fit closed where
        no sensor looked: a completeness map, not a measured surface)."""
        if mesh.n_faces == 0:
            return np.zeros(len(mesh.vertices)), 0.0
        d_net = self.tree.query(self.norm.to_net(mesh.vertices), workers=-1)[0]
        reach = self.UNSEEN_REACH * max(self.noise or 0.0, self.spacing)
        tri = mesh.vertices[mesh.faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        unseen = (d_net[mesh.faces] > reach).mean(1)  # a face's share of unseen corners
        return d_net / self.norm.scale, float((area * unseen).sum() / max(area.sum(), 1e-300))

    # -- checkpoints --------------------------------------------------------------------------
    def module(self) -> nn.Module:
        """The trained network (for :class:`~sdfrecon.training.checkpoint.CheckpointMixin`)."""
        return self.model

    def extra_state(self) -> dict[str, Any]:
        """The normalisation, for readers of the checkpoint."""
        return {"normalization": self.norm.as_dict()}


def build_fitter(cfg: DictConfig, device: torch.device, settings: PointTaskSettings | None = None) -> PointFitter:
    """Load the data of ``cfg.dataset`` and build a :class:`PointFitter` for it (``settings``:
    those of ``cfg.task``, read and checked here when not given)."""
    settings = settings or PointTaskSettings.from_config(cfg.task)
    cloud = load_point_cloud(to_plain(cfg.dataset), cfg.get("scene"), seed=int(cfg.seed))
    norm = Normalization.fit(cloud.points, settings.box_fill)
    return PointFitter(cloud, norm, to_plain(cfg.model.sdf), settings.train, device)


class PointFitRun(FitRun):
    """``task=fit_points``: fit, evaluate against the held-out points during training, then the
    final mesh (at the resolution its thinnest part needs), its metrics and the turntables of
    the mesh and of the points."""

    SETTINGS = PointTaskSettings

    def build_fitter(self) -> PointFitter:
        return build_fitter(self.cfg, self.device, self.settings)

    def subject(self) -> str:
        return self.fitter.cloud.name

    def describe(self) -> dict[str, Any]:
        c = self.fitter.cloud
        return dict(dataset=c.name, source=c.source, n_train=len(c.points),
                    n_held_out=0 if c.held_out is None else len(c.held_out), has_normals=c.normals is not None,
                    normalization=self.fitter.norm.as_dict(), **({"scan": sc} if (sc := self.fitter.describe_scan()) else {}),
                    parameters=sum(p.numel() for p in self.fitter.model.parameters()))

    def evaluate(self, tag: str) -> dict[str, Any]:
        s = self.settings
        res = s.eval.resolution or self.fitter.mesh_resolution(s.mesh)[0]
        return {**self.fitter.evaluate(res, s.mesh, s.metrics, s.eval.n_samples)[1], "mesh_resolution": res}

    def finish(self) -> None:
        fitter, c, s = self.fitter, self.fitter.cloud, self.settings
        resolution, thinnest = fitter.mesh_resolution(s.mesh)
        mesh, metrics = fitter.evaluate(resolution, s.mesh, s.metrics)
        # the thinnest part probed, in the input's units (None: every part thicker than the probe)
        metrics |= {"mesh_resolution": resolution,
                    "thinnest_part": thinnest / fitter.norm.scale if np.isfinite(thinnest) else None}
        if mesh is None:
            raise MeshingError(f"final mesh: {metrics['mesh_error']}")
        self.log_row("final", metrics)
        # where the data saw the surface: each vertex's distance to the nearest input point
        support, _ = fitter.support(mesh)
        self.record.add_artifact(save_npy(self.out_dir / "mesh_support.npy", support.astype(np.float32)), "support")
        # per-vertex error and the ground truth beside the mesh, for the viewer's colours and overlay
        self.save_mesh(mesh, GroundTruth(c.gt_mesh, c.gt_sdf, c.held_out if c.held_out is not None else c.points),
                       float(metrics["diagonal"]))
        self.close_summary(**metrics)
        if s.gif.frames > 1:
            up = PointDatasetSettings.from_config(self.cfg.dataset).up  # (a 3-vector; an axis name in the YAML)
            self.mesh_turntable("turntable.gif", mesh=mesh, up=up)
            self.mesh_turntable("points.gif", points=c.points, up=up)


def run(cfg: DictConfig, record: RunRecord) -> None:
    """Fit, evaluate during training, and write the final mesh, metrics and pictures."""
    PointFitRun(cfg, record).run()
