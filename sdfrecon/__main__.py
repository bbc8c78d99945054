"""Command line: ``python -m sdfrecon task=render scene=torus`` (Hydra, ``version_base="1.3"``).

Every run gets a directory and a record (:mod:`sdfrecon.records.runs`). A run that raises is recorded as
``failed`` with its traceback and the process exits non-zero; bad input (a config error) prints one
clear line naming the field. A config that cannot even be composed (an unknown ``scene=``, a typo
in a key) is recorded under ``<runs_dir>/failed/``.
"""
from __future__ import annotations

import os

# OpenMP threads that spin while they wait (libgomp's default) take the cores from every other
# process on the machine: a points fit beside an image fit on 2 cores ran at 0.26 of its solo step
# rate with spinning waiters and 0.58 with sleeping ones (the image fit 1.5× faster too), while a
# fit alone kept 0.94 of its rate (make bench-threads). Set before torch loads its OpenMP runtime;
# OMP_WAIT_POLICY in the environment wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import contextlib  # noqa: E402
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

from sdfrecon.config.errors import SdfreconError
from sdfrecon.config.schemas import register_resolvers
from sdfrecon.launch.sweep import FAILED_JOBS, concurrent_jobs, job_threads, previous_attempts
from sdfrecon.records.runs import RunRecord

CONF_DIR = Path(__file__).resolve().parent.parent / "conf"
register_resolvers()
# Hydra takes launchers from the hydra_plugins namespace only; the checkout's (the Ray launcher
# that survives a lost node) must be found from any working directory, not only the repository's
if str(CONF_DIR.parent) not in sys.path and (CONF_DIR.parent / "hydra_plugins").is_dir():
    sys.path.append(str(CONF_DIR.parent))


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


def run_task(cfg: DictConfig) -> None:
    """Run ``cfg.task`` inside a run record; the Hydra job's output directory is the run's."""
    from sdfrecon.config.root import check_flag_overrides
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
        # a sweep job's directory holds a record already when Ray retries the job after its node
        # or worker died: start afresh, keeping where the earlier attempts ran
        attempts = previous_attempts(run_dir) if multirun else []
        record = RunRecord.create(run_dir, task=task_name, scene=scene_name, runs_root=cfg.runs_dir,
                                  overrides=list(hc.overrides.task), config=config, sweep=sweep)
        if attempts:
            record.data["attempts"] = attempts
            record.save()
    try:
        if resolve_error is not None:
            raise resolve_error
        check_flag_overrides(list(hc.overrides.task), cfg)  # (a sweep job's own values too)
        launcher = OmegaConf.to_container(hc.launcher, resolve=True) if multirun else None
        threads = job_threads(cfg.threads, launcher, multirun)  # the root schema holds every root key
        if threads is not None:
            import torch

            torch.set_num_threads(threads)
            record.update_summary(torch_threads=threads)
        if multirun and concurrent_jobs(launcher) > 1 and cfg.get("progress"):  # type: ignore[arg-type]
            cfg.progress = False  # parallel jobs' bars would interleave on one terminal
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
            FAILED_JOBS.append(str(run_dir.resolve()))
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
    """Compose the config of a plain (single) run up front and check the kinds of its
    command-line values against their defaults (:func:`sdfrecon.config.root.check_value_kinds`);
    return it, or the error."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser

    from sdfrecon.config.root import check_value_kinds

    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=argv)
            OmegaConf.to_container(cfg, resolve=True)  # a missing value or bad interpolation fails here
            # the defaults the values replace: the same config groups, no plain values
            parsed = OverridesParser.create().parse_overrides(argv)
            groups, values = [], []
            for a, o in zip(argv, parsed):
                key = o.key_or_group
                if (CONF_DIR / key).is_dir() or o.is_delete() or o.is_add() or key.startswith("hydra"):
                    groups.append(a)
                else:
                    values.append((key, o.value()))
            if values:
                base = compose(config_name="config", overrides=groups)
                check_value_kinds(values, base, cfg)
        return cfg, None
    except Exception as e:
        return None, e


def describe_config_error(err: BaseException) -> str:
    """One line for a config that does not compose: the schema's complaint first, naming the key
    (``task.train.steps: Value 'abc' of type 'str' could not be converted to Integer``), then
    Hydra's context (``Error merging override task.train.steps=abc``)."""
    from omegaconf.errors import OmegaConfBaseException

    def one_line(e: BaseException) -> str:
        if isinstance(e, OmegaConfBaseException) and getattr(e, "full_key", None):
            return f"{e.full_key}: {str(e).strip().splitlines()[0]}"  # type: ignore[attr-defined]
        return " ".join(str(e).strip().splitlines())

    cause = err.__cause__ or err.__context__
    if cause is not None and isinstance(cause, OmegaConfBaseException):
        return f"{one_line(cause)} ({one_line(err)})"
    return one_line(err)


def _is_multirun(argv: list[str]) -> bool:
    """Return True when the command line makes a multirun without ``-m``: a config it selects
    (``+sweep=beta``) sets ``hydra.mode: MULTIRUN``. Sweep-valued overrides (``a=1,2``) are left
    out of that composition, which would otherwise fail on them."""
    from hydra import compose, initialize_config_dir
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        parsed = OverridesParser.create().parse_overrides(argv)
        plain = [a for a, o in zip(argv, parsed) if not o.is_sweep_override()]
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name="config", overrides=plain, return_hydra_config=True)
        return OmegaConf.select(cfg, "hydra.mode", default=None) == RunMode.MULTIRUN
    except Exception:
        return False  # not composable: the single-run path below reports why


def resume_dir(cfg: DictConfig) -> Path:
    """Return the run directory that ``resume=`` names: a path, or ``true`` for the newest run of
    the same task and subject that holds a checkpoint. Raise ConfigError when there is none."""
    from sdfrecon.config.errors import ConfigError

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


def _preflight(argv: list[str], cfg: DictConfig | None) -> None:
    """Exit with a clear error, before anything runs, when run outputs cannot be written under
    ``runs_dir`` (read-only, not a directory, disk full, a file-size limit) or its file system has
    less than ``min_free_mb`` free. Where a record can still be written (too little space), the
    attempt is recorded as failed under ``<runs_dir>/failed/``."""
    from sdfrecon.config.errors import ConfigError
    from sdfrecon.records.atomic import check_writable

    if any(a in ("--help", "-h", "--info", "--cfg", "-c", "--hydra-help", "--shell-completion", "-sc")
           or a.startswith("--cfg") or a.startswith("--info") for a in argv):
        return  # printing help or a config writes nothing
    runs_dir = Path(str(cfg.runs_dir)) if cfg is not None else Path(_arg(argv, "runs_dir", "runs"))
    try:
        min_free = float(cfg.min_free_mb if cfg is not None else _arg(argv, "min_free_mb", "512"))
    except (TypeError, ValueError):
        min_free = 512.0
    try:
        check_writable(runs_dir, min_free_mb=min_free)
    except ConfigError as err:
        where = "no record could be written there"
        if "MB free" in str(err):
            run_dir = runs_dir / "failed" / datetime.now().strftime("%Y%m%d-%H%M%S-%f")
            try:
                rec = RunRecord.create(run_dir, task=_arg(argv, "task", "unknown"), scene=_arg(argv, "scene", None),  # type: ignore[arg-type]
                                       runs_root=runs_dir, overrides=argv, config={})
                rec.finish("failed", err)
                where = f"run recorded as failed in {run_dir / 'run.json'}"
            except OSError:
                pass
        print(f"error: {err}\n({where}; nothing was run)", file=sys.stderr)
        sys.exit(2)


def _check_seeds(argv: list[str]) -> None:
    """Exit with a clear error, before anything runs, when ``seeds=`` (how many times a sweep
    repeats each configuration) is not a positive integer: Hydra would launch no job at all."""
    value = _arg(argv, "seeds", "1")
    try:
        ok = int(value) >= 1 and str(int(value)) == value.strip()
    except ValueError:
        ok = False
    if not ok:
        print(f"error: invalid configuration: seeds: must be an integer ≥ 1 (runs per configuration), "
              f"got {value!r}\n(nothing was run)", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    """Entry point: validate a single run's composition (recording failures), then run Hydra."""
    argv = sys.argv[1:]
    _check_seeds(argv)
    cfg: DictConfig | None = None  # composed up front for a single run only
    if not any(a.startswith("-") for a in argv) and not _is_multirun(argv):  # not -m, --help, ...
        cfg, err = _compose(argv)
        if err is None and cfg is not None and cfg.get("resume"):
            try:  # continue in the same run directory
                # quoted for Hydra's override grammar: a path may hold '=', ',' or spaces
                target = str(resume_dir(cfg)).replace("\\", "\\\\").replace("'", "\\'")
                sys.argv.append(f"hydra.run.dir='{target}'")
            except SdfreconError as e:
                err = e
        if err is None and cfg is not None and OmegaConf.select(cfg, "task.name", default=None) == "export":
            try:  # an export lives under its run: <run>/export/<time>/
                from sdfrecon.tasks.export import export_dir, source_run

                target = str(export_dir(source_run(cfg)[0])).replace("\\", "\\\\").replace("'", "\\'")
                sys.argv.append(f"hydra.run.dir='{target}'")
            except SdfreconError as e:
                err = e
        if err is not None:
            runs_dir = Path(_arg(argv, "runs_dir", "runs"))
            run_dir = runs_dir / "failed" / datetime.now().strftime("%Y%m%d-%H%M%S-%f")
            where = f"run recorded as failed in {run_dir / 'run.json'}"
            try:
                rec = RunRecord.create(run_dir, task=_arg(argv, "task", "unknown"),
                                       scene=_arg(argv, "scene", None), runs_root=runs_dir,  # type: ignore[arg-type]
                                       overrides=argv, config={})
                rec.finish("failed", err)
            except OSError as e:  # the runs directory itself is unwritable: say so, keep the cause
                where = f"no record written: {runs_dir}: {e.strerror or e}"
            print(f"error: invalid configuration: {describe_config_error(err)}\n({where})", file=sys.stderr)
            sys.exit(2)
    _preflight(argv, cfg)
    app()
    if FAILED_JOBS:
        print(f"{len(FAILED_JOBS)} sweep job(s) failed: " + ", ".join(FAILED_JOBS), file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
