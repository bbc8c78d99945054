"""``task=render``: sphere-trace an analytic scene from every camera of the config.

Writes into the run directory ``views/rgb_NNN.png`` (and ``depth_NNN.png``) per view and
``turntable.gif``; logs per-view timings and statistics to ``metrics.jsonl``; the summary holds
seconds per frame (after the first, warm-up, frame), rays per second, mean iterations per ray
that meets the scene's bounds, and the hit rate.
"""
from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from sdfrecon.config.device import resolve_device
from sdfrecon.geometry.camera_settings import cameras_from_config
from sdfrecon.records.progress import progress
from sdfrecon.records.runs import RunRecord
from sdfrecon.render.surface import SurfaceRenderOptions, render_surface
from sdfrecon.render.viz import colorize, save_gif, save_png
from sdfrecon.scenes.build import build_scene
from sdfrecon.tasks.render_settings import RenderTaskSettings


def run(cfg: DictConfig, record: RunRecord) -> None:
    """Render ``cfg.scene`` from ``cfg.camera`` with ``cfg.renderer``; record everything."""
    device = resolve_device(cfg.device)
    opts = SurfaceRenderOptions.from_config(cfg.renderer)
    task = RenderTaskSettings.from_config(cfg.task)
    scene = build_scene(cfg.scene, device=device)
    cameras = cameras_from_config(cfg.camera)
    out_dir = Path(record.dir)
    record.update_summary(device=str(device), n_primitives=len(scene), primitives=scene.counts(),
                          n_views=len(cameras), width=cameras[0].width, height=cameras[0].height)
    frames, secs, iters, hits, traced = [], [], [], [], []
    for i, cam in enumerate(progress(cameras, desc=f"render {scene.name}", disable=not cfg.progress,
                                 unit="view")):
        out = render_surface(scene, cam, opts)
        active = out.trace.iterations > 0
        mean_it = float(out.trace.iterations[active].float().mean()) if bool(active.any()) else 0.0
        secs.append(out.seconds)
        iters.append(mean_it)
        hits.append(out.trace.hit_rate)
        traced.append(float(active.float().mean()))
        record.log_metrics(step=i, seconds=out.seconds, rays_per_second=out.mask.numel() / out.seconds,
                           mean_iterations=mean_it, hit_rate=out.trace.hit_rate)
        if out.rgb is not None:
            frames.append(out.rgb)
        if task.save_views:
            if out.rgb is not None:
                record.add_artifact(save_png(out_dir / "views" / f"rgb_{i:03d}.png", out.rgb), "image")
            if task.save_depth:
                record.add_artifact(save_png(out_dir / "views" / f"depth_{i:03d}.png",
                                             colorize(out.depth, out.mask)), "image")
        record.heartbeat()
    if task.gif and len(frames) > 1:
        record.add_artifact(save_gif(out_dir / "turntable.gif", frames, fps=task.fps), "gif")
    timed = secs[1:] if len(secs) > 1 else secs  # the first frame includes warm-up (grid build)
    spf = sum(timed) / len(timed)
    record.update_summary(seconds_per_frame=spf, first_frame_seconds=secs[0],
                          rays_per_second=cameras[0].width * cameras[0].height / spf,
                          mean_iterations=sum(iters) / len(iters), hit_rate=sum(hits) / len(hits),
                          traced_fraction=sum(traced) / len(traced))
