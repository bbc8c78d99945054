"""Sweeps on a real multi-node Ray cluster joined by address (``hydra/launcher=ray_cluster`` with
``RAY_ADDRESS``): a head and more nodes started on loopback by ``ray.cluster_utils.Cluster``, the
sweep a separate process that only connects, each job's record naming the Ray node it ran on; the
checks of each job's node against the driver — relative data paths, a missing one, a node installed
from another lock file (sdfrecon/launch/cluster.py); and a node killed under a running job, with and
without a retry left (sdfrecon/launch/ray_launcher.py)."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import pytest

from tests.launch.test_sweep import REPO, TINY, only_sweep

# Ray tests run by `make test-cluster` (which .ci/run runs after `make test`), not by `make test`:
# their nodes and workers spend most of their time waiting, which would hold up the suite's cores
pytestmark = pytest.mark.ray

# the head declares a node dead after ~4 s without an answer (Ray's default is ~15-30 s); loose
# enough that a live node of a loaded 2-core machine still answers in time
FAST_NODE_DEATH = {"health_check_initial_delay_ms": 0, "health_check_period_ms": 1000,
                   "health_check_timeout_ms": 1500, "health_check_failure_threshold": 4}


def start_cluster(workers: int) -> Any:
    """A loopback Ray cluster: a head and ``workers`` more nodes, one CPU each (their working
    directory, and their workers', is this process's)."""
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, enable_token_auth=False,
                      head_node_args={"num_cpus": 1, "include_dashboard": False, "_system_config": FAST_NODE_DEATH})
    for _ in range(workers):
        cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    return cluster


def sweep_command(runs: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sdfrecon", "-m", "+sweep=density", "model/density=volsdf,neus",
            "hydra/launcher=ray_cluster", "hydra.launcher.ray.remote.num_cpus=1", f"runs_dir={runs}", *TINY, *extra]


@pytest.fixture(scope="class")
def cluster() -> Any:
    """One loopback cluster (a head and one more node) for the tests of a class: each test pays
    for its sweep, not for another cluster's start."""
    pytest.importorskip("ray")
    cluster = start_cluster(workers=1)
    yield cluster
    cluster.shutdown()


class TestOnOneCluster:
    """Sweeps joining the same cluster one after the other (the cluster is shut down after the
    class, before the node-kill tests start their own)."""

    def test_four_job_sweep_spreads_over_two_nodes_of_an_existing_cluster(self, tmp_path, cluster):
        env = dict(os.environ, RAY_ADDRESS=cluster.address, OMP_NUM_THREADS="1")
        proc = subprocess.run(sweep_command(tmp_path, "seeds=2"), cwd=REPO, env=env, capture_output=True, text=True,
                              timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "object_store_memory" not in proc.stderr
        sweep = only_sweep(tmp_path, "density")
        recs = [json.loads((sweep / str(i) / "run.json").read_text()) for i in range(4)]
        assert [r["status"] for r in recs] == ["completed"] * 4
        nodes = {r["node"]["id"] for r in recs}
        assert len(nodes) == 2, [r["node"] for r in recs]  # one CPU a node and a job: both nodes worked
        # the same checkout everywhere: the same fingerprint as the driver's, no difference
        assert all(r["config"]["cluster"]["env_differences"] == [] for r in recs)
        assert all(r["config"]["cluster"]["environment"]["requirements_lock"] for r in recs)
        assert json.loads((sweep / "report.json").read_text())["counts"] == {"completed": 4}
        status = subprocess.run([sys.executable, "-m", "sdfrecon.records.status", str(sweep)], cwd=REPO,
                                capture_output=True, text=True, timeout=60)
        assert status.returncode == 0 and "4 runs: 4 completed" in status.stdout

    def test_each_job_is_checked_on_its_node_against_the_driver(self, tmp_path, cluster):
        """A sweep started from another working directory than the node's (this process's),
        through a node whose environment names another lock file (``SDFRECON_REQUIREMENTS_LOCK``,
        the hook for a lock kept outside the checkout), with ``env_check=warn``: a relative data
        path and a relative ``runs_dir`` mean the driver's files, and that job completes, the
        lock's difference recorded and named in a warning with the node and both hashes; a data
        path that is not on the node fails its job before training, recorded ``failed`` with one
        ``error:`` line naming the key, the path and the node. (``env_check=error``, the cluster's
        default, failing a job on that difference: tests/launch/test_sweep_nodes.py.)"""
        import hashlib

        from sdfrecon.launch.cluster import LOCK_ENV

        other_lock = tmp_path / "other.lock"
        other_lock.write_text("torch==0.0.1\n")
        # no CPU to offer: only the jobs asking for its resource run there
        node = cluster.add_node(num_cpus=0, resources={"other_lock": 2}, env_vars={LOCK_ENV: str(other_lock)})
        try:
            cluster.wait_for_nodes()
            driver = points_driver(tmp_path)
            proc = checked_sweep(cluster, driver, "dataset.path=data/pts.npy,data/missing.npy",
                                 "hydra.launcher.env_check=warn", "hydra.launcher.ray.remote.num_cpus=0",
                                 "+hydra.launcher.ray.remote.resources={other_lock: 1}")
        finally:
            cluster.remove_node(node)
        assert Path.cwd() != driver
        assert proc.returncode == 1, proc.stderr[-3000:]
        sweep = only_sweep(driver / "runs", "nodes")  # runs_dir=runs: the driver's, not the node's
        ok, lost = (json.loads((sweep / str(i) / "run.json").read_text()) for i in (0, 1))
        assert (ok["status"], lost["status"]) == ("completed", "failed"), proc.stderr[-3000:]
        assert ok["node"]["id"] == lost["node"]["id"] == node.node_id
        assert ok["config"]["dataset"]["path"] == str(driver / "data" / "pts.npy")
        where = f"on node {ok['host']} (Ray node {ok['node']['ip']})"
        mine = hashlib.sha256((REPO / "requirements.lock").read_bytes()).hexdigest()
        theirs = hashlib.sha256(other_lock.read_bytes()).hexdigest()
        diff = f"requirements.lock sha256 {theirs[:12]} {where} vs {mine[:12]} on the driver"
        assert ok["config"]["cluster"]["environment"]["requirements_lock"] == theirs  # the node's fingerprint
        assert ok["config"]["cluster"]["env_differences"] == [diff]
        missing = f"dataset.path: {driver / 'data' / 'missing.npy'} (given as 'data/missing.npy'): " \
                  f"no such file or directory {where}"
        assert lost["error"]["type"] == "ConfigError" and lost["error"]["message"] == missing
        assert lost["summary"] == {} and not (sweep / "1" / "metrics.jsonl").exists()  # no training
        lines = proc.stderr.splitlines()
        assert [ln for ln in lines if ln.startswith("error: ")] == [
            f"error: sweep job 1 (dataset.path=data/missing.npy) not started: ConfigError: {missing} "
            f"(recorded as failed in {sweep / '1' / 'run.json'}; the sweep goes on)"], proc.stderr[-3000:]
        assert sorted(ln for ln in lines if ln.startswith("warning: sweep job")) == [  # in completion order
            f"warning: sweep job {i} (dataset.path=data/{f}.npy) runs in another environment than the driver's: "
            f"{diff} (hydra.launcher.env_check=warn)" for i, f in ((0, "pts"), (1, "missing"))]
        assert f"1 sweep job(s) failed: {sweep / '1'}" in proc.stderr


def points_driver(tmp_path: Path) -> Path:
    """The working directory of a sweep over point clouds: ``data/pts.npy`` (points of a sphere)."""
    import numpy as np

    driver = tmp_path / "driver"
    (driver / "data").mkdir(parents=True)
    v = np.random.default_rng(0).normal(size=(600, 3))
    np.save(driver / "data" / "pts.npy", v / np.linalg.norm(v, axis=1, keepdims=True))
    return driver


def checked_sweep(cluster: Any, driver: Path, *overrides: str) -> subprocess.CompletedProcess:
    """A tiny fit_points sweep (``sweep_name=nodes``, ``runs_dir=runs``, no report: ~2 s of plots)
    joining ``cluster``, run from ``driver``."""
    cmd = [sys.executable, "-m", "sdfrecon", "-m", "task=fit_points", "dataset=points", "hydra/launcher=ray_cluster",
           "runs_dir=runs", "sweep_name=nodes", "progress=false", "device=cpu",
           "task.train.steps=4", "task.train.batch_points=300", "task.train.n_uniform=128", "task.train.n_near=128",
           "task.eval.every_steps=0", "task.mesh.resolution=24", "task.gif.frames=0", "task.metrics.n_samples=500",
           "task.eval.n_samples=500", "hydra.callbacks.sweep_report.enabled=false", *overrides]
    env = dict(os.environ, RAY_ADDRESS=cluster.address, OMP_NUM_THREADS="1")
    return subprocess.run(cmd, cwd=driver, env=env, capture_output=True, text=True, timeout=300)


def wait_for(what: str, predicate: Callable[[], Any], timeout: float, proc: subprocess.Popen) -> Any:
    """Poll ``predicate`` (files another process writes: nothing to await) until it returns a true
    value, the sweep process ends, or ``timeout`` s pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended (rc {proc.returncode}) before {what}")
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


# jobs long enough to be killed while they train: ~200 steps of ~25 ms after a few seconds of set-up
LONGER = ["task.train.steps=200", "task.eval.every_steps=0", "task.train.checkpoint_every=50"]
KILL_AT_STEP = 10


def training_job_on(runs: Path, node_ids: set[str]) -> tuple[Path, dict] | None:
    """A sweep job whose record says ``running`` on one of ``node_ids`` and that has logged a
    training step ≥ KILL_AT_STEP, if any."""
    for rec_path in sorted(runs.glob("sweeps/density/*/*/run.json")):
        try:
            rec = json.loads(rec_path.read_text())
        except (OSError, ValueError):
            continue
        if rec.get("status") != "running" or (rec.get("node") or {}).get("id") not in node_ids:
            continue
        metrics = rec_path.parent / "metrics.jsonl"
        rows = [json.loads(ln) for ln in metrics.read_text().splitlines()[:-1]] if metrics.is_file() else []
        if any(r.get("kind") == "train" and r["step"] >= KILL_AT_STEP for r in rows):  # last line may be torn
            return rec_path.parent, rec
    return None


@pytest.mark.parametrize("max_retries", [0, 1])
def test_a_node_killed_under_a_running_job(tmp_path, max_retries):
    """The node running a job dies (its job process frozen, then every process of the node killed,
    as a machine that goes away): with a retry left the job runs again on another node and
    completes, its record listing the lost attempt; without one the driver records it failed with
    the reason, the sweep exits non-zero naming it and `sdfrecon.records.status` shows it failed. The other
    job completes either way, and no record of the dead attempt reads completed or running."""
    pytest.importorskip("ray")
    cluster = start_cluster(workers=1 + max_retries)  # with a retry, a spare node for it
    try:
        env = dict(os.environ, RAY_ADDRESS=cluster.address, OMP_NUM_THREADS="1")
        out, err = tmp_path / "sweep.out", tmp_path / "sweep.err"
        runs = tmp_path / "runs"
        with open(out, "w") as fo, open(err, "w") as fe:
            cmd = sweep_command(runs, *LONGER, f"hydra.launcher.ray.remote.max_retries={max_retries}")
            proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=fo, stderr=fe, text=True)
        try:
            workers = {n.node_id: n for n in cluster.worker_nodes}  # the head keeps the driver's connection
            job, rec = wait_for("a job training on a worker node", lambda: training_job_on(runs, set(workers)),
                                120, proc)
            os.kill(rec["pid"], signal.SIGSTOP)  # the job writes nothing more from here
            cluster.remove_node(workers[rec["node"]["id"]], allow_graceful=False)
            try:
                os.kill(rec["pid"], signal.SIGKILL)
            except ProcessLookupError:
                pass
            rc = proc.wait(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
        stderr = err.read_text()
        sweep = job.parent
        lost = json.loads((job / "run.json").read_text())
        other_dir = next(d for d in sweep.iterdir() if d.is_dir() and d.name.isdigit() and d != job)
        other = json.loads((other_dir / "run.json").read_text())
        assert other["status"] == "completed", stderr[-3000:]
        report = json.loads((sweep / "report.json").read_text())
        status = subprocess.run([sys.executable, "-m", "sdfrecon.records.status", str(sweep)], cwd=REPO,
                                capture_output=True, text=True, timeout=60)
        if max_retries:
            assert rc == 0, stderr[-3000:]
            assert lost["status"] == "completed" and lost["node"]["id"] != rec["node"]["id"]
            assert [a["node"]["id"] for a in lost["attempts"]] == [rec["node"]["id"]]
            dead = lost["attempts"][0]
            assert dead["status"] == "running" and dead["pid"] == rec["pid"] and dead["last_step"] >= KILL_AT_STEP
            rows = map(json.loads, (job / "metrics.jsonl").read_text().splitlines())
            steps = [r["step"] for r in rows if r.get("step") is not None]
            assert steps == sorted(steps) and steps[-1] == 200  # the retry's rows only, from step 0
            assert f"note: sweep job {job.name} ran 2 times: an earlier attempt on node {rec['node']['id'][:12]} died" \
                in stderr
            assert report["counts"] == {"completed": 2}
            assert status.returncode == 0 and "2 runs: 2 completed" in status.stdout
            assert re.search(rf"^{job.name}\s+completed\s+2\s", status.stdout, re.M), status.stdout  # 2 tries
        else:
            assert rc == 1, stderr[-3000:]
            assert lost["status"] == "failed" and lost["error"]["type"] == "NodeLost", lost["error"]
            assert "Ray lost the job" in lost["error"]["message"] and "max_retries=0" in lost["error"]["message"]
            assert lost["node"]["id"] == rec["node"]["id"] and lost["ended_at"]
            density = lost["config"]["model"]["density"]["name"]
            # the node's death, or its worker's when the owner notices that first
            assert re.search(rf"error: sweep job {job.name} \(model/density={density}\) lost: "
                             r"(NodeDiedError|WorkerCrashedError): ", stderr), stderr[-3000:]
            assert f"1 sweep job(s) failed: {job.resolve()}" in stderr
            assert report["counts"] == {"completed": 1, "failed": 1}
            assert status.returncode == 1 and "1 completed, 1 failed" in status.stdout
            assert "Ray lost the job" in status.stdout
    finally:
        cluster.shutdown()
