"""Hydra multirun support: threads per parallel job, job status across launchers, the report hook.

A sweep (``python -m sdfrecon +sweep=beta``, or any ``-m``) runs its jobs through the launcher
that ``hydra/launcher`` names (conf/hydra/launcher/): ``local`` (joblib processes on this machine,
the default), ``basic`` (one after another, in-process), ``ray_local`` (a Ray instance started
here) or ``ray_cluster`` (an existing Ray cluster by address). Each job writes its own run record
(``run.json``, ``completed`` or ``failed`` with its traceback) wherever it runs, so the parent
learns the sweep's outcome by reading the records back, whatever the launcher: that is what
:class:`SweepReportCallback` does at the end of the multirun, before it writes the sweep report
(:mod:`sdfrecon.records.report`).

This module never imports torch: the Hydra callback is built in the launching process.
"""
from __future__ import annotations

import os
import sys
from datetime import datetime
from pathlib import Path
from typing import Any, Mapping

from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from sdfrecon.records.scan import sweep_jobs

#: run directories of this process's sweep jobs that ended ``failed`` (filled by run_task for
#: in-process jobs and by :class:`SweepReportCallback` from the records for every launcher)
FAILED_JOBS: list[str] = []


def concurrent_jobs(launcher: Mapping[str, Any] | None, cores: int | None = None) -> int:
    """Return how many sweep jobs ``launcher`` (the resolved ``hydra.launcher`` node) runs at
    once on one machine: joblib's ``n_jobs`` (−1 = all cores, −2 = all but one, as joblib counts),
    Ray's per-job CPUs turned into jobs per machine, 1 for the basic (sequential) launcher."""
    cores = cores or os.cpu_count() or 1
    if not launcher:
        return 1
    target = str(launcher.get("_target_", ""))
    if "joblib" in target.lower():
        n = int(launcher.get("n_jobs", -1) or 1)
        return max(1, cores + 1 + n if n < 0 else n)
    if "ray" in target.lower():
        cpus = (launcher.get("ray", {}) or {}).get("remote", {}) or {}
        per_job = float(cpus.get("num_cpus", 1) or 1)
        return max(1, int(cores // max(per_job, 1e-9)))
    return 1


def job_threads(setting: Any, launcher: Mapping[str, Any] | None, multirun: bool,
                cores: int | None = None) -> int | None:
    """Return the torch intra-op thread count a job should use, or None to keep torch's default.

    ``setting`` is the ``threads`` config value: a positive number is taken as is; ``auto`` gives
    one thread per job when sweep jobs run in parallel on this machine (more when the cores
    outnumber the jobs: ``cores // jobs``), so parallel jobs do not oversubscribe the CPU (torch's
    OpenMP threads spin, and two jobs of two threads on two cores run several times slower than
    two jobs of one), and torch's default for a single run or a sequential sweep."""
    if setting is None or str(setting).lower() == "auto":
        if not multirun:
            return None
        cores = cores or os.cpu_count() or 1
        jobs = concurrent_jobs(launcher, cores)
        return None if jobs <= 1 else max(1, cores // jobs)
    try:
        n = int(setting)
    except (TypeError, ValueError):
        n = 0
    if n < 1:
        from sdfrecon.config.errors import ConfigError

        raise ConfigError("threads", f"expected auto or a positive integer, got {setting!r}")
    return n


#: what a job's record keeps of each earlier attempt (one whose process died: Ray retried the job)
ATTEMPT_FIELDS = ("host", "node", "pid", "started_at", "heartbeat_at", "status")


def previous_attempts(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """Return the earlier attempts of the sweep job in ``run_dir`` — its own ``attempts`` plus the
    record left there, if any (a job directory holds a record before the job starts when Ray
    retries the job after its worker or node died, or a sweep is rerun into the same directory) —
    and drop that attempt's metrics, which the fresh attempt logs again from step 0. Empty for a
    first attempt."""
    from sdfrecon.records.runs import METRICS_NAME, read_metrics, read_record

    d = Path(run_dir)
    try:
        old = read_record(d)
    except FileNotFoundError:
        return []
    except ValueError:  # torn by the death of its writer: what it says is lost, the attempt is not
        old = {"status": "unreadable"}
    attempt = {k: old.get(k) for k in ATTEMPT_FIELDS}
    steps = [r["step"] for r in read_metrics(d) if isinstance(r.get("step"), int)]
    attempt["last_step"] = max(steps, default=None)  # how far it got before it died
    (d / METRICS_NAME).unlink(missing_ok=True)
    return [*(old.get("attempts") or []), attempt]


def mark_lost(run_dir: str | os.PathLike, reason: str, *, runs_root: str, overrides: list[str],
              sweep: Mapping[str, Any]) -> tuple[bool, str]:
    """Record, from the driver, a sweep job whose process died with its node or worker and that
    Ray will not retry: a record still ``running`` (or missing, or torn) becomes ``failed`` with
    ``reason`` (error type ``NodeLost``), keeping what the job had written (summary, artifacts,
    last heartbeat). A record that already ended (``completed`` is the job's last write, after
    all its artifacts; ``failed``/``interrupted`` name their own cause) is left as it is. Return
    (whether the record was marked, the status it now has)."""
    from sdfrecon.records.atomic import atomic_write_json
    from sdfrecon.records.runs import RunRecord, read_record, utc_now

    d = Path(run_dir)
    try:
        data = read_record(d)
    except (FileNotFoundError, ValueError):  # never started, or died while creating its record
        rec = RunRecord.create(d, task="unknown", runs_root=runs_root, overrides=overrides,
                               config={}, sweep=sweep)
        data = rec.data
        data.update(host=None, node=None, pid=None)  # create() filled in the driver's
    if data.get("status") in ("completed", "failed", "interrupted"):
        return False, str(data["status"])
    now = utc_now()
    data["status"] = "failed"
    data["ended_at"] = now
    started = datetime.fromisoformat(str(data.get("started_at") or now))
    data["wall_time_s"] = (datetime.fromisoformat(now) - started).total_seconds()
    data["error"] = {"type": "NodeLost", "message": reason, "traceback": None}
    atomic_write_json(d / "run.json", data)
    return True, "failed"


class SweepReportCallback(Callback):
    """At the end of a multirun: read every job's record, note the failed ones (so the process
    exits non-zero whatever launcher ran them) and write the sweep report into the sweep
    directory (:func:`sdfrecon.records.report.write.write_report`). A report that cannot be written is a
    warning, never a lost sweep: the records are already on disk."""

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = Path(str(OmegaConf.select(config, "hydra.sweep.dir")))
        if not sweep_dir.is_dir():
            return
        jobs = sweep_jobs(sweep_dir)
        for j in jobs:
            d = str(Path(j["_dir"]).resolve())
            if j.get("status") in ("failed", "missing", "interrupted") and d not in FAILED_JOBS:
                FAILED_JOBS.append(d)
            if j.get("attempts"):  # Ray retried it after its node or worker died
                lost = ", ".join(str((a.get("node") or {}).get("id") or a.get("host") or "?")[:12]
                                 for a in j["attempts"])
                n = len(j["attempts"])
                print(f"note: sweep job {Path(j['_dir']).name} ran {n + 1} times: "
                      f"{'an earlier attempt' if n == 1 else f'{n} earlier attempts'} on node {lost} died; "
                      f"it ended {j.get('status')}", file=sys.stderr)
        if not self.enabled:
            return
        try:
            from sdfrecon.records.report.write import write_report

            paths = write_report(sweep_dir, jobs=jobs)
            print(f"sweep report: {paths['markdown']}")
        except Exception as e:  # the jobs' records are safe; say why the report is missing
            print(f"warning: the sweep report for {sweep_dir} could not be written: "
                  f"{type(e).__name__}: {e}\n(write it later: python -m sdfrecon.records.report {sweep_dir})",
                  file=sys.stderr)
