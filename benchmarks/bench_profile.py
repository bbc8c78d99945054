"""Where one default lego training step spends its time (issue 32): a torch.profiler trace of
``--steps`` steps of ``task=fit_images dataset=lego`` after ``--warmup`` steps (so the occupancy
grid, the coarse-to-fine levels and the sample counts are those of a step in the middle of a
600-s run, not of the first), broken down

- by **phase**: forward, backward (the autograd engine's functions), optimizer (``Optimizer.step`` /
  ``zero_grad``), and the rest of the step (batch drawing, the NaN guard, the scheduler);
- by **part**: each operator's self time attributed to the innermost sdfrecon module on its Python
  stack (forward: grid SDF, colour net, density, samplers, compositing, occupancy, losses, …); the
  backward's operators carry no Python stack and are attributed by the forward operator their
  autograd node differentiates (``GridSampler3DBackward0`` → grid interpolation, ``AddmmBackward0``
  → matrix products, …);
- and the **matrix products' achieved GFLOP/s** (the profiler's FLOP count of every ``mm``/``addmm``/
  ``bmm``/``linear`` over their self time, forward and backward) against this CPU's single-precision
  GEMM peak, measured here on the same threads (the best of square ``torch.mm`` products, 512–2048).

The step time itself is measured without the profiler (``--steps`` steps, wall clock); the
profiler's shares are applied to it. Writes JSON and a BENCHMARKS.md section.

    python benchmarks/bench_profile.py --out benchmarks/results/profile.json --md benchmarks/BENCHMARKS.md   (make bench-profile)
"""
from __future__ import annotations

import argparse
import re
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from common import compose_cfg, cpu_model, machine_meta, write_md_section  # noqa: E402
from sdfrecon.records.atomic import atomic_write_json  # noqa: E402

MD_HEADING = "## Where a lego step's time goes (`make bench-profile`, issue 32)"
# the leaf matrix-product operators (aten::linear and aten::matmul call these: counting them too would count twice)
MATMUL = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")
# sdfrecon module (path under sdfrecon/) -> part of the step
PARTS = {
    "models/grid_sdf.py": "grid SDF (interpolation, its MLP)", "models/hash_grid_sdf.py": "grid SDF (interpolation, its MLP)",
    "models/sdf_net.py": "SDF network", "models/sdf.py": "SDF network",
    "models/color_net.py": "colour net", "models/embedding.py": "colour net",
    "models/density.py": "density (VolSDF β)", "models/background.py": "background",
    "models/field.py": "field (glue)",
    "render/samplers.py": "sampling", "render/occupancy.py": "occupancy grid",
    "render/volume.py": "compositing", "render/volume_renderer.py": "renderer (glue)",
    "training/losses.py": "losses", "training/optim.py": "optimizer",
    "tasks/image_fitter.py": "step (batch, losses, glue)",
}
# an operator (forward: aten::<name>; backward: its autograd node, <Name>Backward0) -> kind of work
KINDS = [(r"(?i)grid_?sampler", "grid interpolation"), (r"(?i)^(aten::)?(addmm|mm|bmm|baddbmm)|^(Addmm|Mm|Bmm|Linear|Matmul)",
                                                         "matrix products"),
         (r"(?i)softplus|relu|sigmoid|exp|log|tanh|elu|gelu", "activations"),
         (r"(?i)cumsum|cumprod", "compositing (cumulative)"), (r"(?i)index|gather|scatter", "indexing"),
         (r"(?i)sort|searchsorted|rand|multinomial", "sampling (sort, search, random)"), (r".", "other")]
BACKWARD = KINDS


def sgemm_peak(threads: int) -> float:
    """This CPU's single-precision matrix-product rate (GFLOP/s): the best of square torch.mm."""
    import torch

    torch.set_num_threads(threads)
    best = 0.0
    for n in (512, 1024, 2048):
        a, b = torch.randn(n, n), torch.randn(n, n)
        for _ in range(2):
            a @ b
        reps = max(3, int(2e10 / (2 * n ** 3)))
        t = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = max(best, 2 * n ** 3 * reps / (time.perf_counter() - t) / 1e9)
    return best


def part_of(evt) -> str:
    """The part of the step an operator event belongs to: its innermost sdfrecon frame."""
    for frame in evt.stack or []:
        m = re.search(r"sdfrecon/(\w+/\w+\.py)", frame)
        if m:
            return PARTS.get(m.group(1), m.group(1))
    return "no sdfrecon frame"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--warmup", type=int, default=600, help="steps before the measured ones")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--dataset", default="lego", help="the dataset group (lego: the issue's case)")
    ap.add_argument("--extra", default="", help="overrides added to the default recipe (space-separated)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/profile.json")
    ap.add_argument("--md", type=Path, default=None)
    args = ap.parse_args()

    import torch
    from torch.profiler import ProfilerActivity, profile

    from sdfrecon.tasks.image_fitter import build_fitter
    from sdfrecon.training.loop import start_training, timed_step

    overrides = ["task=fit_images", f"dataset={args.dataset}", "progress=false", *args.extra.split()]
    cfg = compose_cfg(overrides)
    torch.manual_seed(int(cfg.seed))
    fitter = build_fitter(cfg, torch.device("cpu"))
    start_training(fitter)
    t = time.perf_counter()
    for _ in range(args.warmup):
        timed_step(fitter)
    warm_s = time.perf_counter() - t
    t = time.perf_counter()
    for _ in range(args.steps):
        timed_step(fitter)
    step_s = (time.perf_counter() - t) / args.steps
    print(f"warm-up {args.warmup} steps in {warm_s:.0f} s; {step_s * 1e3:.1f} ms a step", file=sys.stderr)

    # verbose: the operators' Python stacks reach the events (with_stack alone leaves them empty in torch 2.13)
    verbose = torch._C._profiler._ExperimentalConfig(verbose=True)
    with profile(activities=[ProfilerActivity.CPU], record_shapes=True, with_flops=True, with_stack=True,
                 experimental_config=verbose) as prof:
        t = time.perf_counter()
        for _ in range(args.steps):
            fitter.step()
        prof_step_s = (time.perf_counter() - t) / args.steps
    events = prof.events()

    # phases: inclusive times of the top-level backward functions and the optimizer's calls
    total_us = prof_step_s * 1e6 * args.steps
    backward_us = sum(e.cpu_time_total for e in events if e.name.startswith("autograd::engine::evaluate_function")
                      and not (e.cpu_parent and e.cpu_parent.name.startswith("autograd::engine")))
    optim_us = sum(e.cpu_time_total for e in events if e.name.startswith(("Optimizer.step", "Optimizer.zero_grad"))
                   and not (e.cpu_parent and e.cpu_parent.name.startswith("Optimizer.")))
    ops_us = sum(e.self_cpu_time_total for e in events)

    def subtrees(prefixes: tuple[str, ...]) -> set[int]:
        """The ids of the events named by ``prefixes`` and of everything they call."""
        seen: set[int] = set()
        stack = [e for e in events if e.name.startswith(prefixes)]
        while stack:
            e = stack.pop()
            seen.add(id(e))
            stack.extend(e.cpu_children)
        return seen

    in_backward = subtrees(("autograd::engine::evaluate_function",))
    in_optim = subtrees(("Optimizer.step", "Optimizer.zero_grad"))

    fwd_parts: dict[str, float] = defaultdict(float)
    fwd_kinds: dict[str, float] = defaultdict(float)
    bwd_parts: dict[str, float] = defaultdict(float)
    mm_flops = mm_us = 0.0
    for e in events:
        if e.name in MATMUL:
            mm_flops += e.flops or 0
            mm_us += e.self_cpu_time_total
        if id(e) in in_optim:
            continue
        if id(e) in in_backward:
            continue
        fwd_parts[part_of(e)] += e.self_cpu_time_total
        fwd_kinds[next(k for pat, k in KINDS if re.search(pat, e.name))] += e.self_cpu_time_total
    # the backward by node: each top-level evaluate_function's inclusive time
    for e in events:
        if e.name.startswith("autograd::engine::evaluate_function") and not (
                e.cpu_parent and e.cpu_parent.name.startswith("autograd::engine")):
            node = e.name.split(":")[-1].strip()
            bwd_parts[next(p for pat, p in BACKWARD if re.search(pat, node))] += e.cpu_time_total
    peak = sgemm_peak(torch.get_num_threads())
    achieved = mm_flops / max(mm_us, 1.0) / 1e3  # flops / µs / 1e3 = GFLOP/s

    scale = step_s / prof_step_s  # the profiler's own overhead taken out: shares applied to the plain step
    per = lambda us: us / args.steps / 1e3 * scale  # noqa: E731  (ms a step)
    forward_us = max(total_us - backward_us - optim_us, 0.0)
    fwd_total = sum(fwd_parts.values()) or 1.0
    phases = {"forward (and the rest of the step)": per(forward_us), "backward": per(backward_us),
              "optimizer": per(optim_us)}
    forward = {k: per(forward_us) * v / fwd_total for k, v in sorted(fwd_parts.items(), key=lambda kv: -kv[1])}
    backward = {k: per(v) for k, v in sorted(bwd_parts.items(), key=lambda kv: -kv[1])}
    fwd_k_total = sum(fwd_kinds.values()) or 1.0
    kinds = {k: per(forward_us) * fwd_kinds.get(k, 0.0) / fwd_k_total + backward.get(k, 0.0)
             for _, k in KINDS}  # forward and backward together, by kind of work
    kinds = dict(sorted(kinds.items(), key=lambda kv: -kv[1]))
    top = sorted(((e.key, e.self_cpu_time_total, e.count, e.flops) for e in prof.key_averages()),
                 key=lambda r: -r[1])[:15]
    data = {"meta": {**machine_meta("bench_profile", {}), "cpu": cpu_model()}, "overrides": overrides,
            "warmup_steps": args.warmup, "steps": args.steps, "step_ms": step_s * 1e3,
            "profiled_step_ms": prof_step_s * 1e3, "phases_ms": phases, "forward_ms": forward, "backward_ms": backward,
            "kinds_ms": kinds,
            "matmul": {"gflop_per_step": mm_flops / args.steps / 1e9, "self_ms_per_step": per(mm_us),
                       "achieved_gflops": achieved, "sgemm_peak_gflops": peak,
                       "share_of_peak": achieved / peak if peak else None},
            "top_ops": [{"op": k, "self_ms_per_step": per(us), "calls_per_step": c / args.steps,
                         "gflop_per_step": (f or 0) / args.steps / 1e9} for k, us, c, f in top],
            "ops_self_ms_per_step": per(ops_us)}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(args.out, data)
    for name, block in (("phases", phases), ("forward", forward), ("backward", backward),
                        ("forward + backward by kind of work", kinds)):
        print(f"{name}:")
        for k, v in block.items():
            print(f"  {k:40s} {v:7.1f} ms  {100 * v / (step_s * 1e3):5.1f}%")
    mm = data["matmul"]
    print(f"matrix products: {mm['gflop_per_step']:.2f} GFLOP a step in {mm['self_ms_per_step']:.1f} ms: "
          f"{achieved:.1f} GFLOP/s against an sgemm peak of {peak:.1f} ({100 * mm['share_of_peak']:.0f}%)")
    if args.md is not None:
        write_md(data, args.md)
    print(f"wrote {args.out}")


def section(data: dict | None) -> list[str]:
    """The BENCHMARKS.md section of ``data`` ("not yet run" without it)."""
    what = ("`" + " ".join(o for o in data["overrides"] if o != "progress=false") + "`" if data
            else "the default lego fit (`task=fit_images dataset=lego`, 128²)")
    lines = [MD_HEADING, "",
             f"One training step of {what}, after warm-up steps that bring it into the middle of a 600-s run's "
             "schedule, profiled under torch.profiler; the step time is measured without the profiler and the "
             "profiler's shares applied to it. Forward operators are attributed to the innermost sdfrecon module on "
             "their Python stack; backward ones by the forward operator their autograd node differentiates.",
             "", "    make bench-profile     # python benchmarks/bench_profile.py --out benchmarks/results/profile.json "
             "--md benchmarks/BENCHMARKS.md", ""]
    if not data:
        return lines + ["Results: not yet run (`make bench-profile` writes `benchmarks/results/profile.json`).", ""]
    meta, step = data["meta"], data["step_ms"]
    lines += [f"{meta['time']}, CPU {meta['cpu']}, {meta['threads']} threads, torch {meta['torch']}: "
             f"**{step:.0f} ms a step** at step {data['warmup_steps']} ({data['steps']} steps; "
              f"{data['profiled_step_ms']:.0f} ms under the profiler).", "",
             "| phase / part | ms a step | share |", "|---|---|---|"]
    for name, block in (("phase", data["phases_ms"]), ("forward", data["forward_ms"]), ("backward", data["backward_ms"]),
                        ("forward + backward", data.get("kinds_ms", {}))):
        for k, v in block.items():
            if v / step >= 0.005:
                lines.append(f"| {name}: {k} | {v:.1f} | {100 * v / step:.1f}% |")
    mm = data["matmul"]
    lines += ["", f"Matrix products (forward and backward, every `mm`/`addmm`): {mm['gflop_per_step']:.2f} GFLOP a step "
              f"in {mm['self_ms_per_step']:.1f} ms, **{mm['achieved_gflops']:.1f} GFLOP/s** against this CPU's sgemm "
              f"peak of {mm['sgemm_peak_gflops']:.1f} GFLOP/s measured on the same threads "
              f"({100 * mm['share_of_peak']:.0f}%).", "",
              "| operator | self ms a step | calls a step | GFLOP a step |", "|---|---|---|---|"]
    for r in data["top_ops"][:12]:
        lines.append(f"| `{r['op']}` | {r['self_ms_per_step']:.1f} | {r['calls_per_step']:.0f} | "
                     f"{r['gflop_per_step']:.3f} |")
    lines.append("")
    return lines


def write_md(data: dict, md: Path) -> None:
    """Put :func:`section` into ``md`` in place of an earlier one, else at the end."""
    write_md_section(md, MD_HEADING, section(data))


if __name__ == "__main__":
    main()
