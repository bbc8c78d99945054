"""What every node of a Ray sweep shares with the driver, checked instead of assumed.

A sweep job on ``hydra/launcher=ray_local`` or ``ray_cluster`` runs in a worker process whose
working directory is the node's (where ``ray start`` ran), not the driver's, on a machine that may
have been installed from another ``requirements.lock``. So:

- **Paths.** In the driver, the path-valued keys of every job's config are made absolute with the
  meaning they have there (:func:`resolve_job_paths`): data paths (:data:`DATA_PATH_KEYS`) as
  :func:`sdfrecon.config.root.resolve_path` reads them — the driver's working directory, else its
  checkout —, output paths (:data:`OUTPUT_PATH_KEYS`) against its working directory. On the node,
  before any training, each data path must exist (:func:`missing_data_paths`): a job whose data is
  not there fails at once, its record ``failed`` with one line naming the key, the path and the node.
- **Environment.** Each job computes the fingerprint of its node's environment
  (:func:`environment_fingerprint`: the sha256 of requirements.lock, the Python and torch versions,
  sdfrecon's git commit), records it in ``run.json`` (``config.cluster.environment``) and compares
  it with the driver's (:func:`environment_differences`; ``config.cluster.env_differences``);
  ``hydra.launcher.env_check`` says what a difference does (:data:`ENV_CHECKS`).

:class:`NodeCheckedTask` runs both checks in the job, before its task. Where a sweep may start
from any directory, Ray workers find sdfrecon's launcher plugin through :func:`worker_setup`.

The launcher side is :mod:`sdfrecon.launch.ray_launcher`. This module imports neither torch nor Ray.
"""
from __future__ import annotations

import hashlib
import os
import platform
import re
import socket
import subprocess
import sys
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from omegaconf import DictConfig, OmegaConf, open_dict

from sdfrecon.config.errors import ConfigError, SdfreconError
from sdfrecon.config.root import PROJECT_ROOT

#: config keys naming a job's input file or directory (conf/dataset/*.yaml): made absolute in the
#: driver and required to exist on the node before training
DATA_PATH_KEYS: tuple[str, ...] = ("dataset.path", "dataset.root", "dataset.gt_mesh")
#: config keys naming where a job writes: made absolute in the driver (relative, they would name a
#: directory under each worker's working directory), not checked (created on demand)
OUTPUT_PATH_KEYS: tuple[str, ...] = ("runs_dir", "dataset.cache_dir")
#: what ``hydra.launcher.env_check`` may say: a node whose environment differs from the driver's
#: fails the job (``error``), is named in a warning and the record (``warn``), or is not compared
#: (``off``; the fingerprint is recorded all the same)
ENV_CHECKS: tuple[str, ...] = ("error", "warn", "off")
#: the environment variable naming the lock file a node was installed from, where it is not the
#: checkout's requirements.lock (a wheel install, a lock kept beside the virtual environment)
LOCK_ENV = "SDFRECON_REQUIREMENTS_LOCK"
#: a value such as ``procedural:hex_nut`` or ``s3://bucket/x`` names no local path
_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]+:")


class EnvironmentMismatch(SdfreconError):
    """A node's environment differs from the driver's (``hydra.launcher.env_check=error``)."""


def worker_setup() -> None:
    """Ray's ``worker_process_setup_hook`` for sweep jobs (:func:`sdfrecon.launch.ray_launcher.init_options`):
    put this node's checkout on the worker's path, so that ``hydra_plugins.sdfrecon_launcher``
    (named in the Hydra state every job is sent with) imports wherever the sweep was started — as
    ``python -m sdfrecon`` does in the driver."""
    root = str(PROJECT_ROOT)
    if (PROJECT_ROOT / "hydra_plugins").is_dir() and root not in sys.path:
        sys.path.append(root)


# -- paths -----------------------------------------------------------------------------------------

def is_local_path(value: Any) -> bool:
    """Whether a config value names a local file or directory: a non-empty string that is not
    Hydra's ``???`` and has no scheme (``procedural:<name>``, ``s3://...``)."""
    return isinstance(value, str) and value.strip() not in ("", "???") and not _SCHEME.match(value)


def absolute_path(value: str, cwd: str | os.PathLike, project_root: str | os.PathLike = PROJECT_ROOT) -> str:
    """``value`` as the driver means it, made absolute: relative to ``cwd`` (its working
    directory) if that exists, else to ``project_root`` (its checkout: ``../shared/data/...``) if
    that exists, else to ``cwd`` — the reading of :func:`sdfrecon.config.root.resolve_path`, fixed in
    the driver so that a worker started elsewhere reads the same file. ``~`` is the driver's home."""
    p = Path(value).expanduser()
    if p.is_absolute():
        return os.path.normpath(p)
    for base in (Path(cwd), Path(project_root)):
        if (base / p).exists():
            return os.path.normpath(base / p)
    return os.path.normpath(Path(cwd) / p)


def _select(cfg: DictConfig, key: str) -> Any:
    """``cfg``'s value at ``key``, resolved; None where it is absent, ``???`` or does not resolve
    (the job's own run reports a broken interpolation)."""
    try:
        return OmegaConf.select(cfg, key, default=None, throw_on_missing=False)
    except Exception:
        return None


def resolve_job_paths(cfg: DictConfig, cwd: str | os.PathLike, project_root: str | os.PathLike = PROJECT_ROOT,
                      data_keys: Sequence[str] = DATA_PATH_KEYS,
                      output_keys: Sequence[str] = OUTPUT_PATH_KEYS) -> dict[str, str]:
    """Make the relative path values of a job's config ``cfg`` absolute in place — ``data_keys``
    as :func:`absolute_path` reads them (the working directory ``cwd``, else the checkout),
    ``output_keys`` against ``cwd`` only (``runs_dir`` is relative to the working directory, as the
    driver reads it for the sweep report) — interpolations resolved first, absent, null or
    ``???`` keys left alone. Return ``{key: the value as given}`` for each key changed."""
    changed: dict[str, str] = {}
    for key in (*data_keys, *output_keys):
        value = _select(cfg, key)
        if not is_local_path(value):
            continue
        new = absolute_path(value, cwd, project_root if key in data_keys else cwd)
        if new != value:
            OmegaConf.update(cfg, key, new, merge=False)
            changed[key] = value
    return changed


def missing_data_paths(cfg: DictConfig | Mapping[str, Any], keys: Sequence[str] = DATA_PATH_KEYS
                       ) -> list[tuple[str, str]]:
    """``(key, path)`` for each data path of ``keys`` in ``cfg`` that names nothing on this node (a
    relative one is read as the loaders read it: here, else under the checkout)."""
    from sdfrecon.config.root import resolve_path

    cfg = cfg if isinstance(cfg, DictConfig) else OmegaConf.create(dict(cfg))
    out = []
    for key in keys:
        value = _select(cfg, key)
        if is_local_path(value) and not resolve_path(value).exists():
            out.append((key, str(value)))
    return out


def missing_paths_error(missing: Sequence[tuple[str, str]], node: str,
                        given: Mapping[str, str] | None = None) -> ConfigError:
    """The error of a job whose data paths ``missing`` are not on ``node``, in one line: the
    first key, its path (with the value the user gave, where the driver made it absolute:
    ``given``) and the node, then any other missing key and path."""
    given = given or {}

    def shown(key: str, path: str) -> str:
        return path + (f" (given as {given[key]!r})" if key in given and given[key] != path else "")

    (key, path), rest = missing[0], missing[1:]
    also = "".join(f"; also missing there: {k}={shown(k, p)}" for k, p in rest)
    return ConfigError(key, f"{shown(key, path)}: no such file or directory on node {node}{also}")


# -- environment -----------------------------------------------------------------------------------

def lock_path() -> Path:
    """The lock file this process's environment was installed from: ``$SDFRECON_REQUIREMENTS_LOCK``
    if set, else the checkout's ``requirements.lock``."""
    return Path(os.environ.get(LOCK_ENV) or PROJECT_ROOT / "requirements.lock")


def file_sha256(path: str | os.PathLike) -> str | None:
    """The sha256 of a file's bytes, or None when it cannot be read."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 16), b""):
                h.update(chunk)
    except OSError:
        return None
    return h.hexdigest()


def _package_version(name: str) -> str | None:
    try:
        return metadata.version(name)  # the installed distribution's: no import of torch
    except metadata.PackageNotFoundError:
        return None


def _checkout_commit(root: Path) -> str | None:
    if not (root / ".git").exists():  # an installed package, not a checkout: no commit to tell
        return None
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.SubprocessError):
        return None
    return (out.stdout.strip() or None) if out.returncode == 0 else None


def environment_fingerprint(lock: str | os.PathLike | None = None, root: Path = PROJECT_ROOT) -> dict[str, Any]:
    """What this process's environment is made of: ``requirements_lock`` (the sha256 of the lock
    file, :func:`lock_path`; null when it is missing), ``python`` (the full version), ``torch``
    (the installed distribution's version, torch not imported) and ``sdfrecon_commit`` (the
    checkout's HEAD; null outside a git checkout). No paths: the same environment installed in
    another directory has the same fingerprint. Cheap: one hash of a small file, one ``git rev-parse``."""
    lock = Path(lock) if lock is not None else lock_path()
    return {"requirements_lock": file_sha256(lock), "python": platform.python_version(),
            "torch": _package_version("torch"), "sdfrecon_commit": _checkout_commit(root)}


#: (field of a fingerprint, how a message names it, how many characters of a value it shows)
_COMPARED: tuple[tuple[str, str, int], ...] = (
    ("requirements_lock", "requirements.lock sha256", 12), ("python", "Python", 40),
    ("torch", "torch", 40), ("sdfrecon_commit", "sdfrecon commit", 12))


def environment_differences(node_fp: Mapping[str, Any], driver_fp: Mapping[str, Any], node: str,
                            node_lock: str | os.PathLike | None = None,
                            driver_lock: str | os.PathLike | None = None) -> list[str]:
    """One phrase per way the fingerprint of ``node`` differs from the driver's, e.g.
    ``requirements.lock sha256 1a2b3c4d5e6f on node n1 (Ray node 10.0.0.2) vs 3c4d5e6f7a8b on the
    driver``. A commit known on one side only is no difference (an installed package has none);
    a lock file missing on one side is (nothing shows that node was installed from it): it is
    named by its path (``node_lock`` / ``driver_lock``)."""
    out = []
    for key, label, width in _COMPARED:
        mine, theirs = node_fp.get(key), driver_fp.get(key)
        if mine == theirs or (key == "sdfrecon_commit" and (mine is None or theirs is None)):
            continue

        def show(v: Any, path: str | os.PathLike | None) -> str:
            if v is not None:
                return str(v)[:width]
            if key == "requirements_lock":
                return f"missing ({path or 'no lock file'})"
            return "unknown"

        out.append(f"{label} {show(mine, node_lock)} on node {node} vs {show(theirs, driver_lock)} on the driver")
    return out


def check_env_mode(mode: Any) -> str:
    """``hydra.launcher.env_check`` as one of :data:`ENV_CHECKS`; a ConfigError naming it otherwise."""
    value = str(mode).lower()
    if value not in ENV_CHECKS:
        raise ConfigError("hydra.launcher.env_check", f"expected one of {', '.join(ENV_CHECKS)}, got {mode!r}")
    return value


def node_name(ray_node: Mapping[str, Any] | None = None) -> str:
    """How messages name this node: its host name, and its Ray node's IP where it is a Ray worker
    (several nodes of a cluster may share a host name)."""
    if ray_node is None:
        from sdfrecon.records.runs import ray_node as current

        ray_node = current()
    host = socket.gethostname()
    return f"{host} (Ray node {ray_node['ip']})" if ray_node and ray_node.get("ip") else host


# -- the record of a job that never started ------------------------------------------------------

def record_job_failure(cfg: DictConfig, error: BaseException) -> Path:
    """Record, on the node, a sweep job that fails its checks before its task starts: the same
    record ``run_task`` would write (task, overrides, resolved config, sweep, earlier attempts),
    closed ``failed`` with ``error``. Return the record's path."""
    from hydra.core.hydra_config import HydraConfig

    from sdfrecon.launch.sweep import previous_attempts
    from sdfrecon.records.runs import RECORD_NAME, RunRecord

    hc = HydraConfig.get()
    run_dir = Path(hc.runtime.output_dir)
    try:
        config = OmegaConf.to_container(cfg, resolve=True)
    except Exception:  # an interpolation that does not resolve: keep it as written
        config = OmegaConf.to_container(cfg, resolve=False)
    attempts = previous_attempts(run_dir)
    record = RunRecord.create(run_dir, task=str(OmegaConf.select(cfg, "task.name", default="unknown")),
                              scene=_select(cfg, "task.subject"),
                              runs_root=str(cfg.runs_dir), overrides=list(hc.overrides.task),
                              config=config,  # type: ignore[arg-type]
                              sweep={"name": cfg.get("sweep_name"), "dir": str(Path(hc.sweep.dir)), "job": hc.job.num})
    if attempts:
        record.data["attempts"] = attempts
    record.finish("failed", error)
    return run_dir / RECORD_NAME


# -- the checks a job runs on its node -----------------------------------------------------------

@dataclass
class NodeReport:
    """What a Ray sweep job's checks found on its node, sent back to the driver with the task's
    return value: the node's name, why the job was not started (``error``, one line; its record
    is ``failed``), the environment differences it ran with (``warnings``)."""

    node: str
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    record: str | None = None
    value: Any = None


@dataclass
class NodeCheckedTask:
    """The task function a Ray sweep job runs on its node: checks the node (:meth:`check`), then
    runs ``task_function`` — unless a check failed, which records the job ``failed`` without
    starting it. Built in the driver for each job (``driver_env``: the driver's fingerprint;
    ``driver_lock``: its lock file; ``env_check``: the sweep's ``hydra.launcher.env_check``;
    ``given_paths``: the path values the driver made absolute, as the user gave them)."""

    task_function: Callable[[DictConfig], Any]
    driver_env: dict[str, Any]
    driver_lock: str
    env_check: str = "error"
    given_paths: dict[str, str] = field(default_factory=dict)

    def __call__(self, cfg: DictConfig) -> NodeReport:
        report = self.check(cfg)
        if report.error is None:
            report.value = self.task_function(cfg)
        return report

    def check(self, cfg: DictConfig) -> NodeReport:
        """Fingerprint this node's environment into ``cfg.cluster`` (``environment``, and
        ``env_differences`` from the driver's unless ``env_check`` is off), then fail the job —
        record it ``failed`` with one line naming what and where — if the environment differs
        and ``env_check`` is ``error``, or a data path (:data:`DATA_PATH_KEYS`) is not on the node."""
        node = node_name()
        env = environment_fingerprint()  # once per job: one small file hashed, one git call
        diffs = [] if self.env_check == "off" else \
            environment_differences(env, self.driver_env, node, lock_path(), self.driver_lock)
        with open_dict(cfg):  # in run.json's config, beside what the job was asked to do
            cfg.cluster = {"environment": env, "env_differences": None if self.env_check == "off" else diffs}
        report = NodeReport(node=node, warnings=diffs if self.env_check == "warn" else [])
        missing = missing_data_paths(cfg)
        error: SdfreconError | None = None
        if diffs and self.env_check == "error":
            also = f"; and {missing_paths_error(missing, node, self.given_paths)}" if missing else ""
            error = EnvironmentMismatch(f"the environment differs from the driver's: {'; '.join(diffs)} "
                                        f"(hydra.launcher.env_check=error){also}")
        elif missing:
            error = missing_paths_error(missing, node, self.given_paths)
        if error is not None:
            report.error = f"{type(error).__name__}: {error}"
            report.record = str(record_job_failure(cfg, error))
        return report
