"""Train one nerfstudio method on the CPU and render its held-out views at marks of training time.

This script runs **inside the peer's own virtual environment** (``.peer-venv``, made by
``benchmarks/bench_peer.py`` from ``benchmarks/peer/requirements.txt``); it imports nerfstudio and
torch only, never sdfrecon, and scores nothing itself: at each mark it writes the rendered
held-out views as an ``.npz`` and ``bench_peer.py`` scores them with sdfrecon's own PSNR/SSIM.

The loop is nerfstudio's own (``Trainer.train``): the callbacks before each iteration,
``Trainer.train_iteration`` (forward, backward, optimizer and scheduler steps), the callbacks after.
Only those are timed; set-up, rendering at a mark and writing are not. Without writers, viewer,
evaluation batches or checkpoints, nothing else runs in the loop.

    .peer-venv/bin/python benchmarks/peer/nerfstudio_run.py --data DIR --peer nerfacto \
        --marks 60,120,300,600 --out OUT

``DIR`` is a Blender-layout scene (``transforms_train.json``, ``transforms_val.json`` = the
held-out views); ``OUT`` gets ``mark_<seconds>.npz`` (``rgb`` (N, H, W, 3) float32 in [0, 1],
``step``, ``seconds``) and ``progress.json`` (one entry a mark, plus peak memory).
"""
from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import resource
import sys
import time
import traceback
from pathlib import Path

# nerfstudio's own recipe for the Blender scenes (nerfstudio/scripts/benchmarking/launch_train_blender.sh,
# after nerfstudio issue 806): a white background, uniform initial proposal samples over the near/far
# range 2–6, no camera optimisation, no appearance embedding or distortion loss, no scene contraction
BLENDER = dict(background_color="white", proposal_initial_sampler="uniform", near_plane=2.0, far_plane=6.0,
               use_average_appearance_embedding=False, distortion_loss_mult=0.0, disable_scene_contraction=True)
# peer -> (nerfstudio method, model overrides, training rays a step (None: the method's), data manager)
PEERS = {
    # the Blender recipe as nerfstudio ships it: 4,096 rays a step, its ParallelDataManager
    "nerfacto": ("nerfacto", BLENDER, None, "method"),
    # the same recipe sized for a 2-core CPU, set from step timings before any PSNR was seen: 1,024 rays
    # a step and the single-process data manager (1.2 s a step here, against 3.7 s with 4,096 rays)
    "nerfacto-cpu": ("nerfacto", BLENDER, 1024, "vanilla"),
    # and without the per-image appearance embedding (the Blender views share one appearance): added after
    # nerfacto-cpu's renders came out grey at 682 steps — the test views get a zero embedding the colour
    # head has not yet learnt to do without
    "nerfacto-cpu-noembed": ("nerfacto", {**BLENDER, "use_appearance_embedding": False}, 1024, "vanilla"),
    # NeuS-facto (an SDF, like sdfrecon) with its defaults and the Blender data
    "neus-facto": ("neus-facto", {}, None, "method"),
}


def no_lpips() -> None:
    """Keep the models' LPIPS metric from downloading AlexNet weights (no internet here, and no weights
    are fetched at run time): nerfacto and the surface models build it in ``populate_modules`` for their
    own evaluation metrics, which this benchmark never calls (sdfrecon scores the renders). The
    replacement refuses to be called, so nothing is silently scored with it."""
    import torch
    import torchmetrics.image.lpip as lpip

    class NoLPIPS(torch.nn.Module):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__()

        def forward(self, *args, **kwargs):
            raise RuntimeError("LPIPS is not available in this benchmark (its AlexNet weights are not downloaded)")

    lpip.LearnedPerceptualImagePatchSimilarity = NoLPIPS


def sdf_blender_parser(data: Path):
    """The Blender data parser for the surface models (neus-facto): their ``SDFDataset`` reads the
    SDFStudio parser's metadata keys, which here say there is no monocular depth/normal prior."""
    from dataclasses import dataclass, field
    from typing import Type

    from nerfstudio.data.dataparsers.blender_dataparser import Blender, BlenderDataParserConfig

    class BlenderSDF(Blender):
        def _generate_dataparser_outputs(self, split="train"):
            out = super()._generate_dataparser_outputs(split)
            out.metadata.update(depth_filenames=None, normal_filenames=None, transform=None,
                                camera_to_worlds=out.cameras.camera_to_worlds, include_mono_prior=False)
            return out

    @dataclass
    class BlenderSDFConfig(BlenderDataParserConfig):
        _target: Type = field(default_factory=lambda: BlenderSDF)

    return BlenderSDFConfig(data=data)


def build_config(peer: str, data: Path, out: Path, seed: int):
    """The nerfstudio TrainerConfig of ``peer`` (a key of :data:`PEERS`) on the CPU
    (``--machine.device-type cpu``, the torch hash encoding where the method has one), with the
    Blender data parser and nothing that writes or serves during training."""
    import copy

    from nerfstudio.configs.method_configs import method_configs
    from nerfstudio.data.dataparsers.blender_dataparser import BlenderDataParserConfig

    method, overrides, rays, datamanager = PEERS[peer]
    cfg = copy.deepcopy(method_configs[method])
    cfg.machine.device_type = "cpu"
    cfg.machine.num_devices = 1
    cfg.machine.seed = seed
    cfg.vis = "tensorboard"  # no viewer server; the writers are not called from this loop
    cfg.logging.local_writer.enable = False
    cfg.logging.profiler = "none"
    cfg.output_dir = out / "outputs"
    cfg.experiment_name = peer
    cfg.timestamp = "run"
    cfg.data = data
    cfg.pipeline.datamanager.data = data
    cfg.pipeline.datamanager.dataparser = (sdf_blender_parser(data) if method == "neus-facto"
                                           else BlenderDataParserConfig(data=data))
    model = cfg.pipeline.model
    if hasattr(model, "implementation"):
        model.implementation = "torch"  # tiny-cuda-nn is CUDA-only
    for k, v in overrides.items():
        setattr(model, k, v)
    if method == "nerfacto":
        model.camera_optimizer.mode = "off"
        model.eval_num_rays_per_chunk = 4096  # the renders' memory only (the method's 32,768 peak at 9 GiB)
    if datamanager == "vanilla" and type(cfg.pipeline.datamanager).__name__ == "ParallelDataManagerConfig":
        from nerfstudio.data.datamanagers.base_datamanager import VanillaDataManagerConfig

        old = cfg.pipeline.datamanager
        cfg.pipeline.datamanager = VanillaDataManagerConfig(
            data=data, dataparser=old.dataparser, train_num_rays_per_batch=old.train_num_rays_per_batch,
            eval_num_rays_per_batch=old.eval_num_rays_per_batch)
    if rays:
        cfg.pipeline.datamanager.train_num_rays_per_batch = rays
    return cfg


def check_runs_on_cpu(peer: str) -> None:
    """Raise the real reason where a peer's model needs a CUDA-only package: neus-facto's SDF field builds
    ``tcnn.Encoding`` (tiny-cuda-nn) for its grid features, with no torch fallback, and nerfstudio's
    lazy-import stand-in then fails with an unrelated AttributeError that hides the cause."""
    from nerfstudio.utils import external

    method, overrides, _, _ = PEERS[peer]
    if method == "neus-facto" and not external.TCNN_EXISTS:
        raise RuntimeError(
            "neus-facto cannot run on the CPU: its SDF field (nerfstudio/fields/sdf_field.py, use_grid_feature=True, "
            "encoding_type='hash') builds tcnn.Encoding from tiny-cuda-nn, a CUDA-only package with no torch "
            f"fallback in nerfstudio, and tiny-cuda-nn cannot be imported here ({external.tcnn_import_exception!r})")


def render_views(pipeline) -> "object":
    """Every held-out view of the pipeline's evaluation dataset rendered at full size: (N, H, W, 3)."""
    import numpy as np
    import torch

    ds = pipeline.datamanager.eval_dataset
    out = []
    pipeline.eval()
    with torch.no_grad():
        for i in range(len(ds.cameras)):
            cam = ds.cameras[i:i + 1]
            o = pipeline.model.get_outputs_for_camera(cam)
            out.append(o["rgb"].clamp(0, 1).float().cpu().numpy())
    pipeline.train()
    return np.stack(out).astype(np.float32)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--peer", choices=sorted(PEERS), required=True)
    ap.add_argument("--marks", default="60,120,300,600", help="seconds of training time at which to render")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seed", type=int, default=42)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    ap.add_argument("--max-steps", type=int, default=0, help="stop after this many steps too (0: no cap)")
    args = ap.parse_args()
    marks = sorted(float(m) for m in args.marks.split(","))
    args.out.mkdir(parents=True, exist_ok=True)
    progress = {"peer": args.peer, "method": PEERS[args.peer][0], "marks": [], "status": "running"}

    def save() -> None:
        tmp = args.out / "progress.json.tmp"
        tmp.write_text(json.dumps(progress, indent=1))
        os.replace(tmp, args.out / "progress.json")

    try:
        import numpy as np
        import torch

        if args.threads:
            torch.set_num_threads(args.threads)
        from nerfstudio.engine.callbacks import TrainingCallbackLocation

        no_lpips()
        check_runs_on_cpu(args.peer)
        cfg = build_config(args.peer, args.data, args.out, args.seed)
        progress.update(nerfstudio=importlib.metadata.version("nerfstudio"), torch=torch.__version__, threads=torch.get_num_threads(),
                        rays_per_batch=int(cfg.pipeline.datamanager.train_num_rays_per_batch))
        t0 = time.perf_counter()
        trainer = cfg.setup(local_rank=0, world_size=1)
        trainer.setup()
        progress["mixed_precision"] = bool(trainer.mixed_precision)  # nerfstudio turns it off on the CPU
        progress["setup_s"] = time.perf_counter() - t0
        save()
        trained, step, k = 0.0, 0, 0
        while k < len(marks):
            t = time.perf_counter()
            for cb in trainer.callbacks:
                cb.run_callback_at_location(step, location=TrainingCallbackLocation.BEFORE_TRAIN_ITERATION)
            loss, _, _ = trainer.train_iteration(step)
            for cb in trainer.callbacks:
                cb.run_callback_at_location(step, location=TrainingCallbackLocation.AFTER_TRAIN_ITERATION)
            trained += time.perf_counter() - t
            step += 1
            if not torch.isfinite(loss):
                raise FloatingPointError(f"the loss is {float(loss)} at step {step}")
            capped = args.max_steps and step >= args.max_steps
            while k < len(marks) and (trained >= marks[k] or capped):
                t = time.perf_counter()
                rgb = render_views(trainer.pipeline)
                render_s = time.perf_counter() - t
                path = args.out / f"mark_{marks[k]:g}.npz"
                np.savez_compressed(path, rgb=rgb, step=step, seconds=trained)
                progress["marks"].append({"mark": marks[k], "step": step, "seconds": trained, "loss": float(loss),
                                          "render_s": render_s, "file": path.name,
                                          "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024})
                save()
                print(f"mark {marks[k]:g} s: step {step}, loss {float(loss):.4g}, rendered in {render_s:.1f} s",
                      flush=True)
                k += 1
            if capped:
                break
        progress["status"] = "completed"
    except Exception as e:  # the error itself is the benchmark's answer for a peer that cannot run
        progress["status"] = "failed"
        progress["error"] = f"{type(e).__name__}: {e}"
        progress["traceback"] = traceback.format_exc()
        print(progress["traceback"], file=sys.stderr, flush=True)
    progress["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    save()
    return 0 if progress["status"] == "completed" else 1


if __name__ == "__main__":
    sys.exit(main())
