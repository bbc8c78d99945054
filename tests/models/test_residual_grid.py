"""The residual grid on the SDF MLP (sdfrecon/models/residual_grid.py, model.sdf.residual_resolution)."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.residual_grid import ResidualGrid
from sdfrecon.models.sdf import param_groups
from sdfrecon.models.sdf_net import SDFNet

GEOMETRIC = {"name": "geometric", "n_frequencies": 0, "hidden": 32, "n_layers": 2, "activation": "softplus",
             "init": "geometric"}


def test_the_start_is_the_mlps():
    torch.manual_seed(0)
    plain = SDFNet.from_config(GEOMETRIC)
    torch.manual_seed(0)
    hybrid = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 16})
    x = torch.rand(500, 3) * 2 - 1
    with torch.no_grad():
        assert torch.equal(plain(x), hybrid(x))
    assert plain.residual is None and hybrid.residual.values.shape == (1, 1, 16, 16, 16)


def test_an_offset_is_read_trilinearly_and_moves_the_field_within_one_cell():
    g = ResidualGrid(5)  # vertices at -1, -0.5, 0, 0.5, 1 on each axis
    with torch.no_grad():
        g.values[0, 0, 2, 2, 3] = 1.0  # [z, y, x]: the vertex (x, y, z) = (0.5, 0, 0)
    x = torch.tensor([[0.5, 0.0, 0.0], [0.25, 0.0, 0.0], [0.5, 0.25, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.0],
                      [1.0, 0.0, 0.0]])
    with torch.no_grad():
        assert torch.allclose(g(x), torch.tensor([1.0, 0.5, 0.5, 0.0, 0.0, 0.0]))
    # x beyond the box reads the border's offsets
    assert float(g(torch.tensor([[0.5, 0.0, 3.0]])).detach()) == 0.0
    assert g.cell_size() == 0.5


def test_an_eikonal_loss_reaches_the_offsets():
    """The fit's eikonal and normal terms differentiate ∇f in the parameters: a double backward
    through the trilinear lookup."""
    torch.manual_seed(0)
    net = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 8})
    with torch.no_grad():
        net.residual.values.normal_(0.0, 0.1)
    _, g = net.sdf_and_gradient(torch.rand(256, 3) * 2 - 1)
    ((g.norm(dim=-1) - 1) ** 2).mean().backward()
    assert net.residual.values.grad is not None and float(net.residual.values.grad.abs().sum()) > 0


def test_the_grid_bends_the_zero_level_where_the_mlp_is_slow_to():
    """A notch 0.06 deep and one cell wide in a plane's SDF: 200 steps of the MLP alone leave
    most of it, the MLP with a 33³ grid of offsets (learning 10× faster) takes it."""
    torch.manual_seed(0)
    x = torch.rand(4096, 3) * 2 - 1
    notch = 0.06 * torch.clamp(1 - (x[:, :2].norm(dim=-1) / 0.0625), min=0)
    target = x[:, 2] - notch

    def fit(cfg: dict) -> float:
        torch.manual_seed(1)
        net = SDFNet.from_config(cfg)
        opt = torch.optim.Adam(param_groups(net, 1e-3, 10.0))
        for _ in range(200):
            loss = (net(x) - target).abs().mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            return float(net(torch.zeros(1, 3)))  # the target there: -0.06

    alone, hybrid = fit(GEOMETRIC), fit(GEOMETRIC | {"residual_resolution": 33})
    assert hybrid < -0.04 < alone


def test_the_optimiser_gives_the_offsets_their_own_rate():
    net = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 4})
    groups = param_groups(net, 1e-3, 10.0)
    assert [g["lr"] for g in groups] == [1e-3, 1e-2]
    assert groups[1]["params"] == [net.residual.values]
    assert len(param_groups(SDFNet.from_config(GEOMETRIC), 1e-3, 10.0)) == 1


def test_a_checkpoint_carries_the_offsets():
    a = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 6})
    with torch.no_grad():
        a.residual.values.normal_()
    b = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 6})
    b.load_state_dict(a.state_dict())
    x = torch.rand(50, 3) * 2 - 1
    with torch.no_grad():
        assert torch.equal(a(x), b(x))


@pytest.mark.parametrize("value", [1, -2, 2.5, True])
def test_bad_resolutions_name_the_key(value):
    with pytest.raises(ConfigError, match="model.sdf.residual_resolution"):
        SDFNet.from_config(GEOMETRIC | {"residual_resolution": value})


def test_a_bad_rate_names_the_key():
    with pytest.raises(ConfigError, match="model.sdf.lr_factor"):
        SDFNet.from_config(GEOMETRIC | {"lr_factor": 0})


def test_roughness_is_zero_for_a_constant_offset_and_counts_a_lump_over_the_moving_vertices():
    g = ResidualGrid(9)  # cells of 0.25
    with torch.no_grad():
        g.values.fill_(0.3)
    assert float(g.roughness()) == 0.0
    with torch.no_grad():
        g.values.zero_()
        g.values[0, 0, 4, 4, 4] = 0.25  # one vertex one cell high: 6 edges of gradient 1 each
    assert float(g.roughness()) == pytest.approx(6.0 / 9 ** 3)
    g.set_support(torch.zeros(1, 3), cells=1)  # only the 27 vertices around the centre move
    assert g.support_share() == pytest.approx(27 / 9 ** 3)
    assert float(g.roughness()) == pytest.approx(6.0 / 27)
    with torch.no_grad():
        g.values[0, 0, 0, 0, 0] = 5.0  # a vertex that may not move neither counts nor shifts the field
    assert float(g.roughness()) == pytest.approx(6.0 / 27)
    assert float(g(torch.full((1, 3), -1.0)).detach()) == 0.0


def test_a_grid_switched_off_reads_zero_and_a_checkpoint_keeps_it_off():
    a = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 6})
    with torch.no_grad():
        a.residual.values.normal_()
    a.residual.switch_off()
    x = torch.rand(40, 3) * 2 - 1
    plain = SDFNet.from_config(GEOMETRIC)
    plain.load_state_dict({k: v for k, v in a.state_dict().items() if not k.startswith("residual.")})
    with torch.no_grad():
        assert torch.equal(a(x), plain(x))
    # off, it is empty: a checkpoint carries no offsets, and loads into a network built from the config
    assert a.residual.values.numel() == 0 and sum(v.numel() for k, v in a.state_dict().items() if "residual" in k) == 1
    b = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 6})
    b.load_state_dict(a.state_dict())
    assert not b.residual.is_on
    with torch.no_grad():
        assert torch.equal(b(x), plain(x))
    with pytest.raises(RuntimeError, match="stays off"):
        b.residual.set_support(torch.zeros(1, 3), cells=0)
    c = SDFNet.from_config(GEOMETRIC | {"residual_resolution": 6})
    c.residual.set_support(torch.zeros(1, 3), cells=0)
    assert c.residual.is_on and c.residual.support_share() == pytest.approx(1 / 6 ** 3)
