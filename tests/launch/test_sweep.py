"""Sweeps (sdfrecon/launch/sweep.py, conf/sweep/, conf/hydra/launcher/, conf/profile/): the sweep configs
compose to the points the issue asks for, threads per parallel job, and real multiruns through
the joblib and Ray launchers with their report (run as subprocesses)."""
from __future__ import annotations

import itertools
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.types import RunMode
from omegaconf import OmegaConf

from sdfrecon.config.errors import ConfigError
from sdfrecon.launch.sweep import concurrent_jobs, job_threads
from sdfrecon.records.scan import sweep_jobs

REPO = Path(__file__).resolve().parents[2]
CONF = REPO / "conf"

# a sweep job small enough for the suite: 16 views of 16×16, 4 steps, tiny meshes and GIFs. Four
# steps learn next to nothing (a collapse by task=fit_images' rule): such a job is recorded as
# completed with summary.collapsed here, since these tests are about the sweep machinery
TINY = ["dataset=synthetic", "+profile=quick", "progress=false", "device=cpu", "task.train.steps=4",
        "task.eval.fail_on_collapse=false",
        "task.eval.every_steps=2", "dataset.camera.n_views=10", "dataset.camera.width=16",
        "dataset.camera.height=16", "dataset.eval_views=2", "dataset.n_gt_points=2000",
        "task.train.batch_rays=128", "renderer.n_coarse=16", "renderer.n_fine=8",
        "task.train.n_eik_uniform=64", "task.train.n_eik_near=64", "task.eval.resolution=32",
        "task.eval.n_samples=2000", "task.mesh.resolution=32", "task.metrics.n_samples=2000",
        "task.gif.frames=2", "task.gif.size=32"]


def sweep_points(name: str, *overrides: str) -> list[dict]:
    """Compose ``+sweep=<name>`` and expand its sweeper params (as Hydra's basic sweeper does, a
    cartesian product; command-line overrides replace a param); return each job's resolved
    config (without the hydra node)."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=[f"+sweep={name}", *overrides], return_hydra_config=True)
        assert cfg.hydra.mode == RunMode.MULTIRUN
        params = dict(cfg.hydra.sweeper.params)
        for o in overrides:
            params.pop(o.split("=", 1)[0], None)
        parser = OverridesParser.create()
        axes = [[f"{k}={v}" for v in parser.parse_override(f"{k}={vals}").sweep_iterator()]
                for k, vals in params.items()]
        jobs = []
        for combo in itertools.product(*axes):
            c = compose("config", overrides=[f"+sweep={name}", *overrides, *combo])
            jobs.append(OmegaConf.to_container(c, resolve=True))
    return jobs


def test_beta_sweep_is_five_fixed_betas_and_one_learnt_on_both_datasets():
    jobs = sweep_points("beta")
    assert len(jobs) == 12
    assert {j["dataset"]["name"] for j in jobs} == {"torus", "lego"}
    for ds in ("torus", "lego"):
        dens = [j["model"]["density"] for j in jobs if j["dataset"]["name"] == ds]
        assert all(d["name"] == "volsdf" and d["alpha"] is None for d in dens)  # alpha = 1/beta
        assert sorted(d["beta"] for d in dens if not d["learn_beta"]) == [0.005, 0.01, 0.05, 0.1, 0.5]
        assert sum(d["learn_beta"] for d in dens) == 1
    assert all(j["task"]["name"] == "fit_images" and j["sweep_name"] == "beta" for j in jobs)


def test_s_sweep_is_four_naive_s_and_unbiased_learnt():
    jobs = sweep_points("s", "dataset=lego")
    dens = [j["model"]["density"] for j in jobs]
    assert {j["dataset"]["name"] for j in jobs} == {"lego"}  # a command-line dataset wins
    assert sorted(d["s"] for d in dens if d["name"] == "neus_naive" and not d["learn_s"]) == [10, 50, 100, 500]
    assert [d["learn_s"] for d in dens if d["name"] == "neus"] == [True]


def test_views_sweep_pairs_20_and_all_views_on_the_same_eval_views():
    jobs = sweep_points("views")
    assert len(jobs) == 8
    assert {(j["model"]["density"]["name"], j["dataset"]["n_views"]) for j in jobs} == \
        {(d, n) for d in ("volsdf", "neus") for n in (20, "all")}
    for ds in ("torus", "lego"):  # the eval views do not depend on n_views
        assert len({json.dumps(j["dataset"]["eval_views"]) for j in jobs if j["dataset"]["name"] == ds}) == 1


def test_seeds_repeat_every_configuration_on_the_same_views():
    jobs = sweep_points("views", "seeds=3", "dataset=synthetic", "model/density=volsdf")
    assert len(jobs) == 2 * 3
    for nv in (20, "all"):
        same = [j for j in jobs if j["dataset"]["n_views"] == nv]
        assert sorted(j["seed"] for j in same) == [0, 1, 2]
        assert all(j["dataset"]["view_seed"] == 0 for j in same)  # the seed repeats the fit, not the view choice
    assert [j["seed"] for j in sweep_points("beta", "dataset=lego", "sweep_point=learned")] == [0]  # seeds=1
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):  # every sweep takes seeds=N
        for name in ("beta", "s", "density", "views"):
            cfg = compose("config", overrides=[f"+sweep={name}", "seeds=4"], return_hydra_config=True)
            assert cfg.hydra.sweeper.params.seed == "range(0,4)", name


def test_ranking_profile_trains_to_the_end_of_a_short_schedule():
    (job,) = sweep_points("views", "+profile=ranking", "dataset=lego", "model/density=volsdf", "dataset.n_views=20")
    t = job["task"]
    assert job["profile"] == "ranking" and t["train"]["steps"] == 500 and t["train"]["schedule"] == "cosine"
    assert t["train"]["max_seconds"] is None  # the schedule ends with the steps, not cut short
    assert t["eval"]["every_steps"] == 0 and t["mesh"]["resolution"] == 128 and t["gif"]["frames"] == 8


def test_density_sweep_and_quick_profile():
    jobs = sweep_points("density", "+profile=quick")
    assert sorted({j["model"]["density"]["name"] for j in jobs}) == ["neus", "neus_naive", "volsdf"]
    assert all(j["task"]["train"]["steps"] == 200 and j["profile"] == "quick" for j in jobs)


def test_launcher_configs_compose():
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for name, key in (("local", "n_jobs"), ("ray_local", "ray"), ("ray_cluster", "ray")):
            cfg = compose("config", overrides=[f"hydra/launcher={name}"], return_hydra_config=True)
            assert key in cfg.hydra.launcher
        cfg = compose("config", overrides=["hydra/launcher=ray_cluster"], return_hydra_config=True)
        os.environ["RAY_ADDRESS"] = "ray://head:10001"
        try:
            assert cfg.hydra.launcher.ray.init.address == "ray://head:10001"
        finally:
            del os.environ["RAY_ADDRESS"]
        default = compose("config", return_hydra_config=True)
        assert "JoblibLauncher" in default.hydra.launcher._target_  # local parallel by default


JOBLIB = {"_target_": "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher", "n_jobs": 2}
RAY = {"_target_": "hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher", "ray": {"remote": {"num_cpus": 1}}}
BASIC = {"_target_": "hydra._internal.core_plugins.basic_launcher.BasicLauncher"}


@pytest.mark.parametrize("launcher,cores,jobs,threads", [
    (JOBLIB, 2, 2, 1), (JOBLIB, 16, 2, 8), ({**JOBLIB, "n_jobs": -1}, 8, 8, 1),
    ({**JOBLIB, "n_jobs": 1}, 8, 1, None), (RAY, 4, 4, 1), (BASIC, 8, 1, None),
])
def test_one_thread_per_job_when_jobs_share_the_cores(launcher, cores, jobs, threads):
    assert concurrent_jobs(launcher, cores) == jobs
    assert job_threads("auto", launcher, multirun=True, cores=cores) == threads


def test_thread_setting():
    assert job_threads("auto", None, multirun=False, cores=2) is None  # a single run keeps torch's default
    assert job_threads(3, JOBLIB, multirun=True, cores=2) == 3
    with pytest.raises(ConfigError, match="threads"):
        job_threads("many", None, multirun=False)


def test_sweep_jobs_lists_jobs_in_order_and_flags_missing_records(tmp_path):
    for n in (0, 1, 10, 2):
        (tmp_path / str(n)).mkdir()
        (tmp_path / str(n) / "run.json").write_text(json.dumps({"status": "completed", "n": n}))
    (tmp_path / "3").mkdir()
    (tmp_path / "3" / "__main__.log").write_text("crashed before its record")
    (tmp_path / "4").mkdir()
    (tmp_path / "4" / "run.json").write_text("{not json")
    (tmp_path / "5").mkdir()  # empty: not started, not a job yet
    jobs = sweep_jobs(tmp_path)
    assert [Path(j["_dir"]).name for j in jobs] == ["0", "1", "2", "3", "4", "10"]
    assert [j["status"] for j in jobs] == ["completed"] * 3 + ["missing", "missing", "completed"]
    assert "no run record" in jobs[3]["error"]["message"] and "unreadable" in jobs[4]["error"]["message"]


# -- real multiruns --------------------------------------------------------------------------------

def run_sweep(tmp_path: Path, *args: str, timeout: int = 420) -> subprocess.CompletedProcess:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "sdfrecon", *args, f"runs_dir={tmp_path}"], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, env=env)


def only_sweep(tmp_path: Path, name: str) -> Path:
    (d,) = list((tmp_path / "sweeps" / name).iterdir())
    return d


def test_quick_sweep_completes_its_jobs_reports_them_and_fails_on_the_broken_one(tmp_path):
    """`+sweep=beta` with three points runs the jobs in parallel (joblib, one torch thread each);
    one forced to fail (β < 0) is recorded failed, the others complete, the sweep exits 1 naming
    the failure, and the callback writes the report: every job in the table (the failed one with
    its error), the β plot, the contact sheet."""
    proc = run_sweep(tmp_path, "+sweep=beta", "+sweep_points.broken={beta: -1.0, learn_beta: false}",
                     "sweep_point=broken,fixed_0.01,learned", *TINY)
    assert proc.returncode == 1 and "1 sweep job(s) failed" in proc.stderr, proc.stderr[-3000:]
    sweep = only_sweep(tmp_path, "beta")
    recs = [json.loads((sweep / str(i) / "run.json").read_text()) for i in (0, 1, 2)]
    assert [r["status"] for r in recs] == ["failed", "completed", "completed"]
    assert [r["summary"]["torch_threads"] for r in recs[1:]] == [1, 1]
    report = json.loads((sweep / "report.json").read_text())
    assert report["counts"] == {"completed": 2, "failed": 1}
    assert [(j["job"], j["status"]) for j in report["jobs"]] == [("0", "failed"), ("1", "completed"), ("2", "completed")]
    assert "model.density.beta" in report["jobs"][0]["error"]
    assert "model.density.beta" in report["swept"] and "model.density.learn_beta" in report["swept"]
    assert all(j["metrics"]["psnr"] is not None and j["metrics"]["chamfer_l1_pct"] is not None
               for j in report["jobs"][1:])
    md = (sweep / "report.md").read_text()
    assert "job 0" in md and "failed: ConfigError" in md
    # (★ marks the best job of its dataset)
    assert re.search(r"\| 1( ★)? \| completed( \(collapsed\))? \| 0\.01 \| False \|", md), md
    assert re.search(r"\| 2( ★)? \| completed( \(collapsed\))? \| 0\.05 \| True \|", md), md
    for png in ("metrics.png", "vs_beta.png", "psnr_vs_time.png", "contact_sheet.png"):
        assert (sweep / png).stat().st_size > 1000, png
    assert f"sweep report: {sweep / 'report.md'}" in proc.stdout + proc.stderr


def test_views_sweep_over_two_seeds_reports_mean_and_spread(tmp_path):
    """`seeds=2` through Hydra's sweeper and the joblib launcher: every configuration runs with seed
    0 and 1 (on the same training views), and the report groups them: the pairs table gives mean ±
    std and Welch's verdict, report.json the same as data."""
    # four steps learn little: the collapse rule relaxed, so that every job survives to be grouped
    # (a collapsed job counts as a failure: n of N completed; three views' hull is a blob darker
    # than the empty scene until trained, six views' is not)
    # (and only the final evaluation, no GIFs: nothing here reads them; the quick sweep above checks both)
    tiny = [o for o in TINY if not o.startswith(("task.eval.every_steps=", "task.gif.frames="))]
    proc = run_sweep(tmp_path, "+sweep=views", "dataset=synthetic", "model/density=volsdf", "dataset.n_views=6,all",
                     "seeds=2", *tiny, "task.eval.every_steps=0", "task.gif.frames=0",
                     "task.eval.collapse_margin_db=0", "task.eval.collapse_min_extent=0",
                     "task.eval.collapse_min_recall=0")
    assert proc.returncode == 0, proc.stderr[-3000:]
    sweep = only_sweep(tmp_path, "views")
    recs = [json.loads((sweep / str(i) / "run.json").read_text()) for i in range(4)]
    assert all(r["status"] == "completed" for r in recs)
    assert sorted(((r["config"]["dataset"]["n_views"], r["config"]["seed"]) for r in recs), key=str) == \
        [("all", 0), ("all", 1), (6, 0), (6, 1)]
    three = [r for r in recs if r["config"]["dataset"]["n_views"] == 6]
    assert three[0]["summary"]["views"]["train_views"] == three[1]["summary"]["views"]["train_views"]
    assert three[0]["summary"]["psnr"] != three[1]["summary"]["psnr"]  # another initialisation and batches
    report = json.loads((sweep / "report.json").read_text())
    (pair,) = report["pairs"]
    assert pair["a"]["n"] == 2 and pair["b"]["n"] == 2
    assert pair["dataset"] == "torus" and pair["density"] == "volsdf" and 0.0 <= pair["p"] <= 1.0
    # the verdict is Welch's test at the documented level, read from the same p
    from sdfrecon.records.replicates import ALPHA
    assert pair["beyond_noise"] is (pair["p"] < ALPHA), pair
    md = (sweep / "report.md").read_text()
    assert "## Over seeds" in md and " ± " in md and "seed noise" in md


@pytest.mark.ray
def test_two_job_sweep_through_the_ray_launcher_on_a_local_instance(tmp_path):
    pytest.importorskip("ray")
    proc = run_sweep(tmp_path, "+sweep=density", "model/density=volsdf,neus", "hydra/launcher=ray_local",
                     "hydra.launcher.ray.init.num_cpus=2", *TINY)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Ray Launcher is launching 2 jobs" in proc.stderr + proc.stdout
    sweep = only_sweep(tmp_path, "density")
    recs = [json.loads((sweep / str(i) / "run.json").read_text()) for i in (0, 1)]
    assert [r["status"] for r in recs] == ["completed", "completed"]
    assert [r["config"]["model"]["density"]["name"] for r in recs] == ["volsdf", "neus"]
    report = json.loads((sweep / "report.json").read_text())
    assert report["counts"] == {"completed": 2} and report["swept"][0] == "model.density.name"


# -- jobs lost with their node (sdfrecon/launch/ray_launcher.py; the real cluster is tests/launch/test_cluster.py) --

def test_a_retried_job_keeps_its_earlier_attempt_and_drops_its_metrics(tmp_path):
    from sdfrecon.launch.sweep import previous_attempts
    from sdfrecon.records.runs import RunRecord

    assert previous_attempts(tmp_path) == []  # a first attempt
    rec = RunRecord.create(tmp_path, task="fit_images", runs_root=tmp_path.parent)
    rec.log_metrics(step=10, kind="train")
    rec.log_metrics(step=20, kind="train")
    attempts = previous_attempts(tmp_path)
    assert [(a["status"], a["pid"], a["last_step"]) for a in attempts] == [("running", os.getpid(), 20)]
    assert not (tmp_path / "metrics.jsonl").exists()  # the retry logs from step 0 again
    rec2 = RunRecord.create(tmp_path, task="fit_images", runs_root=tmp_path.parent)
    rec2.data["attempts"] = attempts
    rec2.save()
    assert len(previous_attempts(tmp_path)) == 2  # a second loss adds to the list
    (tmp_path / "run.json").write_text('{"status": "runn')  # torn by its writer's death
    assert previous_attempts(tmp_path)[-1]["status"] == "unreadable"


def test_a_lost_job_is_recorded_failed_unless_its_record_already_ended(tmp_path):
    from sdfrecon.launch.sweep import mark_lost
    from sdfrecon.records.runs import RunRecord, read_record

    kw = {"runs_root": str(tmp_path), "overrides": ["model/density=neus"], "sweep": {"name": "s", "job": 1}}
    running = tmp_path / "1"
    RunRecord.create(running, task="fit_images", runs_root=tmp_path).update_summary(psnr=12.0)
    assert mark_lost(running, "Ray lost the job: NodeDiedError: gone (max_retries=0)", **kw) == (True, "failed")
    rec = read_record(running)
    assert rec["status"] == "failed" and rec["error"]["type"] == "NodeLost"
    assert "NodeDiedError" in rec["error"]["message"]
    assert rec["summary"] == {"psnr": 12.0} and rec["ended_at"] and rec["wall_time_s"] >= 0
    never = tmp_path / "2"  # lost before it wrote a record: one is made, naming no host
    assert mark_lost(never, "Ray lost the job: x", **kw) == (True, "failed")
    assert read_record(never)["host"] is None and read_record(never)["overrides"] == ["model/density=neus"]
    done = tmp_path / "3"
    RunRecord.create(done, task="fit_images", runs_root=tmp_path).finish("completed")
    assert mark_lost(done, "Ray lost the job: x", **kw) == (False, "completed")
    assert read_record(done)["error"] is None


def test_a_lost_job_is_named_by_what_sets_it_apart():
    pytest.importorskip("ray")
    from sdfrecon.launch.ray_launcher import job_label, loss_reason

    batch = [["+sweep=density", "model/density=volsdf", "hydra.x=1"], ["+sweep=density", "model/density=neus"]]
    assert job_label(batch[1], batch) == "model/density=neus"
    assert job_label(["a=1"], [["a=1"]]) == "a=1"
    err = RuntimeError("Task failed because the node is dead. Node IP: 10.0.0.2, node ID: ab12.\n"
                       "This can happen if the node was preempted. " + "Advice. " * 80)
    line = loss_reason(err, 1)
    assert line.startswith("RuntimeError: Task failed because the node is dead. Node IP: 10.0.0.2")
    assert line.endswith("(max_retries=1)") and "\n" not in line and len(line) < 300


@pytest.mark.parametrize("value", ["0", "-2", "three", "1.5"])
def test_bad_seeds_are_one_error_line_and_nothing_runs(tmp_path, value):
    proc = run_sweep(tmp_path, "+sweep=views", f"seeds={value}", timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines()[0] == \
        f"error: invalid configuration: seeds: must be an integer ≥ 1 (runs per configuration), got {value!r}"
    assert "Traceback" not in proc.stderr and not (tmp_path / "sweeps").exists()
