"""How ``hydra/launcher=ray_local`` and ``ray_cluster`` launch a sweep: hydra-ray-launcher's way, with
jobs that outlive a lost node (the launcher class is hydra_plugins/sdfrecon_launcher/ray_launcher.py,
where Hydra looks for plugins).

The plugin's launcher submits every job as a Ray task and then waits for them in order
(``ray.get``): one task whose node dies raises out of the sweep, the jobs still running are
abandoned with the driver, no sweep report is written, and the lost job's record stays
``running`` for ever. Here:

- Ray retries a job whose worker or node dies up to ``hydra.launcher.ray.remote.max_retries``
  times (Ray's own task option; a Python exception in a job is never retried — ``run_task``
  records it as failed). A retry starts the job afresh in the same job directory; its record lists
  the earlier attempts (:func:`sdfrecon.launch.sweep.previous_attempts`).
- The driver waits for every job, whichever finishes first. A job that Ray gives up on (node or
  worker lost with no retry left, unschedulable, cancelled) is recorded ``failed`` by the driver
  with the reason (:func:`sdfrecon.launch.sweep.mark_lost`), one line names it on stderr, the other jobs
  run on, the sweep report is written and the process exits non-zero (:mod:`sdfrecon.__main__`).

The job directory must be reachable from the driver at the same path (a shared runs directory, as
conf/hydra/launcher/ray_cluster.yaml says) for the driver to mark a lost job's record.

What the nodes must share with the driver is checked, not assumed (:mod:`sdfrecon.launch.cluster`): the
driver makes every job's relative data and output paths absolute (its working directory, else its
checkout), and each job, on its node and before its task starts, fingerprints the node's
environment against the driver's (``hydra.launcher.env_check``: error | warn | off) and checks that
its data paths exist there. A job that fails these checks is recorded ``failed`` on its node and
named on the driver's stderr in one ``error:`` line; a difference under ``warn`` in a ``warning:``
line.
"""
from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any, Sequence

import ray
from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, JobStatus, configure_log, filter_overrides, setup_globals
from hydra_plugins.hydra_ray_launcher._launcher_util import launch_job_on_ray
from hydra_plugins.hydra_ray_launcher.ray_launcher import RayLauncher
from omegaconf import DictConfig, OmegaConf, open_dict

from sdfrecon.config.root import PROJECT_ROOT
from sdfrecon.launch.cluster import (NodeCheckedTask, NodeReport, check_env_mode, environment_fingerprint, lock_path,
                                     resolve_job_paths)
from sdfrecon.launch.sweep import FAILED_JOBS, mark_lost

log = logging.getLogger(__name__)

#: the plugin's object store for a local instance (75 MB, enough for job returns); never passed
#: when joining a cluster (Ray refuses it there)
LOCAL_OBJECT_STORE_BYTES = 78643200

#: Ray's hook run in every worker process before its first task: puts the node's own checkout (its
#: hydra_plugins) on the path, see :func:`sdfrecon.launch.cluster.worker_setup`
WORKER_SETUP_HOOK = "sdfrecon.launch.cluster.worker_setup"


def init_options(init: DictConfig | dict[str, Any], setup_hook: bool = True) -> dict[str, Any]:
    """The ``ray.init`` keyword arguments of ``hydra.launcher.ray.init``, with
    :data:`WORKER_SETUP_HOOK` as the job's ``runtime_env.worker_process_setup_hook`` where
    ``setup_hook`` (unless the config names its own hook). Without it a worker imports sdfrecon's
    launcher plugin — which Hydra's state, sent with every job, refers to — only from the
    driver's working directory (all that Ray puts on its workers' path): a sweep started
    elsewhere, or a node whose checkout lies elsewhere, loses every job. The hook costs each
    node's first job a fresh worker process (~2 s)."""
    opts = dict(OmegaConf.to_container(init, resolve=True) if isinstance(init, DictConfig) else init)
    if setup_hook:
        runtime_env = dict(opts.get("runtime_env") or {})
        runtime_env.setdefault("worker_process_setup_hook", WORKER_SETUP_HOOK)
        opts["runtime_env"] = runtime_env
    return opts


def job_dir(sweep_config: DictConfig) -> Path:
    """The output directory Hydra gives a sweep job (``hydra.sweep.dir`` / ``hydra.sweep.subdir``),
    resolved in the driver from the job's own config (timestamps come from the shared cache)."""
    return Path(str(OmegaConf.select(sweep_config, "hydra.sweep.dir"))) / \
        str(OmegaConf.select(sweep_config, "hydra.sweep.subdir"))


def loss_reason(err: BaseException, max_retries: Any, limit: int = 240) -> str:
    """One line saying why Ray gave up on a job: the error's type, the first sentences of its
    message (Ray's run on with advice), and the retries the job was allowed."""
    text = " ".join(str(err).split())
    kept = ""
    for sentence in text.split(". "):
        if kept and len(kept) + len(sentence) > limit:
            break
        kept = f"{kept}. {sentence}" if kept else sentence
    return f"{type(err).__name__}: {kept[:limit].rstrip('.')} (max_retries={max_retries})"


def job_label(overrides: Sequence[str], batch: Sequence[Sequence[str]]) -> str:
    """What tells a job from the others of its sweep: the overrides not shared by every job (all
    of them, less Hydra's, when there is nothing to tell apart)."""
    own = list(filter_overrides(overrides))
    varying = [o for o in own if not all(o in other for other in batch)]
    return " ".join(varying or own) or "no overrides"


def launch(launcher: RayLauncher, job_overrides: Sequence[Sequence[str]], initial_job_idx: int
           ) -> Sequence[JobReturn]:
    """Submit one Ray task per job, wait for all of them, and return their JobReturns; a job
    Ray lost is recorded failed and returned as done (its record carries the failure, as for
    any failed job of a sweep), so the sweep goes on to its report."""
    setup_globals()
    assert launcher.config is not None and launcher.hydra_context is not None and launcher.task_function is not None
    configure_log(launcher.config.hydra.hydra_logging, launcher.config.hydra.verbose)
    sweep_dir = Path(str(launcher.config.hydra.sweep.dir))
    sweep_dir.mkdir(parents=True, exist_ok=True)
    log.info(f"Ray Launcher is launching {len(job_overrides)} jobs, sweep output dir: {sweep_dir}")
    env_check = check_env_mode(launcher.env_check)  # a bad value fails before anything is started
    init = launcher.ray_cfg.init
    if init.get("address") is None:
        init.setdefault("object_store_memory", LOCAL_OBJECT_STORE_BYTES)
    cwd = str(OmegaConf.select(launcher.config, "hydra.runtime.cwd", default=None) or Path.cwd())
    if not ray.is_initialized():
        # a local instance's workers find the plugin in the driver's working directory when that
        # is the checkout: no hook, no fresh worker processes; a cluster's nodes may lie elsewhere
        here = init.get("address") is None and Path(cwd).resolve() == PROJECT_ROOT.resolve()
        ray.init(**init_options(init, setup_hook=not here))
    max_retries = (launcher.ray_cfg.remote or {}).get("max_retries", 3)  # Ray's default when unset
    # what every job's node is compared with: hashed once here, once in each job
    driver_env, driver_lock = environment_fingerprint(), str(lock_path())

    pending: dict[Any, tuple[int, Sequence[str], DictConfig]] = {}
    for i, overrides in enumerate(job_overrides):
        idx = initial_job_idx + i
        log.info(f"\t#{idx} : {' '.join(filter_overrides(overrides))}")
        sweep_config = launcher.hydra_context.config_loader.load_sweep_config(launcher.config, list(overrides))
        with open_dict(sweep_config):
            # a scheduler's id (SLURM_JOB_ID, ...) would be filled in on the worker
            sweep_config.hydra.job.id = f"job_id_for_{idx}"
            sweep_config.hydra.job.num = idx
            # a relative path would be read from the worker's working directory, another node's
            given = resolve_job_paths(sweep_config, cwd)
        task = NodeCheckedTask(launcher.task_function, driver_env, driver_lock, env_check, given)
        ref = launch_job_on_ray(launcher.hydra_context, launcher.ray_cfg.remote, sweep_config, task,
                                Singleton.get_state())
        pending[ref] = (idx, overrides, sweep_config)

    results: dict[int, JobReturn] = {}
    while pending:  # in completion order, so a lost job is reported when Ray gives up on it
        (ref,), _ = ray.wait(list(pending), num_returns=1)
        idx, overrides, sweep_config = pending.pop(ref)
        try:
            results[idx] = _checked(ray.get(ref), idx, job_label(overrides, job_overrides))
        except ray.exceptions.RayError as err:
            results[idx] = _lost(idx, overrides, job_label(overrides, job_overrides), sweep_config, err,
                                 max_retries)
    return [results[k] for k in sorted(results)]


def _checked(ret: JobReturn, idx: int, what: str) -> JobReturn:
    """Say on stderr, naming the job (``what``: its own overrides) and its node, what the checks on
    its node found (:class:`sdfrecon.launch.cluster.NodeReport`) — the job failed them (``error:``, one
    line; its record says ``failed``) or ran with a different environment (``warning:``) — and
    give the JobReturn the task's own return value back."""
    report = ret._return_value  # not .return_value: that raises a failed job's error
    if not isinstance(report, NodeReport):
        return ret
    if report.error is not None:
        if report.record:
            FAILED_JOBS.append(str(Path(report.record).parent.resolve()))
        print(f"error: sweep job {idx} ({what}) not started: {report.error} "
              f"(recorded as failed in {report.record}; the sweep goes on)", file=sys.stderr)
    for w in report.warnings:
        print(f"warning: sweep job {idx} ({what}) runs in another environment than the driver's: {w} "
              f"(hydra.launcher.env_check=warn)", file=sys.stderr)
    ret.return_value = report.value
    return ret


def _lost(idx: int, overrides: Sequence[str], what: str, sweep_config: DictConfig, err: BaseException,
          max_retries: Any) -> JobReturn:
    """Record a job Ray gave up on as failed (unless its record already says how it ended),
    say so on stderr naming it (``what``: its own overrides) and return it as a finished job."""
    d = job_dir(sweep_config)
    reason = loss_reason(err, max_retries)
    marked, status = mark_lost(d, f"Ray lost the job: {reason}", runs_root=str(sweep_config.runs_dir),
                               overrides=list(overrides),
                               sweep={"name": sweep_config.get("sweep_name"), "dir": str(d.parent), "job": idx})
    if marked:
        FAILED_JOBS.append(str(d.resolve()))
        print(f"error: sweep job {idx} ({what}) lost: {reason}\n(recorded as failed in {d / 'run.json'}; "
              f"the sweep goes on)", file=sys.stderr)
    else:  # the job's own record says how it ended (a raise, an interrupt, a finish before the loss)
        print(f"warning: sweep job {idx} ({what}): Ray reports {reason}; its record says {status}",
              file=sys.stderr)
    ret = JobReturn(overrides=list(overrides), cfg=sweep_config, working_dir=str(d),
                    task_name=str(OmegaConf.select(sweep_config, "hydra.job.name", default="")))
    # done, not FAILED: Hydra's sweeper re-raises a FAILED job's error and ends the whole sweep
    # before its report; the record carries the failure, as run_task does for a failed job
    ret.status = JobStatus.COMPLETED
    ret.return_value = None
    return ret
