"""The dense-grid SDF (sdfrecon/models/grid_sdf.py)."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.field import SurfaceField
from sdfrecon.models.grid_sdf import GridSDF


def test_starts_as_the_sphere_sdf_with_features():
    torch.manual_seed(0)
    net = GridSDF(resolutions=(8, 16), channels=2, hidden=16, n_layers=2, init_radius=0.4, n_features=5)
    x = torch.rand(500, 3) * 2 - 1
    d, f = net.forward_with_features(x)
    assert torch.allclose(d, x.norm(dim=-1) - 0.4, atol=1e-5)
    assert f.shape == (500, 5) and f.std() > 0  # features are not all zero: they feed the colour net
    d0, g = net.sdf_and_gradient(torch.zeros(1, 3))
    assert torch.isfinite(g).all()  # the sphere term is smooth at the origin


def test_twice_differentiable_and_every_parameter_learns():
    torch.manual_seed(0)
    net = GridSDF(resolutions=(8, 16), channels=2, hidden=16, n_layers=1, n_features=2)
    with torch.no_grad():
        net.head.weight.normal_(0, 0.1)
    x = torch.rand(256, 3) * 2 - 1
    d, g = net.sdf_and_gradient(x)
    loss = ((g.norm(dim=-1) - 1) ** 2).mean() + d.abs().mean()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_points_outside_the_box_read_the_border():
    net = GridSDF(resolutions=(4,), channels=1, hidden=4, n_layers=1)
    with torch.no_grad():
        net.head.weight.normal_()
    x = torch.tensor([[3.0, 0.0, 0.0], [-5.0, 2.0, 9.0]])
    d = net(x)
    assert torch.isfinite(d).all()


def test_config_and_field_param_groups():
    cfg = {"name": "grid", "resolutions": [8, 16], "level_steps": [0, 0], "channels": 2, "hidden": 8, "n_layers": 1,
           "lr_factor": 10.0}
    net = GridSDF.from_config(cfg, n_features=3)
    assert net.resolutions == [8, 16] and net.n_features == 3
    with pytest.raises(ConfigError, match="model.sdf"):
        GridSDF.from_config({**cfg, "bogus": 1})
    with pytest.raises(ConfigError, match="model.sdf.resolutions"):
        GridSDF(resolutions=())
    with pytest.raises(ConfigError, match="model.sdf.channels"):
        GridSDF(channels=0)
    model = {"sdf": cfg, "color": {"n_frequencies": 0, "hidden": 8, "n_layers": 1, "n_features": 3,
                                   "use_view_dirs": True}, "density": {"name": "volsdf", "beta": 0.1}}
    field = SurfaceField.from_config(model, (0.0, 0.0, 0.0), 1.5)
    groups = field.param_groups(1e-3, 10.0)
    assert [g["lr"] for g in groups] == [1e-3, 1e-2]
    assert sum(p.numel() for g in groups for p in g["params"]) == sum(p.numel() for p in field.parameters())
    d, f = field.sdf(torch.zeros(4, 3))
    assert torch.allclose(d, torch.full((4,), -0.5 * 1.5))  # world units: the sphere of radius 0.5·1.5


def test_coarse_to_fine_levels_join_at_their_steps():
    torch.manual_seed(0)
    net = GridSDF(resolutions=(4, 8, 16), channels=2, hidden=8, n_layers=1, level_steps=[0, 5, 10], init_std=0.5)
    x = torch.rand(64, 3) * 2 - 1
    assert net.active_levels() == [True, False, False]
    f = net.encode(x)
    assert f[:, :2].abs().sum() > 0 and (f[:, 2:] == 0).all()  # levels not yet used read as zero
    with torch.no_grad():
        net.head.weight.normal_(0, 0.1)
    net(x).sum().backward()
    assert net.grids[0].grad is not None and net.grids[1].grad is None and net.grids[2].grad is None
    net.set_step(7)
    assert net.active_levels() == [True, True, False]
    net.set_step(10)
    assert net.active_levels() == [True, True, True] and (net.encode(x)[:, 4:] != 0).any()


def test_the_step_travels_with_the_state_dict():
    net = GridSDF(resolutions=(4, 8), channels=1, hidden=4, n_layers=1, level_steps=[0, 100])
    net.set_step(150)
    other = GridSDF(resolutions=(4, 8), channels=1, hidden=4, n_layers=1, level_steps=[0, 100])
    assert other.active_levels() == [True, False]
    other.load_state_dict(net.state_dict())
    assert other.active_levels() == [True, True]
    # a state dict from before coarse-to-fine (no step) loads as a network that used every level
    old = {k: v for k, v in net.state_dict().items() if k != "step"}
    third = GridSDF(resolutions=(4, 8), channels=1, hidden=4, n_layers=1, level_steps=[0, 100])
    third.load_state_dict(old)
    assert third.active_levels() == [True, True]


def test_level_steps_are_checked():
    with pytest.raises(ConfigError, match="model.sdf.level_steps"):
        GridSDF(resolutions=(4, 8), level_steps=[0])
    with pytest.raises(ConfigError, match="model.sdf.level_steps"):
        GridSDF(resolutions=(4, 8), level_steps=[0, -1])
    with pytest.raises(ConfigError, match="first level"):
        GridSDF(resolutions=(4, 8), level_steps=[5, 10])
    net = GridSDF.from_config({"name": "grid", "resolutions": [4, 8], "channels": 1, "hidden": 4, "n_layers": 1,
                               "level_steps": [0, 3]})
    assert net.level_steps == [0, 3]


def test_the_cell_size_is_the_finest_level_in_use():
    net = GridSDF(resolutions=(5, 9, 17), channels=1, hidden=4, n_layers=1, level_steps=[0, 10, 20])
    sizes = []
    for step in (0, 10, 20):
        net.set_step(step)
        sizes.append(net.cell_size())
    assert sizes == [0.5, 0.25, 0.125]  # 2 / (R − 1): the box [−1, 1] has R − 1 cells a side


def test_a_prior_replaces_the_sphere_and_travels_with_the_weights():
    """``set_prior``: the network starts as the prior's trilinear interpolation (exact at its
    vertices); a checkpoint carries it into a network built without one; an old state dict
    without a prior loads as the sphere."""
    torch.manual_seed(0)
    r = 9
    lin = torch.linspace(-1, 1, r)
    gx, gy, gz = torch.meshgrid(lin, lin, lin, indexing="ij")
    prior = (gx - 0.2).abs() + 0.5 * gy - 0.3 + 0.1 * gz  # not symmetric in the axes: the order matters
    net = GridSDF(resolutions=(4, 8), channels=2, hidden=8, n_layers=1, init_radius=0.4)
    old_state = {k: v for k, v in net.state_dict().items() if k != "prior"}
    net.set_prior(prior)
    assert net.has_prior
    pts = torch.stack([gx, gy, gz], -1).reshape(-1, 3)
    assert torch.allclose(net(pts), prior.reshape(-1), atol=1e-5)
    far = torch.tensor([[2.0, 0.0, 0.0]])  # beyond the box: the border value plus the way out
    assert torch.allclose(net(far), net(torch.tensor([[1.0, 0.0, 0.0]])) + 1.0, atol=1e-5)
    fresh = GridSDF(resolutions=(4, 8), channels=2, hidden=8, n_layers=1, init_radius=0.4)
    fresh.load_state_dict(net.state_dict())
    assert torch.allclose(fresh(pts), net(pts))
    net.load_state_dict(old_state)
    assert not net.has_prior and torch.allclose(net(pts), pts.norm(dim=-1) - 0.4, atol=1e-5)
    with pytest.raises(ValueError, match="R, R, R"):
        net.set_prior(torch.zeros(4, 4, 5))
