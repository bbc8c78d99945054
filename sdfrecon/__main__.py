"""Command line: ``python -m sdfrecon task=render scene=torus`` (Hydra, ``version_base="1.3"``).

Every run gets a directory and a record (:mod:`sdfrecon.runs`). A run that raises is recorded as
``failed`` with its traceback and the process exits non-zero; bad input (a config error) prints one
clear line naming the field. A config that cannot even be composed (an unknown ``scene=``, a typo
in a key) is recorded under ``<runs_dir>/failed/``.
"""
from __future__ import annotations

import contextlib
import signal
import sys
import threading
from datetime import datetime
from pathlib import Path
from typing import Iterator

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from sdfrecon.config import register_resolvers
from sdfrecon.errors import SdfreconError
from sdfrecon.runs import RunRecord

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
register_resolvers()


def _config_dict(cfg: DictConfig) -> tuple[dict, Exception | None]:
    try:
        return OmegaConf.to_container(cfg, resolve=True), None  # type: ignore[return-value]
    except Exception as e:  # an interpolation that does not resolve is bad input too
        return OmegaConf.to_container(cfg, resolve=False), e  # type: ignore[return-value]


class Terminated(KeyboardInterrupt):
    """Raised in the main thread when the process receives SIGTERM."""


@contextlib.contextmanager
def _terminate_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM into :class:`Terminated` while a task runs, so the record says
    ``interrupted`` (SIGKILL cannot be caught: the record then keeps ``running`` with a heartbeat
    that goes stale, which readers show as interrupted)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise Terminated(f"received signal {signal.Signals(signum).name}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


FAILED_JOBS: list[str] = []  # run directories of sweep jobs that failed in this process


def run_task(cfg: DictConfig) -> None:
    """Run ``cfg.task`` inside a run record; the Hydra job's output directory is the run's."""
    from sdfrecon.tasks import get_task  # imports torch; keep `--help` fast

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    multirun = hc.mode == RunMode.MULTIRUN
    config, resolve_error = _config_dict(cfg)
    sweep = {"name": cfg.get("sweep_name"), "dir": str(Path(hc.sweep.dir)), "job": hc.job.num} \
        if multirun else None
    task_name = str(OmegaConf.select(cfg, "task.name", default="unknown"))
    scene_name = OmegaConf.select(cfg, "task.subject", default=None, throw_on_missing=False)
    if cfg.get("resume") and (run_dir / "run.json").is_file():
        record = RunRecord.reopen(run_dir, overrides=list(hc.overrides.task))
    else:
        record = RunRecord.create(run_dir, task=task_name, scene=scene_name, runs_root=cfg.runs_dir,
                                  overrides=list(hc.overrides.task), config=config, sweep=sweep)
    try:
        if resolve_error is not None:
            raise resolve_error
        with _terminate_as_interrupt():
            get_task(task_name).run(cfg, record)
    except KeyboardInterrupt as e:
        record.finish("interrupted", e)
        if not multirun:
            print(f"interrupted: {e or 'by the user'}\n(run recorded as interrupted in "
                  f"{run_dir / 'run.json'}; continue it with resume={run_dir})", file=sys.stderr)
            sys.exit(130)
        raise
    except BaseException as e:
        record.finish("failed", e)
        if isinstance(e, SdfreconError) and not multirun:
            print(f"error: {e}\n(run recorded as failed in {run_dir / 'run.json'})", file=sys.stderr)
            sys.exit(2)
        if multirun and isinstance(e, Exception):
            # one failed job must not end the sweep: it is recorded as failed, the rest run on,
            # and the process exits non-zero at the end (main)
            FAILED_JOBS.append(str(run_dir))
            print(f"error: sweep job {hc.job.num} failed: {type(e).__name__}: {e}\n"
                  f"(recorded as failed in {run_dir / 'run.json'}; the sweep goes on)", file=sys.stderr)
            return
        raise
    record.finish("completed")
    print(f"run completed: {run_dir}")
    _print_summary(record.data, run_dir)


def _print_summary(data: dict, run_dir: Path | None = None) -> None:
    """Print the run's scalar summary metrics, its artifacts (meshes and GIFs with their full
    paths; image folders as counts), and how to browse it."""
    scalars = {k: v for k, v in data.get("summary", {}).items()
               if isinstance(v, (int, float)) and not isinstance(v, bool)}
    for k, v in scalars.items():
        print(f"  {k:28s} {v:.6g}" if isinstance(v, float) else f"  {k:28s} {v}")
    arts = data.get("artifacts", [])
    folders: dict[str, int] = {}
    shown = []
    for a in arts:
        if "/" in a["path"]:
            top = a["path"].split("/", 1)[0]
            folders[top] = folders.get(top, 0) + 1
        else:
            shown.append(a["path"])
    if shown or folders:
        print("  artifacts: " + ", ".join(shown + [f"{k}/ ({n} images)" for k, n in folders.items()]))
    if run_dir is not None:
        for a in arts:
            if a.get("kind") in ("mesh", "gif"):
                print(f"  {a['kind']:5s} {Path(run_dir) / a['path']}")
    print("  browse: make serve  (http://127.0.0.1:8000/)")


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def app(cfg: DictConfig) -> None:
    """Hydra entry point."""
    run_task(cfg)


def _compose(argv: list[str]) -> tuple[DictConfig | None, Exception | None]:
    """Compose the config of a plain (single) run up front; return it, or the error."""
    from hydra import compose, initialize_config_dir

    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=argv)
        OmegaConf.to_container(cfg, resolve=True)  # a missing value or bad interpolation fails here
        return cfg, None
    except Exception as e:
        return None, e


def resume_dir(cfg: DictConfig) -> Path:
    """Return the run directory that ``resume=`` names: a path, or ``true`` for the newest run of
    the same task and subject that holds a checkpoint. Raise ConfigError when there is none."""
    from sdfrecon.errors import ConfigError

    value = cfg.resume
    if value is True or str(value).lower() == "true":
        base = Path(cfg.runs_dir) / str(cfg.task.name) / str(cfg.task.subject)
        cands = sorted(p.parent for p in base.glob("*/checkpoint.pt"))
        if not cands:
            raise ConfigError("resume", f"no run with a checkpoint under {base}")
        return cands[-1]
    p = Path(str(value))
    if not (p / "checkpoint.pt").is_file():
        raise ConfigError("resume", f"{p}: not a run directory with a checkpoint.pt")
    return p


def _arg(argv: list[str], key: str, default: str) -> str:
    for a in argv:
        if a.startswith(f"{key}=") or a.startswith(f"+{key}="):
            return a.split("=", 1)[1]
    return default


def main() -> None:
    """Entry point: validate a single run's composition (recording failures), then run Hydra."""
    argv = sys.argv[1:]
    if not any(a.startswith("-") for a in argv):  # not a multirun, --help, --cfg, ...
        cfg, err = _compose(argv)
        if err is None and cfg is not None and cfg.get("resume"):
            try:  # continue in the same run directory
                # quoted for Hydra's override grammar: a path may hold '=', ',' or spaces
                target = str(resume_dir(cfg)).replace("\\", "\\\\").replace("'", "\\'")
                sys.argv.append(f"hydra.run.dir='{target}'")
            except SdfreconError as e:
                err = e
        if err is not None:
            runs_dir = Path(_arg(argv, "runs_dir", "runs"))
            run_dir = runs_dir / "failed" / datetime.now().strftime("%Y%m%d-%H%M%S-%f")
            rec = RunRecord.create(run_dir, task=_arg(argv, "task", "unknown"),
                                   scene=_arg(argv, "scene", None), runs_root=runs_dir,  # type: ignore[arg-type]
                                   overrides=argv, config={})
            rec.finish("failed", err)
            msg = str(err).strip().splitlines()
            print(f"error: invalid configuration: {' '.join(msg)}\n"
                  f"(run recorded as failed in {run_dir / 'run.json'})", file=sys.stderr)
            sys.exit(2)
    app()
    if FAILED_JOBS:
        print(f"{len(FAILED_JOBS)} sweep job(s) failed: " + ", ".join(FAILED_JOBS), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
