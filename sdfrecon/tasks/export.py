"""``task=export``: mesh, clean, colour and texture a finished run without training again.

``python -m sdfrecon task=export run=<run directory or id>`` reads the run's record (its resolved
``config``) and ``checkpoint.pt``, rebuilds its fitter (the dataset too: the training cameras and
masks give the silhouette level and the visibility test), loads the weights and writes into
``<run>/export/<YYYYmmdd-HHMMSS>/`` (:func:`export_dir`, chosen by the command line) with a record
of its own (task ``export``, ``source``: the run's id, directory and task):

- ``mesh.ply``: marching cubes at ``task.resolution`` in tiles (bounded memory,
  :func:`~sdfrecon.geometry.meshing.extract_tiled`) at ``task.level``, cleaned by ``task.clean``
  (:mod:`sdfrecon.geometry.mesh_clean`), in the input's world coordinates (as the run's own
  ``mesh.ply``), with vertex colours from the colour net for image runs;
- image runs with ``task.texture.enabled``: ``textured.obj`` + ``textured.mtl`` + ``textured.png``
  and ``textured.glb`` (the texture embedded), baked from the colour net
  (:mod:`sdfrecon.geometry.texture`);
- image runs with ``task.views.enabled``: views along an orbit (or from the run's own held-out or
  training cameras, or those of another dataset: ``task.views.path``) rendered by the run's volume renderer, ``views/<rgb|depth|normal>_NNN.png`` and a GIF and an MP4 of each (:func:`_views`).

A run that is not a completed fit with a checkpoint is a :class:`ConfigError` naming ``run``.
"""
from __future__ import annotations

import time
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from sdfrecon.config.device import resolve_device
from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.mesh import Mesh
from sdfrecon.records.runs import EXPORTS_NAME, RunRecord, read_record
from sdfrecon.training.checkpoint import CHECKPOINT_NAME

if TYPE_CHECKING:
    from sdfrecon.tasks.export_settings import ExportViewSettings

#: the tasks whose runs hold a model to export
EXPORTABLE = ("fit_images", "fit_points")


def source_run(cfg: DictConfig) -> tuple[Path, dict[str, Any]]:
    """The run ``cfg.run`` names (a run directory, or a run id under ``cfg.runs_dir``: its path with
    ``/`` as ``--``) and its record; a ConfigError naming ``run`` unless it is a completed
    fit_images or fit_points run that kept its checkpoint."""
    value = cfg.get("run")
    if value is None or not str(value).strip():
        raise ConfigError("run", "task=export needs run=<run directory or run id>")
    given = Path(str(value))
    by_id = Path(str(cfg.runs_dir)).joinpath(*str(value).split("--"))
    d = given if given.is_dir() else by_id if by_id.is_dir() else None
    if d is None:
        raise ConfigError("run", f"{value!r}: neither a run directory nor the id of a run under {cfg.runs_dir}")
    try:
        rec = read_record(d)
    except FileNotFoundError:
        raise ConfigError("run", f"{d}: no run.json there (not a run directory)") from None
    except ValueError as e:
        raise ConfigError("run", str(e)) from e
    task = rec.get("task")
    if task not in EXPORTABLE:
        raise ConfigError("run", f"{d}: a {task} run; only {' and '.join(EXPORTABLE)} runs hold a model to export")
    if rec.get("status") != "completed":
        raise ConfigError("run", f"{d}: the run is {rec.get('status')}, not completed: nothing finished to export "
                          f"(continue it with task={task} resume={d}, then export it)")
    if not (d / CHECKPOINT_NAME).is_file():
        keep = OmegaConf.select(OmegaConf.create(rec.get("config") or {}), "task.train.keep_checkpoint", default="?")
        raise ConfigError("run", f"{d}: no {CHECKPOINT_NAME}: the run kept none (task.train.keep_checkpoint={keep}), so "
                          "there is no model to export; train again with task.train.keep_checkpoint=weights")
    if not isinstance(rec.get("config"), dict) or "task" not in rec["config"]:
        raise ConfigError("run", f"{d / 'run.json'}: holds no resolved config to rebuild the model from")
    return d, rec


def export_dir(source: Path, now: datetime | None = None) -> Path:
    """A new directory for an export of run ``source``: ``<source>/export/<YYYYmmdd-HHMMSS>`` (with
    ``-2``, ``-3``, … when one of that second exists)."""
    base = source / EXPORTS_NAME / (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    out, k = base, 1
    while out.exists():
        k += 1
        out = base.with_name(f"{base.name}-{k}")
    return out


def load_fitter(src_cfg: DictConfig, task: str, checkpoint: Path, device: torch.device) -> Any:
    """The run's fitter (an :class:`~sdfrecon.tasks.image_fitter.ImageFitter` or a
    :class:`~sdfrecon.tasks.fit_points.PointFitter`) rebuilt from its resolved config, with the
    checkpoint's weights (full or weights-only: the optimiser is not needed) and counters."""
    from sdfrecon.training.checkpoint import load_checkpoint
    from sdfrecon.training.loop import seed_everything

    try:
        st = load_checkpoint(checkpoint)
    except ConfigError as e:
        raise ConfigError("run", str(e).split(": ", 1)[1]) from e
    seed_everything(int(src_cfg.get("seed", 0)))
    if task == "fit_images":
        from sdfrecon.tasks.image_fitter import build_fitter
    else:
        from sdfrecon.tasks.fit_points import build_fitter
    if task == "fit_images" and OmegaConf.select(src_cfg, "task.train.start", default=None) is not None:
        # the start shape (a visual hull: seconds of carving) is in the checkpoint already, as the
        # grid SDF's prior buffer; starting from the sphere builds the same modules without it
        src_cfg = src_cfg.copy()
        OmegaConf.update(src_cfg, "task.train.start", "sphere")
    fitter = build_fitter(src_cfg, device)
    if st.get("model_cfg") != fitter.model_cfg:
        raise ConfigError("run", f"{checkpoint}: made with another model config than run.json's")
    module = fitter.module()
    own = module.state_dict()
    # a weights-only checkpoint's float16 grids back to the model's dtypes
    module.load_state_dict({k: v.to(own[k].dtype) if k in own and isinstance(v, torch.Tensor) else v
                            for k, v in st["model"].items()})
    fitter.step_count = int(st["step"])
    if getattr(fitter, "occupancy", None) is not None and "occupancy" in st:
        fitter.occupancy.load_state_dict(st["occupancy"])
    module.eval()
    return fitter


def _bar(cfg: DictConfig, desc: str, unit: str) -> Callable:
    from sdfrecon.records.progress import progress

    return lambda it, total=None: progress(it, desc=desc, total=total, disable=not cfg.progress, unit=unit)


def run(cfg: DictConfig, record: RunRecord) -> None:
    """Export the run ``cfg.run`` into ``record``'s directory (see the module docstring)."""
    from sdfrecon.geometry.mesh_clean import decimate, drop_small_components, drop_unseen
    from sdfrecon.geometry.meshing import extract_tiled
    from sdfrecon.geometry.silhouette_level import SilhouetteLevel
    from sdfrecon.models.field import vertex_colors
    from sdfrecon.tasks.export_settings import ExportTaskSettings

    s = ExportTaskSettings.from_config(cfg.task)
    src_dir, src = source_run(cfg)
    task = src["task"]
    images = task == "fit_images"
    if s.clean.visible_only and not images:
        raise ConfigError("task.clean.visible_only", f"{src_dir} is a {task} run: it has no cameras to test against")
    if s.views.enabled and not images:
        raise ConfigError("task.views.enabled", f"{src_dir} is a {task} run: it has no colour net and no "
                          "cameras to render views from")
    record.data["source"] = {"id": src.get("id"), "dir": str(src_dir.resolve()), "task": task, "scene": src.get("scene")}
    record.data["scene"] = src.get("scene")
    record.save()
    device = resolve_device(cfg.device)
    t0 = time.perf_counter()
    fitter = load_fitter(OmegaConf.create(src["config"]), task, src_dir / CHECKPOINT_NAME, device)
    record.update_summary(source_run=src.get("id"), source_task=task, device=str(device),
                          source_step=fitter.step_count, load_seconds=time.perf_counter() - t0)
    out = Path(record.dir)
    bar = _bar(cfg, "mesh tiles", "tile")
    with torch.no_grad():
        if images:
            field, ds = fitter.field, fitter.split.full
            level = fitter.mesh_level(s.level)  # auto: the training masks' silhouettes, as in training
            fitter.field.eval()  # mesh_level puts the field back in train mode
            c, r = ds.bound_center.double().numpy(), ds.bound_radius * s.box
            mesh, stats = extract_tiled(field.sdf_only, s.resolution, c - r, c + r, s.tile, s.block, s.skip_factor,
                                        device, level.level, s.fill_cavities, bar)
        else:
            from sdfrecon.tasks.points_settings import PointTaskSettings

            norm = fitter.norm
            level = SilhouetteLevel(0.0, reason="a points run: the zero level") if s.level == "auto" else \
                SilhouetteLevel(float(s.level), reason="given")
            box = PointTaskSettings.from_config(src["config"]["task"]).mesh.box * s.box
            # the network works in normalised units: a level in the input's units scales with them
            m, stats = extract_tiled(fitter.model, s.resolution, (-box,) * 3, (box,) * 3, s.tile, s.block,
                                     s.skip_factor, device, level.level * norm.scale, s.fill_cavities, bar)
            mesh = m.transformed(1.0 / norm.scale, norm.center)
    counts: dict[str, Any] = {"faces_extracted": mesh.n_faces}
    if s.clean.visible_only:
        mesh = drop_unseen(mesh, fitter.split.train.cameras, ds.bound_center.double().numpy(), ds.bound_radius)
        counts["faces_visible"] = mesh.n_faces
    mesh, dropped = drop_small_components(mesh, s.clean.min_component_frac)
    counts["components_dropped"] = dropped
    if s.clean.decimate_faces is not None:
        mesh = decimate(mesh, s.clean.decimate_faces)
        counts["faces_decimated"] = mesh.n_faces
    if mesh.n_faces == 0:
        raise ConfigError("task.clean", "the cleaning left no face of the mesh")
    world = fitter.split.full.world_from_scene if images else None
    if images and s.vertex_colors:
        mesh.colors = vertex_colors(field, mesh, device)  # the colour net seen head-on from outside
    record.add_artifact((mesh if world is None else mesh.similarity(world)).save_ply(out / "mesh.ply"), "mesh")
    record.update_summary(resolution=s.resolution, tile=s.tile, **level.as_record(), mesh_seconds=stats.seconds,
                          mesh_evaluated_fraction=stats.evaluated_fraction, cavities_filled=stats.cavities_filled,
                          **counts, vertices=mesh.n_vertices, faces=mesh.n_faces, components=mesh.n_components())
    if images and s.texture.enabled:
        record.update_summary(**_texture(mesh, field, device, s.texture.size, s.texture.padding, world, out, record))
    if images and s.views.enabled:
        record.update_summary(**_views(fitter, s.views, OmegaConf.create(src["config"]), out, record,
                                       _bar(cfg, "views", "view")))


def _views(fitter: Any, v: ExportViewSettings, src_cfg: DictConfig, out: Path, record: RunRecord, bar: Callable) -> dict[str, Any]:
    """Render the views of ``v`` (``task.views``; ``path``: ``orbit``, ``frames`` cameras on a ring
    about the dataset's up, :func:`~sdfrecon.tasks.fit_images.turntable_cameras`; ``cameras`` or
    ``train``: the run's own held-out or training cameras as its dataset has them, their size and
    intrinsics; ``dataset``: :func:`dataset_cameras`) with the run's volume renderer and write each
    kind asked for as ``views/<kind>_NNN.png`` (NNN: the frame) and, by ``video``,
    ``views/<kind>.gif`` and/or ``views/<kind>.mp4``; returns the summary's view keys.

    Kinds: ``rgb``; ``depth`` along the ray in the scene's units, grey from bright (near) to dark
    (far) on one scale for the whole path, ``[nearest camera distance − bound radius, farthest +
    bound radius]`` (distances to the bounding sphere's centre: every point of the sphere lies in it;
    background black); ``normal``: the scene's unit normals as ``(n + 1) / 2`` (background white),
    as the run's evaluation images.
    """
    from sdfrecon.data.settings import MultiViewSettings
    from sdfrecon.render.viz import colorize, save_gif, save_mp4, save_png, to_uint8
    from sdfrecon.tasks.fit_images import turntable_cameras

    split = fitter.split
    up = MultiViewSettings.from_config(src_cfg.dataset).up  # a 3-vector in the scene's axes
    if v.path == "orbit":
        cams = turntable_cameras(split, v.frames, v.resolution, up, v.elevation_deg, v.radius_factor)
    elif v.path == "dataset":
        cams = dataset_cameras(v.dataset, split.full.world_from_scene)
    else:  # the run's own cameras (scene coordinates, as the orbit's)
        cams = list((split.eval if v.path == "cameras" else split.train).cameras)
    dists = [float((c.center - split.full.bound_center.double()).norm()) for c in cams]
    r = float(split.full.bound_radius)
    lo, hi = max(min(dists) - r, 0.0), max(dists) + r
    kinds = [k for k, on in (("rgb", v.rgb), ("depth", v.depth), ("normal", v.normals)) if on]
    frames: dict[str, list[np.ndarray]] = {k: [] for k in kinds}
    t0 = time.perf_counter()
    for i, cam in enumerate(bar(cams, total=len(cams))):
        view = fitter.render_camera(cam, normals=v.normals)  # normals only when asked: they take the gradient
        mask = view.opacity.numpy() > 0.5
        for k in kinds:
            if k == "rgb":
                img = to_uint8(view.rgb.numpy())
            elif k == "depth":
                img = to_uint8(colorize(view.depth.numpy(), mask, lo, hi))
            else:
                img = to_uint8(np.where(mask[..., None], (view.normal.numpy() + 1) / 2, 1.0))
            record.add_artifact(save_png(out / "views" / f"{k}_{i:03d}.png", img), "image")
            frames[k].append(img)
    for k in kinds:
        if v.video in ("gif", "both"):
            record.add_artifact(save_gif(out / "views" / f"{k}.gif", frames[k], fps=v.fps), "gif")
        if v.video in ("mp4", "both"):
            record.add_artifact(save_mp4(out / "views" / f"{k}.mp4", frames[k], fps=v.fps), "video")
    return {"views_path": v.path, "views_frames": len(cams), "views_video": v.video,
            **({"views_resolution": v.resolution} if v.path == "orbit" else {}),
            "views_size": [cams[0].width, cams[0].height], "views_kinds": kinds,
            "views_radius": float(np.mean(dists)), "views_depth_range": [lo, hi],
            "views_seconds": time.perf_counter() - t0}


def dataset_cameras(dataset_cfg: dict[str, Any], world_from_run: np.ndarray | None) -> list:
    """Every camera of the dataset config ``dataset_cfg`` (``task.views.dataset``: any kind
    :func:`~sdfrecon.data.split.load_multiview` reads, at its ``size``) in the scene coordinates of
    the run whose input world ``world_from_run`` leads to (None: the run's scene is its world).
    Each loader may normalise its input (a scale matrix, COLMAP's points): both go through the
    input's world, ``run ← world ← dataset``, so a capture of the same object in the same world
    lands where the run's own cameras would. Errors name ``task.views.dataset``."""
    from sdfrecon.data.split import load_multiview

    # the split is not used (one held-out view keeps it valid), nor masks: no plain-background search
    cfg = {"eval_views": 1, "plain_background": False, **dataset_cfg}
    try:
        ds = load_multiview(cfg).full
    except ConfigError as e:
        raise ConfigError(f"task.views.{e.field}", str(e)[len(e.field) + 2:]) from e
    except (OSError, ValueError) as e:
        raise ConfigError("task.views.dataset", str(e)) from e
    eye = np.eye(4)
    m = np.linalg.inv(eye if world_from_run is None else world_from_run) @ \
        (eye if ds.world_from_scene is None else ds.world_from_scene)
    return list((ds if np.allclose(m, eye) else ds.transformed(m)).cameras)


def _texture(mesh: Mesh, field: Any, device: torch.device, size: int, padding: int, world: np.ndarray | None,
             out: Path, record: RunRecord) -> dict[str, Any]:
    """Atlas ``mesh`` (scene coordinates), bake the colour net into a ``size``² texture, write the
    textured OBJ/MTL/PNG and GLB in the world coordinates ``world`` gives (None: the scene's);
    returns the summary's texture keys."""
    from sdfrecon.geometry.texture import bake_texture, textured_trimesh, uv_atlas, write_textured
    from sdfrecon.models.field import vertex_colors

    t0 = time.perf_counter()
    uvm = uv_atlas(mesh.vertices, mesh.faces, size, padding)
    normals = mesh.vertex_normals()[uvm.source]
    t1 = time.perf_counter()
    no_faces = np.zeros((0, 3), dtype=np.int64)
    # each texel's colour is the colour net's at its surface point, seen along the inverse normal
    image, covered = bake_texture(uvm, normals, size,
                                  lambda p, n: vertex_colors(field, Mesh(p, no_faces, n), device))
    cut = Mesh(uvm.vertices, uvm.faces, normals)
    if world is not None:
        cut = cut.similarity(world)  # the UVs stay with their vertices: the transform keeps the order
    paths = write_textured(textured_trimesh(cut.vertices, cut.faces, uvm.uv, image, cut.normals), out)
    for kind, p in paths.items():
        record.add_artifact(p, {"glb": "textured_mesh", "obj": "textured_mesh", "mtl": "material",
                                "png": "texture"}[kind])
    return {"texture_size": size, "texture_coverage": float(covered.mean()), "atlas_vertices": int(cut.n_vertices),
            "atlas_seconds": t1 - t0, "bake_seconds": time.perf_counter() - t1}
