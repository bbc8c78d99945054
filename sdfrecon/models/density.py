"""SDF → volume density: VolSDF's scaled Laplace CDF (Yariv et al., 2021), and NeuS's logistic
densities (Wang et al., 2021; at the end of the module).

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

from sdfrecon.config.settings_base import as_settings
from sdfrecon.models.settings import NeuSNaiveSettings, NeuSSettings, VolSDFSettings, density_settings


#: the distance a renderer gives samples it skips (empty space): far outside any surface, so every
#: density here is 0 there (VolSDF's exp(−d/β) underflows; NeuS's logistic likewise), and NeuS's
#: slope estimate ignores such neighbours
EMPTY_DISTANCE = 1e4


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


class VolSDFDensity(nn.Module):
    """VolSDF density with fixed or learnable α and β.

    ``beta = beta_min + exp(raw)`` when learnable (always > ``beta_min``; the raw value is a log, so
    it never needs an exp of a large number for β in any sensible range); a fixed β is a buffer.
    ``alpha=None`` ties α to 1/β (the VolSDF paper's choice: the density's total mass across the
    surface then stays 1 as β shrinks); otherwise α is that number, learnable (``exp`` of a raw
    log) when ``learn_alpha``.
    """

    def __init__(self, beta: float = VolSDFSettings.beta, alpha: float | None = VolSDFSettings.alpha,
                 learn_beta: bool = VolSDFSettings.learn_beta, learn_alpha: bool = VolSDFSettings.learn_alpha,
                 beta_min: float = VolSDFSettings.beta_min):
        super().__init__()
        checked = VolSDFSettings(beta=beta, alpha=alpha, learn_beta=learn_beta, learn_alpha=learn_alpha,
                                 beta_min=beta_min)  # every check, naming its key
        beta, alpha, beta_min = checked.beta, checked.alpha, checked.beta_min
        self.beta_min = float(beta_min)
        self.learn_beta = learn_beta
        self.tied_alpha = alpha is None
        if learn_beta:
            self.raw_beta = nn.Parameter(torch.tensor(math.log(beta - self.beta_min)))
        else:
            self.register_buffer("fixed_beta", torch.tensor(beta))
        if alpha is not None:
            if learn_alpha:
                self.raw_alpha = nn.Parameter(torch.tensor(math.log(alpha)))
            else:
                self.register_buffer("fixed_alpha", torch.tensor(alpha))
        self.learn_alpha = bool(learn_alpha)

    @classmethod
    def from_config(cls, cfg: Any) -> "VolSDFDensity":
        """Build from a ``model.density`` node (a dict, DictConfig or :class:`VolSDFSettings`;
        unknown keys are an error)."""
        c = as_settings(VolSDFSettings, cfg)
        return cls(c.beta, c.alpha, c.learn_beta, c.learn_alpha, c.beta_min)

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

    def log_values(self) -> dict[str, float]:
        """Scalars worth logging while training."""
        return {"beta": float(self.beta.detach())}

    def extra_repr(self) -> str:
        a = "1/beta" if self.tied_alpha else f"{float(self.alpha.detach()):.4g}"
        return (f"beta={float(self.beta.detach()):.4g} (learn={self.learn_beta}, min={self.beta_min:g}), "
                f"alpha={a} (learn={self.learn_alpha})")


# -- NeuS ------------------------------------------------------------------------------------------

class _SharpnessMixin(nn.Module):
    """``s`` fixed (a buffer) or learnable as ``s = exp(10·v)`` (NeuS's parametrisation: v moves
    slowly while s spans decades, and s stays positive)."""

    def _init_s(self, s: float, learn_s: bool) -> None:
        self.learn_s = learn_s
        if learn_s:
            self.raw_s = nn.Parameter(torch.tensor(math.log(s) / 10.0))
        else:
            self.register_buffer("fixed_s", torch.tensor(float(s)))

    @property
    def s(self) -> Tensor:
        """Current sharpness s (scalar tensor, inverse world units)."""
        return torch.exp(10.0 * self.raw_s) if self.learn_s else self.fixed_s

    def log_values(self) -> dict[str, float]:
        """Scalars worth logging while training."""
        return {"s": float(self.s.detach())}

    def extra_repr(self) -> str:
        return f"s={float(self.s.detach()):.4g} (learn={self.learn_s})"


class NeuSNaiveDensity(_SharpnessMixin):
    """The reference writeup's "naive" NeuS density: the logistic density of the SDF,
    ``σ_s(d) = s·e^(−s·d)/(1 + e^(−s·d))² = s·sigmoid(s·d)·sigmoid(−s·d)``. Written with two
    sigmoids it cannot overflow for any s and d (each factor lies in [0, 1]); values and gradients
    are finite for s in [1e-2, 1e6] and |d| ≤ 1e4 (tested). Peaks at s/4 on the surface."""

    def __init__(self, s: float = NeuSNaiveSettings.s, learn_s: bool = NeuSNaiveSettings.learn_s):
        super().__init__()
        checked = NeuSNaiveSettings(s=s, learn_s=learn_s)
        self._init_s(checked.s, learn_s)

    @classmethod
    def from_config(cls, cfg: Any) -> "NeuSNaiveDensity":
        """Build from a ``model.density`` node (a dict, DictConfig or :class:`NeuSNaiveSettings`)."""
        c = as_settings(NeuSNaiveSettings, cfg)
        return cls(c.s, c.learn_s)

    def forward(self, d: Tensor) -> Tensor:
        """Return densities σ ≥ 0 (same shape as the signed distances ``d``)."""
        s = self.s.to(d)
        x = s * d
        return s * torch.sigmoid(x) * torch.sigmoid(-x)


class NeuSDensity(_SharpnessMixin):
    """Unbiased NeuS (Wang et al., 2021): the opacity of the interval between two points with
    SDF values ``d⁻`` (its start) and ``d⁺`` (its end) is ``α = max((Φ(d⁻) − Φ(d⁺))/Φ(d⁻), 0)``
    with ``Φ = sigmoid(s·d)``. Its optical depth, ``−log(1 − α) = max(log Φ(d⁻) − log Φ(d⁺), 0)``,
    is a difference of log-sigmoids: no overflow for any s and d, and compositing stays in log
    space. The interval ends are estimated from the sample's SDF and the SDF's slope along the ray
    (from neighbouring samples, clamped to ≤ 0 as in NeuS: only surfaces the ray enters count).

    A renderer uses :meth:`interval_optical_depth` (this density is not a function of d alone);
    calling the module on distances gives the naive logistic density, for plots."""

    def __init__(self, s: float = NeuSSettings.s, learn_s: bool = NeuSSettings.learn_s,
                 max_slope: float = NeuSSettings.max_slope):
        super().__init__()
        checked = NeuSSettings(s=s, learn_s=learn_s, max_slope=max_slope)
        self._init_s(checked.s, learn_s)
        self.max_slope = checked.max_slope

    @classmethod
    def from_config(cls, cfg: Any) -> "NeuSDensity":
        """Build from a ``model.density`` node (a dict, DictConfig or :class:`NeuSSettings`)."""
        c = as_settings(NeuSSettings, cfg)
        return cls(c.s, c.learn_s, c.max_slope)

    def forward(self, d: Tensor) -> Tensor:
        """The logistic density s·Φ(d)·(1 − Φ(d)) (for inspection; rendering uses intervals)."""
        s = self.s.to(d)
        x = s * d
        return s * torch.sigmoid(x) * torch.sigmoid(-x)

    def interval_optical_depth(self, d: Tensor, t: Tensor, deltas: Tensor) -> Tensor:
        """Return optical depths τ ≥ 0 (R, S) of the intervals around sorted samples ``t``
        (R, S) with SDF values ``d`` (R, S) and lengths ``deltas`` (R, S), world units."""
        s = self.s.to(d)
        if d.shape[-1] > 1:
            dt = (t[..., 1:] - t[..., :-1]).clamp_min(1e-6)
            fwd = (d[..., 1:] - d[..., :-1]) / dt  # slope between neighbours
            # a neighbour the renderer did not evaluate (EMPTY_DISTANCE: empty space, skipped)
            # says nothing about the slope: use the other side (no side: slope 0)
            skipped = (d[..., 1:] >= EMPTY_DISTANCE) | (d[..., :-1] >= EMPTY_DISTANCE)
            fwd = torch.where(skipped, torch.full_like(fwd, float("inf")), fwd)
            # per sample: the smaller (more entering) of the slopes on its two sides
            left = torch.cat([fwd[..., :1], fwd], -1)
            right = torch.cat([fwd, fwd[..., -1:]], -1)
            slope = torch.minimum(left, right).clamp(-self.max_slope, 0.0)
        else:
            slope = torch.zeros_like(d)
        half = 0.5 * deltas.clamp(0.0, 1e10) * slope  # ≤ 0
        d_in, d_out = d - half, d + half  # the interval's start (farther out) and end
        tau = torch.nn.functional.logsigmoid(s * d_in) - torch.nn.functional.logsigmoid(s * d_out)
        return tau.clamp_min(0.0)


DENSITIES = {"volsdf": VolSDFDensity, "neus_naive": NeuSNaiveDensity, "neus": NeuSDensity}


def density_from_config(cfg: Any) -> nn.Module:
    """Build the density a ``model.density`` node names (volsdf | neus_naive | neus; no name:
    volsdf): :func:`~sdfrecon.models.settings.density_settings`."""
    settings = density_settings(cfg)
    return DENSITIES[settings.name].from_config(settings)
