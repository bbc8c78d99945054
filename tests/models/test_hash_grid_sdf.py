"""The hash-grid SDF (sdfrecon/models/hash_grid_sdf.py)."""
from __future__ import annotations

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.field import SurfaceField
from sdfrecon.models.hash_grid_sdf import HashGridSDF


def _net(**kw) -> HashGridSDF:
    args = dict(n_levels=4, n_features_per_level=2, log2_table_size=10, base_resolution=4, max_resolution=32,
                hidden=16, n_layers=2)
    return HashGridSDF(**{**args, **kw})


def test_levels_dense_where_they_fit_hashed_beyond():
    net = _net()
    assert net.resolutions == [4, 8, 16, 32]
    assert net.hashed == [False, False, True, True]  # 4³, 8³ ≤ 2¹⁰ < 16³
    assert net.table_sizes == [64, 512, 1024, 1024]


def test_starts_as_the_sphere_sdf_with_features():
    torch.manual_seed(0)
    net = _net(init_radius=0.4, n_features=5)
    x = torch.rand(500, 3) * 2 - 1
    d, f = net.forward_with_features(x)
    assert torch.allclose(d, x.norm(dim=-1) - 0.4, atol=1e-5)
    assert f.shape == (500, 5) and f.std() > 0


def test_trilinear_interpolation_is_exact_on_a_dense_level():
    """A single dense level holding a linear function of the vertex coordinates interpolates it
    exactly anywhere in the box (trilinear weights reproduce linear functions)."""
    net = HashGridSDF(n_levels=1, n_features_per_level=1, log2_table_size=12, base_resolution=9,
                      max_resolution=9, hidden=4, n_layers=1)
    r = 9
    ii, jj, kk = torch.meshgrid(*(torch.arange(r),) * 3, indexing="ij")
    with torch.no_grad():  # f(i, j, k) = i + 2j − 3k, flat index (i·r + j)·r + k
        net.tables[0].copy_((ii + 2 * jj - 3 * kk).reshape(-1, 1).float())
    x = torch.rand(1000, 3) * 2 - 1
    p = (x + 1) * 0.5 * (r - 1)
    want = p[:, 0] + 2 * p[:, 1] - 3 * p[:, 2]
    assert torch.allclose(net.encode(x)[:, 0], want, atol=1e-4)


def test_twice_differentiable_and_every_parameter_learns():
    torch.manual_seed(0)
    net = _net(n_features=2, init_std=0.1)
    with torch.no_grad():
        net.head.weight.normal_(0, 0.1)
    x = torch.rand(256, 3) * 2 - 1
    d, g = net.sdf_and_gradient(x)
    assert torch.isfinite(g).all()
    loss = ((g.norm(dim=-1) - 1) ** 2).mean() + d.abs().mean()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_spatial_gradient_matches_finite_differences():
    torch.manual_seed(1)
    net = _net(init_std=0.5).double()
    with torch.no_grad():
        net.head.weight.normal_(0, 0.3)
    x = (torch.rand(64, 3, dtype=torch.float64) * 1.6 - 0.8)
    _, g = net.sdf_and_gradient(x, create_graph=False)
    eps = 1e-6
    fd = torch.stack([(net(x + eps * e) - net(x - eps * e)) / (2 * eps) for e in torch.eye(3, dtype=x.dtype)], -1)
    # away from cell faces the field is smooth; a few points may straddle one (kinks of ReLU / trilinear)
    close = (g - fd).abs().max(dim=-1).values < 1e-4
    assert close.float().mean() > 0.9


def test_points_outside_the_box_are_finite():
    net = _net()
    x = torch.tensor([[3.0, 0.0, 0.0], [-5.0, 2.0, 9.0], [1.0, 1.0, 1.0], [-1.0, -1.0, -1.0]])
    d, g = net.sdf_and_gradient(x)
    assert torch.isfinite(d).all() and torch.isfinite(g).all()


def test_config_errors_and_the_field():
    cfg = {"name": "hashgrid", "n_levels": 3, "n_features_per_level": 2, "log2_table_size": 8,
           "base_resolution": 4, "max_resolution": 16, "hidden": 8, "n_layers": 1, "lr_factor": 10.0}
    net = HashGridSDF.from_config(cfg, n_features=3)
    assert net.n_features == 3 and len(net.tables) == 3
    with pytest.raises(ConfigError, match="model.sdf"):
        HashGridSDF.from_config({**cfg, "bogus": 1})
    with pytest.raises(ConfigError, match="model.sdf.max_resolution"):
        HashGridSDF(base_resolution=32, max_resolution=16)
    with pytest.raises(ConfigError, match="model.sdf.log2_table_size"):
        HashGridSDF(log2_table_size=40)
    with pytest.raises(ConfigError, match="model.sdf.n_levels"):
        HashGridSDF(n_levels=0)
    model = {"sdf": cfg, "color": {"n_frequencies": 0, "hidden": 8, "n_layers": 1, "n_features": 3,
                                   "use_view_dirs": True}, "density": {"name": "volsdf", "beta": 0.1}}
    field = SurfaceField.from_config(model, (0.0, 0.0, 0.0), 1.5)
    assert isinstance(field.sdf_net, HashGridSDF)
    groups = field.param_groups(1e-3, 10.0)
    assert [g["lr"] for g in groups] == [1e-3, 1e-2]
    assert sum(len(g["params"]) for g in groups) == len(list(field.parameters()))


def test_the_cell_size_is_the_finest_level():
    net = HashGridSDF(n_levels=4, n_features_per_level=1, log2_table_size=10, base_resolution=4,
                      max_resolution=33, hidden=4, n_layers=1)
    assert net.cell_size() == pytest.approx(2.0 / (max(net.resolutions) - 1))
