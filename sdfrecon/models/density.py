"""SDF → volume density: VolSDF's scaled Laplace CDF (Yariv et al., 2021).

``σ(x) = α·Ψβ(−d(x))`` with ``Ψβ`` the CDF of a zero-mean Laplace distribution of scale β::

    Ψβ(s) = ½·exp(s/β)        for s ≤ 0
    Ψβ(s) = 1 − ½·exp(−s/β)   for s > 0

so the density is ≈ α deep inside the surface (d ≪ 0), α/2 on it and decays as exp(−d/β) outside.

Numerical form. Both branches only ever need ``e = exp(−|s|/β) ∈ (0, 1]``, which cannot overflow
for any β > 0 and any |d| (it underflows to 0, harmlessly); the branch is a ``torch.where`` on the
sign of ``d``. Its gradients, ``e·sign/β`` and ``e·|s|/β²``, are bounded by ``1/β`` and
``1/(e·β)``: finite for every β ≥ 1e-6 and |d| ≤ 1e4 in float32 (tested on a grid).

The module is the interface a renderer needs: ``density(d) -> sigma`` (any shape, same shape out)
and the usual ``parameters()``; ``alpha`` and ``beta`` are exposed as tensors.
"""
from __future__ import annotations

import math
from typing import Any

import torch
from torch import Tensor, nn

from sdfrecon.errors import ConfigError


def laplace_cdf(s: Tensor, beta: Tensor | float) -> Tensor:
    """Return ``Ψβ(s)``, the zero-mean Laplace CDF of scale ``beta`` (> 0), elementwise in (0, 1)."""
    neg = s <= 0
    # −|s| written as a branch, not via abs(): abs has gradient 0 at s = 0, but Ψβ'(0) = 1/(2β)
    e = torch.exp(torch.where(neg, s, -s) / beta)  # ∈ (0, 1]: never the exp of a positive number
    return torch.where(neg, 0.5 * e, 1.0 - 0.5 * e)


def volsdf_density(d: Tensor, alpha: Tensor | float, beta: Tensor | float) -> Tensor:
    """Return VolSDF densities ``α·Ψβ(−d)`` (same shape as the signed distances ``d``; world
    units⁻¹ when ``d`` is in world units and α = 1/β)."""
    return alpha * laplace_cdf(-d, beta)


def _positive(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (0 < float(value) < math.inf):
        raise ConfigError(field, f"must be a positive finite number, got {value!r}")
    return float(value)


class VolSDFDensity(nn.Module):
    """VolSDF density with fixed or learnable α and β.

    ``beta = beta_min + exp(raw)`` when learnable (always > ``beta_min``; the raw value is a log, so
    it never needs an exp of a large number for β in any sensible range); a fixed β is a buffer.
    ``alpha=None`` ties α to 1/β (the VolSDF paper's choice: the density's total mass across the
    surface then stays 1 as β shrinks); otherwise α is that number, learnable (``exp`` of a raw
    log) when ``learn_alpha``.
    """

    def __init__(self, beta: float = 0.1, alpha: float | None = None, learn_beta: bool = True,
                 learn_alpha: bool = False, beta_min: float = 1e-6):
        super().__init__()
        beta = _positive(beta, "model.density.beta")
        if isinstance(beta_min, bool) or not isinstance(beta_min, (int, float)) or not 0 <= beta_min < math.inf:
            raise ConfigError("model.density.beta_min", f"must be a non-negative number, got {beta_min!r}")
        for name, v in (("learn_beta", learn_beta), ("learn_alpha", learn_alpha)):
            if not isinstance(v, bool):
                raise ConfigError(f"model.density.{name}", f"must be true or false, got {v!r}")
        if alpha is None and learn_alpha:
            raise ConfigError("model.density.learn_alpha", "alpha is tied to 1/beta (alpha: null); "
                              "give a number for alpha to learn it")
        self.beta_min = float(beta_min)
        self.learn_beta = learn_beta
        self.tied_alpha = alpha is None
        if learn_beta:
            if not beta > self.beta_min:
                raise ConfigError("model.density.beta", f"a learnable beta must exceed beta_min "
                                  f"({self.beta_min}), got {beta}")
            self.raw_beta = nn.Parameter(torch.tensor(math.log(beta - self.beta_min)))
        else:
            if beta < self.beta_min:
                raise ConfigError("model.density.beta", f"must be at least beta_min ({self.beta_min}), got {beta}")
            self.register_buffer("fixed_beta", torch.tensor(beta))
        if alpha is not None:
            a = _positive(alpha, "model.density.alpha")
            if learn_alpha:
                self.raw_alpha = nn.Parameter(torch.tensor(math.log(a)))
            else:
                self.register_buffer("fixed_alpha", torch.tensor(a))
        self.learn_alpha = bool(learn_alpha)

    @classmethod
    def from_config(cls, cfg: Any) -> "VolSDFDensity":
        """Build from a ``model.density`` mapping (``beta``, ``alpha`` (null: 1/β), ``learn_beta``,
        ``learn_alpha``, ``beta_min``; ``name`` is ignored, anything else is an error)."""
        keys = {"beta", "alpha", "learn_beta", "learn_alpha", "beta_min"}
        unknown = set(cfg) - keys - {"name"}
        if unknown:
            raise ConfigError("model.density", f"unknown option(s) {sorted(unknown)}; expected {sorted(keys)}")
        return cls(**{k: cfg[k] for k in keys if k in cfg})

    @property
    def beta(self) -> Tensor:
        """Current β (scalar tensor, world units)."""
        if self.learn_beta:
            return self.beta_min + torch.exp(self.raw_beta)
        return self.fixed_beta

    @property
    def alpha(self) -> Tensor:
        """Current α (scalar tensor): 1/β when tied."""
        if self.tied_alpha:
            return 1.0 / self.beta
        return torch.exp(self.raw_alpha) if self.learn_alpha else self.fixed_alpha

    def forward(self, d: Tensor) -> Tensor:
        """Return densities σ ≥ 0 (same shape as the signed distances ``d``)."""
        beta = self.beta.to(d)
        alpha = (1.0 / beta) if self.tied_alpha else self.alpha.to(d)
        return volsdf_density(d, alpha, beta)

    def extra_repr(self) -> str:
        a = "1/beta" if self.tied_alpha else f"{float(self.alpha.detach()):.4g}"
        return (f"beta={float(self.beta.detach()):.4g} (learn={self.learn_beta}, min={self.beta_min:g}), "
                f"alpha={a} (learn={self.learn_alpha})")
