"""Backgrounds (sdfrecon/models/background.py): the learned directional one starts at its colour,
is a function of the direction only, and is picked by ``auto`` exactly when a dataset has no masks."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.background import DirectionalBackground, background_kind


def test_starts_at_its_colour_and_depends_on_direction_only():
    bg = DirectionalBackground(init_color=(1.0, 1.0, 1.0))
    d = torch.nn.functional.normalize(torch.randn(100, 3), dim=-1)
    out = bg(d)
    assert out.shape == (100, 3) and (out > 0.9).all() and (out < 1.0).all()
    assert torch.equal(bg(d[:10]), out[:10])


def test_fits_an_environment():
    from sdfrecon.data.environment import sky

    torch.manual_seed(0)
    bg = DirectionalBackground()
    opt = torch.optim.Adam(bg.parameters(), lr=1e-2)
    for _ in range(300):
        d = torch.nn.functional.normalize(torch.randn(512, 3), dim=-1)
        loss = ((bg(d) - sky(d)) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    d = torch.nn.functional.normalize(torch.randn(2000, 3), dim=-1)
    assert ((bg(d) - sky(d)) ** 2).mean().sqrt() < 0.03


def test_kind_and_config_errors():
    assert background_kind({}, has_masks=True) == "constant"
    assert background_kind({"kind": "auto"}, has_masks=False) == "directional"
    assert background_kind({"kind": "constant"}, has_masks=False) == "constant"
    with pytest.raises(ConfigError, match="model.background.kind"):
        background_kind({"kind": "nerf++"}, True)
    with pytest.raises(ConfigError, match="model.background.hidden"):
        DirectionalBackground.from_config({"hidden": 0})
