"""Training utilities (sdfrecon/training/: optim.py, loop.py, checkpoint.py): schedules, NaN guard,
atomic checkpoints."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.training.checkpoint import load_checkpoint, save_checkpoint
from sdfrecon.training.loop import NanGuard, TrainingError
from sdfrecon.training.optim import make_optimizer, make_scheduler, ramp, schedule_step


def _opt():
    return make_optimizer([torch.nn.Parameter(torch.zeros(1))], {"lr": 1.0})


@pytest.mark.parametrize("cfg,at,want", [
    ({"schedule": "constant"}, 50, 1.0),
    ({"schedule": "cosine", "min_lr_factor": 0.1}, 100, 0.1),
    ({"schedule": "cosine", "min_lr_factor": 0.0}, 50, 0.5),
    ({"schedule": "step", "gamma": 0.5, "step_size": 10}, 25, 0.25),
    ({"schedule": "exponential", "gamma": 0.01}, 50, 0.1),
    ({"schedule": "constant", "warmup_steps": 10}, 4, 0.5),
])
def test_schedules_really_step(cfg, at, want):
    opt = _opt()
    sched = make_scheduler(opt, cfg, total_steps=100)
    for _ in range(at):
        opt.step()
        sched.step()
    assert opt.param_groups[0]["lr"] == pytest.approx(want, rel=1e-6)


def test_schedule_step_follows_the_budget_or_the_steps():
    # steps: the step itself, budget or not; budget: the time's share of the schedule when it is ahead
    assert schedule_step(100, 1000, 50.0, 100.0, "steps") == 100.0
    assert schedule_step(100, 1000, 50.0, 100.0, "budget") == 500.0
    assert schedule_step(700, 1000, 50.0, 100.0, "budget") == 700.0   # steps ahead of time (a fast machine)
    assert schedule_step(100, 1000, 500.0, 100.0, "budget") == 1000.0  # past the budget: the tail, no further
    assert schedule_step(100, 1000, 50.0, None, "budget") == 100.0     # no budget: steps


def test_a_clock_moves_the_schedule_and_the_warmup_counts_steps():
    # a time budget half spent at step 10 of 100: a cosine to 0 stands at its middle, 0.5
    seconds = {"t": 0.0}
    opt = _opt()
    sched = make_scheduler(opt, {"schedule": "cosine", "min_lr_factor": 0.0, "warmup_steps": 20}, total_steps=100,
                           clock=lambda count: schedule_step(count, 100, seconds["t"], 10.0, "budget"))
    for k in range(10):
        seconds["t"] = 0.5 * (k + 1)
        opt.step()
        sched.step()
    # warm-up at 11/20 of its way (it counts steps), the cosine at its middle (the clock's step 50)
    assert opt.param_groups[0]["lr"] == pytest.approx(11 / 20 * 0.5, rel=1e-6)


def test_ramp_holds_then_falls_linearly_then_holds():
    assert ramp(50, 100, 200) == 1.0 and ramp(150, 100, 200) == 0.5 and ramp(300, 100, 200) == 0.0
    assert ramp(150, 100, 200, 0.1) == pytest.approx(0.55) and ramp(250, 100, 200, 0.1) == 0.1


def test_bad_schedule_and_lr():
    with pytest.raises(ConfigError, match="train.schedule"):
        make_scheduler(_opt(), {"schedule": "zigzag"}, 10)
    with pytest.raises(ConfigError, match="train.lr"):
        make_optimizer([torch.nn.Parameter(torch.zeros(1))], {"lr": -1})


def test_nan_guard_skips_then_aborts():
    model = torch.nn.Linear(2, 1)
    guard = NanGuard(max_bad_steps=2)
    assert guard.check(torch.tensor(1.0), model, 0)
    assert not guard.check(torch.tensor(float("nan")), model, 1)
    model.weight.grad = torch.full_like(model.weight, float("inf"))
    assert not guard.check(torch.tensor(1.0), model, 2)
    assert guard.count == 2
    with pytest.raises(TrainingError, match="max_nan_steps=2"):
        guard.check(torch.tensor(float("inf")), model, 3)


def test_nan_guard_says_so_on_stderr(capsys):
    """Skipped steps are reported, not silent: the 1st, 2nd, 4th, 8th ... bad step print a warning."""
    model = torch.nn.Linear(2, 1)
    guard = NanGuard(max_bad_steps=100)
    for step in range(9):
        guard.check(torch.tensor(float("nan")), model, step)
    lines = capsys.readouterr().err.strip().splitlines()
    assert [l.split(":")[1].strip() for l in lines] == ["step 0", "step 1", "step 3", "step 7"]
    assert all("NaN or Inf" in l and "train.lr" in l for l in lines)


def test_checkpoint_round_trip(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_checkpoint(path, step=3, w=torch.arange(4))
    st = load_checkpoint(path)
    assert st["step"] == 3 and torch.equal(st["w"], torch.arange(4))
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint.pt"]
    path.write_bytes(b"garbage")
    with pytest.raises(ConfigError, match="unreadable checkpoint"):
        load_checkpoint(path)
    with pytest.raises(ConfigError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")


def test_keep_checkpoint_weights_and_none(tmp_path, capsys):
    """A completed run keeps the model weights only (a fraction of the full state for Adam), or
    nothing; resuming from weights restores the model and counters, fast-forwards the schedule
    and says the continuation is not exact."""
    from hydra import compose, initialize_config_dir

    from sdfrecon.config.root import to_plain
    from sdfrecon.config.schemas import register_resolvers
    from sdfrecon.records.runs import RunRecord, read_record
    from sdfrecon.tasks.fit_points import build_fitter
    from sdfrecon.training.checkpoint import KEEP_CHECKPOINT, keep_checkpoint

    def compose_cfg(overrides):
        register_resolvers()
        conf = Path(__file__).resolve().parents[2] / "conf"
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            return compose("config", overrides=overrides)

    assert KEEP_CHECKPOINT == ("full", "weights", "none")
    cfg = compose_cfg(["task=fit_points", "task.train.steps=20", "task.train.batch_points=200",
                       "task.train.n_uniform=64", "task.train.n_near=64"])
    f = build_fitter(cfg, torch.device("cpu"))
    for _ in range(5):
        f.step()
    rec = RunRecord.create(tmp_path / "run", task="fit_points", runs_root=tmp_path, config=to_plain(cfg))
    path = rec.dir / "checkpoint.pt"
    save_checkpoint(path, **f.state())
    rec.add_artifact(path, "checkpoint")
    full = path.stat().st_size
    keep_checkpoint(f, rec, path, "weights")
    st = load_checkpoint(path)
    assert st["weights_only"] and "optimizer" not in st and path.stat().st_size < 0.5 * full
    assert [a["path"] for a in read_record(rec.dir)["artifacts"]] == ["checkpoint.pt"]
    g = build_fitter(cfg, torch.device("cpu"))
    g.load_state(st)
    assert g.step_count == 5 and g.sched.get_last_lr() == pytest.approx(f.sched.get_last_lr())
    for a, b in zip(f.model.parameters(), g.model.parameters()):
        assert torch.equal(a, b)
    assert "weights-only checkpoint" in capsys.readouterr().err
    g.step()  # and it trains on
    keep_checkpoint(f, rec, path, "none")
    assert not path.exists() and read_record(rec.dir)["artifacts"] == []
    with pytest.raises(ConfigError, match="task.train.keep_checkpoint"):
        keep_checkpoint(f, rec, path, "optimizer")
    with pytest.raises(ConfigError, match="task.train.keep_checkpoint"):
        build_fitter(compose_cfg(["task=fit_points", "task.train.keep_checkpoint=all"]), torch.device("cpu"))


def test_a_weights_checkpoint_keeps_large_grids_in_half_precision(tmp_path):
    """keep_checkpoint=weights stores the dense grids (≥ 2²⁰ elements) in float16 — half their
    bytes — and loading casts them back within float16's rounding; small tensors stay exact."""
    from sdfrecon.training.checkpoint import HALF_MIN_NUMEL, CheckpointMixin

    class Fit(CheckpointMixin):
        def __init__(self):
            self.model = torch.nn.ParameterDict({"grid": torch.nn.Parameter(torch.randn(HALF_MIN_NUMEL)),
                                                 "mlp": torch.nn.Parameter(torch.randn(64, 64))})
            self.opt = torch.optim.Adam(self.model.parameters())
            self.sched = torch.optim.lr_scheduler.LambdaLR(self.opt, lambda s: 1.0)
            self.guard, self.model_cfg = NanGuard(), {"name": "toy"}
            self.step_count, self.train_seconds, self.pretrained = 3, 1.5, False

        def module(self):
            return self.model

    f, g = Fit(), Fit()
    st = f.weights_state()
    assert st["model"]["grid"].dtype == torch.float16 and st["model"]["mlp"].dtype == torch.float32
    save_checkpoint(tmp_path / "w.pt", **st)
    assert (tmp_path / "w.pt").stat().st_size < 0.55 * 4 * HALF_MIN_NUMEL
    g.load_state(load_checkpoint(tmp_path / "w.pt"))
    assert g.model["grid"].dtype == torch.float32 and torch.equal(g.model["mlp"], f.model["mlp"])
    torch.testing.assert_close(g.model["grid"], f.model["grid"], rtol=2 ** -11, atol=1e-7)
    assert f.state()["model"]["grid"].dtype == torch.float32  # a full checkpoint stays exact
