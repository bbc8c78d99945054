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
distance to it ``mesh_error.npy`` and the ground truth ``gt_mesh.ply`` (:mod:`sdfrecon.evaluation.mesh_error`,
for the results viewer); ``turntable_color.gif`` (volume-rendered) and
``turntable_geometry.gif`` (the mesh); ``eval/<view>.png`` (ground truth | prediction | depth |
normal per evaluation view); ``checkpoint.pt`` (exact resume with ``resume=<run dir>``).
"""
from __future__ import annotations

import math
import sys
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig
from torch import Tensor

from sdfrecon.data.settings import MultiViewSettings
from sdfrecon.data.split import ViewSplit
from sdfrecon.evaluation.mesh_error import GroundTruth
from sdfrecon.evaluation.metrics import psnr
from sdfrecon.geometry.camera import Camera
from sdfrecon.geometry.meshing import MeshingError
from sdfrecon.geometry.poses import orbit_poses
from sdfrecon.geometry.silhouette_level import SilhouetteLevel
from sdfrecon.records.progress import progress
from sdfrecon.records.runs import RunRecord
from sdfrecon.tasks.fit_run import FitRun
from sdfrecon.tasks.image_eval import ViewRender
from sdfrecon.tasks.image_fitter import ImageFitter, build_fitter
from sdfrecon.tasks.images_settings import ImageTaskSettings


def turntable_cameras(split: ViewSplit, n_frames: int, size: int, up: Any,
                      elevation_deg: float = 30.0, radius_factor: float = 1.0) -> list[Camera]:
    """Cameras on a ring around the bounding sphere's centre at the training cameras' mean
    distance (times ``radius_factor``) and field of view, for a colour turntable of ``size × size``
    frames (scene coordinates, as the training cameras)."""
    ds = split.train
    c = ds.bound_center.double()
    dist = radius_factor * float(np.mean([float((cam.c2w[:3, 3].double() - c).norm()) for cam in ds.cameras]))
    cam0 = ds.cameras[0]
    fov = 2 * math.degrees(math.atan(cam0.width / (2 * cam0.fx)))
    # the dataset's up as it is (an axis name or any 3-vector: DTU and COLMAP captures have
    # [0, −1, 0]); a lookup of the three positive axes fell back to z and orbited the wrong axis
    up_v = up if isinstance(up, str) else [float(u) for u in up]
    poses = orbit_poses(n_frames, dist, elevation_deg, up_v, c.tolist())
    return [Camera.from_fov(size, size, fov, p) for p in poses]


def _side_by_side(gt: Tensor, out: ViewRender) -> np.ndarray:
    """Ground truth | prediction | depth | normal, one (H, 4W, 3) uint8 strip."""
    from sdfrecon.render.viz import colorize, to_uint8

    mask = out.opacity.numpy() > 0.5
    depth = to_uint8(colorize(out.depth.numpy(), mask))
    normal = to_uint8(np.where(mask[..., None], (out.normal.numpy() + 1) / 2, 1.0))
    return np.concatenate([to_uint8(gt.numpy()), to_uint8(out.rgb.numpy()), depth, normal], axis=1)


class ImageFitRun(FitRun):
    """``task=fit_images``: fit, evaluate held-out views (and the geometry, where the truth is
    known) during training, then every evaluation view beside its ground truth, the mesh (with
    vertex colours when ``task.mesh.vertex_colors``) in the input's world, its metrics, the colour
    and geometry turntables, and last the collapse rule (:mod:`sdfrecon.evaluation.collapse`): a collapsed
    fit is recorded as ``summary.collapsed`` with its ``collapse_reason`` and, when
    ``task.eval.fail_on_collapse``, raises :class:`~sdfrecon.training.loop.CollapseError` (the run is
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
        from sdfrecon.evaluation.collapse import collapse_message
        from sdfrecon.models.field import vertex_colors
        from sdfrecon.render.viz import save_png, to_uint8
        from sdfrecon.training.loop import CollapseError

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
                      for c in progress(cams, desc="turntable", disable=not self.cfg.progress, unit="frame")]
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
