"""Training utilities (sdfrecon/train.py): schedules, NaN guard, atomic checkpoints."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.errors import ConfigError
from sdfrecon.train import (NanGuard, TrainingError, load_checkpoint, make_optimizer, make_scheduler,
                            save_checkpoint)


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
