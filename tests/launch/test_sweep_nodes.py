"""What a Ray sweep's nodes must share with the driver, checked (sdfrecon/launch/cluster.py): relative
paths made absolute in the driver, data paths checked on the node, environment fingerprints
compared, and a job that fails its checks recorded ``failed`` without starting — no Ray here (the
real cluster is tests/launch/test_cluster.py)."""
from __future__ import annotations

import hashlib
import json
import os
import platform
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.hydra_config import HydraConfig
from omegaconf import OmegaConf, open_dict

from sdfrecon.config.errors import ConfigError
from sdfrecon.config.schemas import register_resolvers
from sdfrecon.launch.cluster import (LOCK_ENV, EnvironmentMismatch, NodeCheckedTask, NodeReport, absolute_path,
                                     check_env_mode, environment_differences, environment_fingerprint, is_local_path,
                                     lock_path, missing_data_paths, missing_paths_error, resolve_job_paths)

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"


def test_only_local_paths_are_paths():
    assert is_local_path("data/cow.obj") and is_local_path("/abs/x") and is_local_path("~/x.npz")
    for v in (None, "", "???", "procedural:hex_nut", "s3://bucket/x.obj", 3, True):
        assert not is_local_path(v), v


def test_a_relative_path_is_made_absolute_as_the_driver_reads_it(tmp_path):
    cwd, root = tmp_path / "cwd", tmp_path / "checkout"
    (cwd / "data").mkdir(parents=True)
    (cwd / "data" / "a.obj").write_text("")
    (root / "shared").mkdir(parents=True)
    (root / "shared" / "b.obj").write_text("")
    assert absolute_path("data/a.obj", cwd, root) == str(cwd / "data" / "a.obj")  # the working directory first
    assert absolute_path("shared/b.obj", cwd, root) == str(root / "shared" / "b.obj")  # else the checkout
    assert absolute_path("./nowhere/../c.obj", cwd, root) == str(cwd / "c.obj")  # neither: the working directory
    assert absolute_path("/x/y.obj", cwd, root) == "/x/y.obj"
    assert absolute_path("~/z.npz", cwd, root) == str(Path.home() / "z.npz")  # the driver's home


def test_the_path_keys_of_a_job_config_are_resolved_in_place(tmp_path):
    cfg = OmegaConf.create({"runs_dir": "runs", "dataset": {"path": "data/a.obj", "root": "/abs/scene",
                                                            "gt_mesh": "procedural:plane", "cache_dir": None,
                                                            "name": "${oc.env:NOPE_NOT_SET,x}"}})
    OmegaConf.set_struct(cfg, True)
    (tmp_path / "checkout" / "runs").mkdir(parents=True)  # outputs never go to the checkout's, only data is looked up there
    given = resolve_job_paths(cfg, tmp_path, tmp_path / "checkout")
    assert given == {"dataset.path": "data/a.obj", "runs_dir": "runs"}
    assert cfg.dataset.path == str(tmp_path / "data" / "a.obj") and cfg.runs_dir == str(tmp_path / "runs")
    assert cfg.dataset.root == "/abs/scene" and cfg.dataset.gt_mesh == "procedural:plane"
    assert resolve_job_paths(OmegaConf.create({"dataset": {"path": "???"}}), tmp_path) == {}  # left to the task


def test_missing_data_paths_are_named_in_one_line(tmp_path):
    (tmp_path / "here.obj").write_text("")
    cfg = OmegaConf.create({"dataset": {"path": str(tmp_path / "here.obj"), "root": str(tmp_path / "gone"),
                                        "gt_mesh": str(tmp_path / "gt.ply"), "cache_dir": str(tmp_path / "c")}})
    missing = missing_data_paths(cfg)
    assert missing == [("dataset.root", str(tmp_path / "gone")), ("dataset.gt_mesh", str(tmp_path / "gt.ply"))]
    err = missing_paths_error(missing, "n1 (Ray node 10.0.0.2)", {"dataset.root": "gone"})
    assert isinstance(err, ConfigError) and err.field == "dataset.root" and "\n" not in str(err)
    assert str(err) == (f"dataset.root: {tmp_path / 'gone'} (given as 'gone'): no such file or directory on node "
                        f"n1 (Ray node 10.0.0.2); also missing there: dataset.gt_mesh={tmp_path / 'gt.ply'}")


def test_the_fingerprint_hashes_the_lock_file_it_is_pointed_at(tmp_path, monkeypatch):
    lock = tmp_path / "requirements.lock"
    lock.write_text("torch==2.13.0\n")
    fp = environment_fingerprint(lock)
    assert fp["requirements_lock"] == hashlib.sha256(lock.read_bytes()).hexdigest()
    assert fp["python"] == platform.python_version() and fp["torch"]
    assert environment_fingerprint(tmp_path / "none.lock")["requirements_lock"] is None
    assert environment_fingerprint(lock, root=tmp_path)["sdfrecon_commit"] is None  # not a checkout
    monkeypatch.setenv(LOCK_ENV, str(lock))  # the documented hook: the lock this node was installed from
    assert lock_path() == lock and environment_fingerprint() == {**environment_fingerprint(lock),
                                                                 "sdfrecon_commit": fp["sdfrecon_commit"]}
    monkeypatch.delenv(LOCK_ENV)
    assert lock_path() == REPO / "requirements.lock"


def test_environment_differences_name_the_node_and_what_differs():
    driver = {"requirements_lock": "3c4d" + "0" * 60, "python": "3.11.9", "torch": "2.13.0", "sdfrecon_commit": "ab" * 20}
    assert environment_differences(dict(driver), driver, "n1") == []
    node = {**driver, "requirements_lock": "1a2b" + "f" * 60, "torch": "2.12.1"}
    assert environment_differences(node, driver, "n1 (Ray node 10.0.0.2)") == [
        "requirements.lock sha256 1a2bffffffff on node n1 (Ray node 10.0.0.2) vs 3c4d00000000 on the driver",
        "torch 2.12.1 on node n1 (Ray node 10.0.0.2) vs 2.13.0 on the driver"]
    # a commit known on one side only is no difference; a lock missing on one side is
    node = {**driver, "sdfrecon_commit": None, "requirements_lock": None}
    assert environment_differences(node, driver, "n1", node_lock="/opt/x/requirements.lock") == [
        "requirements.lock sha256 missing (/opt/x/requirements.lock) on node n1 vs 3c4d00000000 on the driver"]


def test_env_check_modes():
    assert [check_env_mode(m) for m in ("error", "WARN", "off")] == ["error", "warn", "off"]
    with pytest.raises(ConfigError, match=r"hydra.launcher.env_check: expected one of error, warn, off, got 'loud'"):
        check_env_mode("loud")


def test_launcher_env_check_defaults():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for name, mode in (("ray_cluster", "error"), ("ray_local", "warn")):
            cfg = compose("config", overrides=[f"hydra/launcher={name}"], return_hydra_config=True)
            assert cfg.hydra.launcher.env_check == mode
            assert cfg.hydra.launcher._target_ == "hydra_plugins.sdfrecon_launcher.ray_launcher.RayLauncher"
        cfg = compose("config", overrides=["hydra/launcher=ray_cluster", "hydra.launcher.env_check=off"],
                      return_hydra_config=True)
        assert cfg.hydra.launcher.env_check == "off"


def test_ray_workers_get_the_plugin_hook_unless_the_config_names_its_own(monkeypatch):
    pytest.importorskip("ray")
    import sys

    from sdfrecon.launch.cluster import worker_setup
    from sdfrecon.launch.ray_launcher import WORKER_SETUP_HOOK, init_options

    init = OmegaConf.create({"address": "auto", "runtime_env": {"env_vars": {"A": "1"}}})
    assert init_options(init) == {"address": "auto", "runtime_env": {"env_vars": {"A": "1"},
                                                                     "worker_process_setup_hook": WORKER_SETUP_HOOK}}
    assert init_options({"runtime_env": {"worker_process_setup_hook": "mine.hook"}}) == \
        {"runtime_env": {"worker_process_setup_hook": "mine.hook"}}
    assert init_options({"address": None}, setup_hook=False) == {"address": None}
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p != str(REPO)])
    worker_setup()
    assert str(REPO) in sys.path  # the checkout that holds hydra_plugins/sdfrecon_launcher


# -- a job's checks on its node, without Ray --------------------------------------------------------

@pytest.fixture
def job_cfg(tmp_path):
    """A sweep job's config as the Ray launcher hands it to its task (hydra node set as the
    current HydraConfig, output directory under ``tmp_path``), for ``dataset=points``."""
    register_resolvers()
    (tmp_path / "pts.npy").write_bytes(b"")
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=["task=fit_points", "dataset=points", "dataset.path=pts.npy",
                                           f"runs_dir={tmp_path / 'runs'}", "sweep_name=nodes"],
                      return_hydra_config=True)
    with open_dict(cfg):
        cfg.hydra.runtime.output_dir = str(tmp_path / "runs" / "sweeps" / "nodes" / "t" / "0")
        cfg.hydra.job.num = 0
        cfg.hydra.overrides.task = ["dataset.path=pts.npy"]
    given = resolve_job_paths(cfg, tmp_path)
    HydraConfig.instance().set_config(cfg)
    task_cfg = OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])
    OmegaConf.set_struct(task_cfg, True)
    yield task_cfg, given, Path(cfg.hydra.runtime.output_dir)
    HydraConfig.instance().cfg = None  # no job's config left for later tests


def test_a_job_whose_node_matches_runs_its_task_and_records_the_fingerprint(job_cfg):
    cfg, given, run_dir = job_cfg
    seen = []
    task = NodeCheckedTask(lambda c: seen.append(OmegaConf.to_container(c.cluster)) or "done",
                           environment_fingerprint(), str(lock_path()), "error", given)
    report = task(cfg)
    assert isinstance(report, NodeReport) and report.error is None and report.value == "done"
    assert seen == [{"environment": environment_fingerprint(), "env_differences": []}]
    assert not (run_dir / "run.json").exists()  # the task writes its own record


def test_a_job_whose_data_is_not_on_its_node_is_recorded_failed_without_starting(job_cfg, tmp_path):
    cfg, given, run_dir = job_cfg
    os.remove(tmp_path / "pts.npy")
    task = NodeCheckedTask(lambda c: pytest.fail("the task started"), environment_fingerprint(),
                           str(lock_path()), "error", given)
    report = task(cfg)
    assert report.error.startswith(f"ConfigError: dataset.path: {tmp_path / 'pts.npy'} (given as 'pts.npy'): "
                                   "no such file or directory on node ")
    assert report.record == str(run_dir / "run.json")
    rec = json.loads((run_dir / "run.json").read_text())
    assert rec["status"] == "failed" and rec["error"]["type"] == "ConfigError"
    assert rec["error"]["message"] == report.error.split(": ", 1)[1]
    assert rec["task"] == "fit_points" and rec["sweep"]["job"] == 0 and rec["overrides"] == ["dataset.path=pts.npy"]
    assert rec["config"]["dataset"]["path"] == str(tmp_path / "pts.npy")
    assert rec["config"]["cluster"]["environment"] == environment_fingerprint()


@pytest.mark.parametrize("mode", ["error", "warn", "off"])
def test_an_environment_that_differs_from_the_drivers(job_cfg, mode):
    cfg, given, run_dir = job_cfg
    driver = {**environment_fingerprint(), "torch": "0.0.1"}
    ran = []
    report = NodeCheckedTask(lambda c: ran.append(1), driver, "/driver/requirements.lock", mode, given)(cfg)
    if mode == "error":
        assert not ran and report.error.startswith("EnvironmentMismatch: the environment differs from the driver's: "
                                                   "torch ")
        assert f"on node {report.node} vs 0.0.1 on the driver (hydra.launcher.env_check=error)" in report.error
        rec = json.loads((run_dir / "run.json").read_text())
        assert rec["status"] == "failed" and rec["error"]["type"] == EnvironmentMismatch.__name__
        torch = environment_fingerprint()["torch"]
        assert rec["config"]["cluster"]["env_differences"] == [f"torch {torch} on node {report.node} vs 0.0.1 on the driver"]
    else:
        assert ran and report.error is None
        assert bool(report.warnings) == (mode == "warn")
        assert cfg.cluster.env_differences == (None if mode == "off" else report.warnings)
