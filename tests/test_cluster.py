"""Sweeps on a real multi-node Ray cluster joined by address (``hydra/launcher=ray_cluster`` with
``RAY_ADDRESS``): a head and a second node started on loopback by ``ray.cluster_utils.Cluster``,
the sweep a separate process that only connects, each job's record naming the Ray node it ran on."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.test_sweep import REPO, TINY, only_sweep


def test_two_job_sweep_spreads_over_two_nodes_of_an_existing_cluster(tmp_path):
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False},
                      enable_token_auth=False)
    try:
        cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        env = dict(os.environ, RAY_ADDRESS=cluster.address, OMP_NUM_THREADS="1")
        proc = subprocess.run(
            [sys.executable, "-m", "sdfrecon", "-m", "+sweep=density", "model/density=volsdf,neus",
             "hydra/launcher=ray_cluster", "hydra.launcher.ray.remote.num_cpus=1", f"runs_dir={tmp_path}", *TINY],
            cwd=REPO, env=env, capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "object_store_memory" not in proc.stderr
        sweep = only_sweep(tmp_path, "density")
        recs = [json.loads((sweep / str(i) / "run.json").read_text()) for i in (0, 1)]
        assert [r["status"] for r in recs] == ["completed", "completed"]
        nodes = {r["node"]["id"] for r in recs}
        assert len(nodes) == 2, [r["node"] for r in recs]  # one CPU a node and a job: both nodes worked
        assert json.loads((sweep / "report.json").read_text())["counts"] == {"completed": 2}
        status = subprocess.run([sys.executable, "-m", "sdfrecon.status", str(sweep)], cwd=REPO,
                                capture_output=True, text=True, timeout=60)
        assert status.returncode == 0 and "2 runs: 2 completed" in status.stdout
    finally:
        cluster.shutdown()
