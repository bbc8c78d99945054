"""SDF network (sdfrecon/models/sdf_net.py): the reference architecture, geometric init, gradients."""
from __future__ import annotations

import pytest
import torch
from torch import nn

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.sdf_net import SDFNet


def test_assignment_architecture():
    """Linear 39→128 + ReLU, four Linear 128→128 + ReLU, Linear 128→1 (linear head)."""
    net = SDFNet.from_config({"name": "assignment", "n_frequencies": 6, "hidden": 128, "n_layers": 5,
                              "activation": "relu", "init": "default", "skips": []})
    shapes = [(l.in_features, l.out_features) for l in net.layers]
    assert shapes == [(39, 128)] + [(128, 128)] * 4
    assert (net.head.in_features, net.head.out_features) == (128, 1)
    assert isinstance(net.act, nn.ReLU)
    out = net(torch.randn(10, 3))
    assert out.shape == (10,)


@pytest.mark.parametrize("n_freq,skips", [(0, []), (6, []), (4, [2])])
def test_geometric_init_is_a_sphere_sdf(n_freq, skips):
    """Geometric initialisation starts as a sphere-like SDF: f ≈ a·|x| + b with a ≈ 1, b ≈ −r
    (exact only for infinite width), negative inside and positive outside."""
    torch.manual_seed(0)
    net = SDFNet(n_frequencies=n_freq, activation="softplus", init="geometric", init_radius=0.5, skips=skips)
    x = torch.rand(2000, 3) * 1.6 - 0.8
    with torch.no_grad():
        f = net(x)
        n = x.norm(dim=-1)
        a, b = torch.linalg.lstsq(torch.stack([n, torch.ones_like(n)], 1), f[:, None]).solution.flatten()
        assert 0.5 < float(a) < 1.5 and abs(float(b) + 0.5) < 0.2
        assert float(net(torch.zeros(1, 3))) < 0 < float(net(torch.full((1, 3), 0.9)))
        resid = f - (a * n + b)
        assert float(resid.abs().mean()) < 0.2  # width-128 fluctuations are ~10%


def test_gradient_matches_finite_differences():
    net = SDFNet(n_frequencies=2, hidden=16, n_layers=3, activation="softplus", init="geometric").double()
    net.embedding.freqs = net.embedding.freqs.double()
    x = torch.randn(3, 3, dtype=torch.float64, requires_grad=True) * 0.5
    assert torch.autograd.gradcheck(lambda t: net(t), (x,), eps=1e-6, atol=1e-5)
    d, g = net.sdf_and_gradient(x.detach())
    (g_ref,) = torch.autograd.grad(net(x).sum(), x)
    assert torch.allclose(g, g_ref)


def test_features_head():
    net = SDFNet(n_features=8)
    d, f = net.forward_with_features(torch.randn(5, 3))
    assert d.shape == (5,) and f.shape == (5, 8)


@pytest.mark.parametrize("cfg,field", [({"colour": 1}, "model.sdf"), ({"activation": "tanh"}, "activation"),
                                       ({"init": "xavier"}, "init"), ({"skips": [9]}, "skips")])
def test_bad_config(cfg, field):
    with pytest.raises(ConfigError, match=field):
        SDFNet.from_config(cfg)
