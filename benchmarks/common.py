"""Helpers shared by the benchmark scripts: composing the project's Hydra config, machine facts."""
from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from sdfrecon.config.schemas import register_resolvers

ROOT = Path(__file__).resolve().parents[1]


def compose_cfg(overrides: list[str]):
    """Return the project's config composed with ``overrides`` (as the command line would)."""
    register_resolvers()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose(config_name="config", overrides=overrides)


def machine_meta(benchmark: str, targets: dict[str, str]) -> dict:
    """The ``meta`` block of a results JSON: what ran, when, on which machine, against which targets."""
    return {"benchmark": benchmark, "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "python": platform.python_version(),
            "torch": torch.__version__, "threads": torch.get_num_threads(), "cpu_count": os.cpu_count(),
            "processor": platform.processor(), "targets": targets}


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), or the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def run_task(overrides: list[str], run_dir: Path, log: Path | None = None) -> dict:
    """Run ``python -m sdfrecon <overrides>`` (the project's own entry point: composition, the
    task, the run record) into ``run_dir`` and return what it recorded: ``{"returncode",
    "wall_s", "run_dir", "status", "summary", "error", "metrics"}``, the last the rows of
    ``metrics.jsonl`` (``sdfrecon.records.runs.read_metrics``). The command's output goes to ``log``
    (default ``run_dir``/../<name>.log)."""
    import json
    import subprocess
    import sys

    from sdfrecon.records.runs import read_metrics

    run_dir = Path(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log = log or run_dir.with_suffix(".log")
    cmd = [sys.executable, "-m", "sdfrecon", *overrides, f"hydra.run.dir={run_dir}", "progress=false"]
    t0 = time.perf_counter()
    with open(log, "w") as f:
        proc = subprocess.run(cmd, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT, text=True)
    wall = time.perf_counter() - t0
    rec: dict = {}
    if (run_dir / "run.json").is_file():
        rec = json.loads((run_dir / "run.json").read_text())
    return {"returncode": proc.returncode, "wall_s": wall, "run_dir": str(run_dir), "status": rec.get("status"),
            "summary": rec.get("summary", {}), "error": rec.get("error"), "metrics": read_metrics(run_dir),
            "command": "python -m sdfrecon " + " ".join(overrides)}


def run_marks(overrides: list[str], marks: list[float], work: Path, name: str,
              eval_overrides: list[str] = (), clock_only: bool = True) -> tuple[dict, list[dict]]:
    """Run the task of ``overrides`` (a fit task) as a time budget: training stops at the last of
    ``marks`` (seconds of training, evaluation excluded; ``task.train.max_seconds``) or, unless
    ``clock_only``, at the recipe's own ``task.train.steps`` if sooner (``clock_only``: the step
    count unbounded, the schedule over ``task.train.steps`` as configured), and evaluates when training
    time passes each mark (``task.eval.at_seconds``; ``eval_overrides`` set what an evaluation
    computes). Returns :func:`run_task`'s result and, per mark, the ``metrics.jsonl`` row of its
    evaluation as ``{"seconds": mark, "steps": …, "train_seconds": …, **metrics}``; a mark the run
    never reached (a recipe that ends by its steps) gets the final evaluation's row. The run's
    directory is ``work/name``; its checkpoint is not kept."""
    ov = [*overrides, f"task.train.max_seconds={marks[-1]:g}", *(["task.train.max_steps=1000000000"] * clock_only),
          "task.eval.every_steps=0", "task.eval.at_seconds=[" + ",".join(f"{m:g}" for m in marks) + "]",
          "task.train.keep_checkpoint=none", *eval_overrides]
    res = run_task(ov, Path(work) / name)
    evals = {r.get("at"): r for r in res["metrics"] if r.get("kind") == "eval"}
    rows = []
    for m in marks:
        r = evals.get(f"{m:g}s") or evals.get("final")
        if r is None:
            continue
        row = {k: v for k, v in r.items() if k not in ("kind", "at", "time", "step")}
        rows.append({"seconds": m, "steps": r["step"], "train_seconds": r.get("train_seconds"), **row})
    return res, rows


def write_md_section(md: Path, heading: str, new: list[str]) -> None:
    """Put the section ``new`` (its first line ``heading``) into the markdown file ``md`` in place
    of an earlier one that starts with ``heading`` up to its first `` (``, else at the end."""
    from sdfrecon.records.atomic import atomic_write_text

    lines = md.read_text().splitlines() if md.is_file() else ["# Benchmarks", ""]
    at = next((i for i, ln in enumerate(lines) if ln.startswith(heading.split(" (")[0])), None)
    if at is None:
        while lines and not lines[-1].strip():
            lines.pop()
        lines += ["", *new]
    else:
        end = next((j for j in range(at + 1, len(lines)) if lines[j].startswith("## ")), len(lines))
        lines[at:end] = new
    atomic_write_text(md, "\n".join(lines).rstrip("\n") + "\n")


def fmt(v: object, spec: str) -> str:
    """``v`` formatted by ``spec``, or an em dash where it is None (a table cell)."""
    return "—" if v is None else format(v, spec)


def verdict(v: bool | None) -> str:
    """A target's table cell: yes, **no**, or — where it was not measured."""
    return "—" if v is None else ("yes" if v else "**no**")


def table_row(row: dict, cells: list[tuple[str, str | None]]) -> str:
    """A markdown table row of ``row``'s values: each ``(key, spec)`` formatted by :func:`fmt`
    (``spec`` None: the value as text; ``target_met``: its :func:`verdict`)."""
    def cell(key: str, spec: str | None) -> str:
        v = row.get(key)
        if key == "target_met":
            return verdict(v)
        return str(v) if spec is None else fmt(v, spec)

    return "| " + " | ".join(cell(k, s) for k, s in cells) + " |"


def section_frame(heading: str, method: str, target: str, script: str, out: str, targets: dict[str, str],
                  data: dict | None, parts: tuple[str, ...]) -> tuple[list[str], bool]:
    """The opening of a benchmark's BENCHMARKS.md section: ``heading``, the ``method``, the make
    ``target`` with its command (``script`` into ``out``) and the ``targets``; then, without
    results for any of ``parts`` in ``data``, a "not yet run" line. Returns (lines, has results)."""
    lines = [heading, "", method, "",
             f"    make {target}     # python benchmarks/{script} --out {out} --md benchmarks/BENCHMARKS.md", "",
             "Targets: " + "; ".join(targets.values()) + ".", ""]
    if not data or not any(data.get(p) for p in parts):
        return lines + [f"Results: not yet run (`make {target}` writes `{out}`).", ""], False
    return lines, True
