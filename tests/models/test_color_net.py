"""Colour network (sdfrecon/models/color_net.py): the reference architecture and optional inputs."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.color_net import ColorNet
from sdfrecon.models.sdf_net import SDFNet


def test_reference_architecture():
    """Embedding 3→39, Linear 39→128 + ReLU, four Linear 128→128 + ReLU, Linear 128→3 + Sigmoid."""
    net = ColorNet()
    assert net.embedding.out_dim == 39
    assert [(l.in_features, l.out_features) for l in net.layers] == [(39, 128)] + [(128, 128)] * 4
    assert (net.head.in_features, net.head.out_features) == (128, 3)
    assert isinstance(net.act, nn.ReLU)
    x = torch.randn(50, 3) * 3
    rgb = net(x)
    assert rgb.shape == (50, 3) and rgb.dtype == torch.float32
    assert torch.all((rgb > 0) & (rgb < 1))
    # the output is exactly a sigmoid of the last linear layer
    h = net.embedding(x)
    for lin in net.layers:
        h = torch.relu(lin(h))
    assert torch.allclose(rgb, torch.sigmoid(net.head(h)))


def test_optional_inputs_widen_the_first_layer():
    net = ColorNet(n_features=8, use_normals=True, use_view_dirs=True, view_frequencies=4)
    assert net.in_dim == 39 + 8 + 3 + 27
    assert net.layers[0].in_features == net.in_dim
    x, n, v, f = torch.randn(6, 3), torch.randn(6, 3), torch.randn(6, 3), torch.randn(6, 8)
    rgb = net(x, normals=n, view_dirs=v, features=f)
    assert rgb.shape == (6, 3)
    # every input matters
    assert not torch.allclose(rgb, net(x, normals=n, view_dirs=-v, features=f))
    assert not torch.allclose(rgb, net(x, normals=-n, view_dirs=v, features=f))
    assert not torch.allclose(rgb, net(x, normals=n, view_dirs=v, features=f + 1))


def test_unused_inputs_are_ignored():
    net = ColorNet(hidden=16, n_layers=2)
    x = torch.randn(4, 3)
    assert torch.equal(net(x), net(x, normals=torch.randn(4, 3), view_dirs=torch.randn(4, 3)))


@pytest.mark.parametrize("kw,call,match", [
    ({"use_normals": True}, {}, "normals"),
    ({"use_view_dirs": True}, {}, "view directions"),
    ({"n_features": 4}, {}, "features"),
    ({"n_features": 4}, {"features": torch.zeros(3, 5)}, "features"),
])
def test_missing_inputs_are_an_error(kw, call, match):
    with pytest.raises(ValueError, match=match):
        ColorNet(hidden=8, n_layers=1, **kw)(torch.zeros(3, 3), **call)


def test_gradients_reach_the_sdf_features():
    """Trained jointly, the colour loss flows back into the SDF network's feature head."""
    sdf = SDFNet(n_frequencies=2, hidden=16, n_layers=2, n_features=4)
    col = ColorNet(n_frequencies=2, hidden=16, n_layers=2, n_features=4)
    x = torch.randn(10, 3)
    _, feat = sdf.forward_with_features(x)
    col(x, features=feat).sum().backward()
    assert sdf.head.weight.grad is not None and sdf.head.weight.grad[1:].abs().sum() > 0
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in col.parameters())


def test_from_config():
    net = ColorNet.from_config({"name": "assignment", "n_frequencies": 6, "hidden": 128, "n_layers": 5})
    assert net.in_dim == 39
    net = ColorNet.from_config({"use_normals": True, "n_features": 2}, n_features=16)
    assert net.n_features == 16 and net.in_dim == 39 + 16 + 3


@pytest.mark.parametrize("cfg,field", [
    ({"colour": 1}, "model.color"),
    ({"hidden": 0}, "model.color.hidden"),
    ({"n_layers": 2.5}, "model.color.n_layers"),
    ({"n_features": -1}, "model.color.n_features"),
    ({"use_normals": "yes"}, "model.color.use_normals"),
    ({"n_frequencies": -1}, "n_frequencies"),
])
def test_bad_config(cfg, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        ColorNet.from_config(cfg)


def test_triplane_reads_each_plane_at_the_points_projections():
    """Plane xy at (x, y), xz at (x, z), yz at (y, z), bilinear between vertices, borders beyond."""
    torch.manual_seed(0)
    R, C = 9, 2
    net = ColorNet(n_frequencies=0, hidden=8, n_layers=1, plane_resolution=R, plane_channels=C)
    assert net.in_dim == 3 + 3 * C and net.planes.shape == (3, C, R, R)
    with torch.no_grad():
        net.planes.copy_(torch.randn_like(net.planes))
    P = net.planes.detach()
    i, j, k = 2, 5, 7  # a vertex: exact values
    x = (torch.tensor([[i, j, k]], dtype=torch.float64) / (R - 1) * 2 - 1).float()
    f = net.plane_features(x).reshape(3, C)
    torch.testing.assert_close(f[0], P[0, :, j, i])
    torch.testing.assert_close(f[1], P[1, :, k, i])
    torch.testing.assert_close(f[2], P[2, :, k, j])
    # halfway between two vertices along x: the mean of theirs on the two planes that see x
    xm = x.clone()
    xm[0, 0] += 1.0 / (R - 1)
    fm = net.plane_features(xm).reshape(3, C)
    torch.testing.assert_close(fm[0], 0.5 * (P[0, :, j, i] + P[0, :, j, i + 1]))
    torch.testing.assert_close(fm[2], f[2])  # yz does not see x
    # beyond the box: the border vertex
    far = torch.tensor([[5.0, -5.0, 0.0]])
    torch.testing.assert_close(net.plane_features(far).reshape(3, C)[0], P[0, :, 0, R - 1])


def test_triplane_learns_at_the_grid_rate_and_gets_gradients():
    from sdfrecon.models.sdf import param_groups

    net = ColorNet(n_frequencies=0, hidden=8, n_layers=1, plane_resolution=16, plane_channels=2)
    groups = param_groups(net, 1e-3, 10.0)
    assert [len(g["params"]) for g in groups][1] == 1 and groups[1]["params"][0] is net.planes
    assert groups[1]["lr"] == pytest.approx(1e-2)
    x = torch.rand(64, 3) * 2 - 1
    net(x).sum().backward()
    assert net.planes.grad is not None and net.planes.grad.abs().sum() > 0
    # only the vertices around the points' projections receive gradient
    assert (net.planes.grad != 0).float().mean() < 0.9
    assert ColorNet(hidden=8, n_layers=1).grid_parameters() == []


@pytest.mark.parametrize("kw,key", [({"plane_resolution": 1}, "plane_resolution"),
                                    ({"plane_resolution": -2}, "plane_resolution"),
                                    ({"plane_resolution": 8, "plane_channels": 0}, "plane_channels"),
                                    ({"plane_resolution": 8, "plane_init_std": -1.0}, "plane_init_std")])
def test_triplane_settings_are_checked(kw, key):
    with pytest.raises(ConfigError, match=f"model.color.{key}"):
        ColorNet(**kw)


def _sh_net(**kw) -> ColorNet:
    return ColorNet(n_frequencies=0, hidden=16, n_layers=2, n_features=4, use_view_dirs=True,
                    view_encoding="sh", **kw)


def test_sh_view_encoding_is_a_low_order_expansion_of_the_direction():
    """The MLP does not see the direction; the head writes a base logit and degree 1 … L coefficients a
    channel, and the colour is sigmoid(base + Σ c·Y(d)); it starts view-independent."""
    from sdfrecon.models.spherical_harmonics import sh_basis

    torch.manual_seed(0)
    net = _sh_net(sh_degree=2)
    assert net.in_dim == 3 + 4  # no view inputs
    assert net.head.out_features == 3 * 9
    x, f = torch.randn(7, 3), torch.randn(7, 4)
    d = torch.nn.functional.normalize(torch.randn(7, 3), dim=-1)
    torch.testing.assert_close(net(x, view_dirs=d, features=f), net(x, view_dirs=-d, features=f))
    with torch.no_grad():
        net.head.weight.normal_()
        net.head.bias.normal_()
    rgb = net(x, view_dirs=d, features=f)
    assert not torch.allclose(rgb, net(x, view_dirs=-d, features=f))
    h = torch.cat([x, f], -1)
    for lin in net.layers:
        h = torch.relu(lin(h))
    out = net.head(h)
    expect = torch.sigmoid(out[:, :3] + (out[:, 3:].reshape(7, 3, 8) * sh_basis(d, 2)[:, None, 1:]).sum(-1))
    torch.testing.assert_close(rgb, expect)
    with pytest.raises(ValueError, match="view directions"):
        net(x, features=f)


def test_sh_view_encoding_fits_a_smooth_view_dependence_but_not_a_sharp_one():
    """At one point, degree 1 fits a colour linear in the direction, and cannot follow one that flips
    across ten bands of the sphere (the parallax a painted wrong surface would need)."""
    torch.manual_seed(0)
    d = torch.nn.functional.normalize(torch.randn(512, 3), dim=-1)
    x, f = torch.zeros(512, 3), torch.zeros(512, 4)
    smooth = torch.sigmoid(2 * d[:, :1]).expand(-1, 3)
    sharp = (torch.sin(10 * d[:, :1]) > 0).float().expand(-1, 3)

    def fit(target: torch.Tensor) -> float:
        net = _sh_net(sh_degree=1)
        opt = torch.optim.Adam(net.parameters(), lr=2e-2)
        for _ in range(300):
            opt.zero_grad()
            loss = (net(x, view_dirs=d, features=f) - target).abs().mean()
            loss.backward()
            opt.step()
        return float(loss.detach())

    assert fit(smooth) < 0.02
    assert fit(sharp) > 0.3


@pytest.mark.parametrize("kw,key", [({"view_encoding": "fourier"}, "view_encoding"),
                                    ({"view_encoding": "sh", "sh_degree": 0}, "sh_degree"),
                                    ({"view_encoding": "sh", "sh_degree": 4}, "sh_degree"),
                                    ({"view_init": "ones"}, "view_init"),
                                    ({"view_init": 0}, "view_init")])
def test_view_settings_are_checked(kw, key):
    with pytest.raises(ConfigError, match=f"model.color.{key}"):
        ColorNet(use_view_dirs=True, **kw)


@pytest.mark.parametrize("encoding", ["harmonic", "sh"])
def test_the_view_weight_is_saved_and_old_weights_load_with_the_full_view_dependence(encoding):
    net = ColorNet(hidden=8, n_layers=1, use_view_dirs=True, view_encoding=encoding)
    net.set_view_weight(0.25)
    state = net.state_dict()
    assert float(state["view_weight"]) == 0.25
    other = ColorNet(hidden=8, n_layers=1, use_view_dirs=True, view_encoding=encoding)
    other.load_state_dict(state)
    assert float(other.view_weight) == 0.25
    del state["view_weight"]  # weights saved before the key existed
    other.load_state_dict(state)
    assert float(other.view_weight) == 1.0
    assert "view_weight" not in ColorNet(hidden=8, n_layers=1).state_dict()


def test_zero_view_init_starts_view_independent_and_learns_the_direction():
    """``view_init=zero``: the first layer's columns on the embedded direction start at 0 (the rest
    as PyTorch starts them), so every view gives one colour at step 0 at any view weight; the
    columns get the gradient (scaled by the view weight) and a fit then grows a view dependence."""
    torch.manual_seed(0)
    kw = dict(n_frequencies=0, hidden=16, n_layers=2, n_features=4, use_view_dirs=True, view_frequencies=2)
    net = ColorNet(view_init="zero", **kw)
    k = net.view_embedding.out_dim
    w0 = net.layers[0].weight
    assert torch.all(w0[:, -k:] == 0) and torch.all(w0[:, :-k] != 0)
    x, f = torch.randn(32, 3), torch.randn(32, 4)
    d = torch.nn.functional.normalize(torch.randn(32, 3), dim=-1)
    assert torch.equal(net(x, view_dirs=d, features=f), net(x, view_dirs=-d, features=f))
    # the random start (PyTorch's default) is view-dependent from the first step
    rand = ColorNet(**kw)
    assert not torch.allclose(rand(x, view_dirs=d, features=f), rand(x, view_dirs=-d, features=f))
    # a target that depends on the view alone: the direction's columns learn it
    target = torch.sigmoid(3 * d[:, :1]).expand(-1, 3)
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    net.set_view_weight(0.5)
    for _ in range(300):
        opt.zero_grad()
        loss = (net(x, view_dirs=d, features=f) - target).abs().mean()
        loss.backward()
        opt.step()
    assert net.layers[0].weight[:, -k:].abs().max() > 0.05
    assert loss.item() < 0.05
    # the setting reaches the net from a config node
    cfg_net = ColorNet.from_config({"use_view_dirs": True, "view_init": "zero"})
    assert torch.all(cfg_net.layers[0].weight[:, -cfg_net.view_embedding.out_dim:] == 0)
