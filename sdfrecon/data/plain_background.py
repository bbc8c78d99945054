"""Masks from a plain background: a capture that has no alpha and no mask files but shows its
object against one constant colour (a render saved without alpha, a turntable in a light box, a
product shot on white) has its masks in its pixels: every pixel that differs from that colour.

Without masks a fit learns the background (:mod:`sdfrecon.models.background`) and has no
visual-hull start; thin, small and many-part objects then shrink away before the photometric
term builds them (bench-robust's ``no_masks`` row). Where the views' borders say the background is
one colour, :func:`detect_plain_background` finds it and the masks it gives, and the dataset is
fitted as a masked one, on that colour (``dataset.plain_background``, :func:`with_plain_background`).

The rule, over every view's border band (``border_px`` pixels wide; objects may cross it in some
views): the background colour is the per-channel median of the band's pixels; a pixel matches it
when its largest channel difference is at most the tolerance, ``max(min_tolerance, 6 × the band's
median difference)`` (the median difference measures the background's own noise — JPEG, sensor —
and stays small where objects cross the band in a minority of its pixels). The background is plain
when that tolerance stays under 24/255 (more is a scene, not one colour with noise), at least
``min_fraction`` of the band matches and the masks cover some but not nearly all of the views. A view's mask is then 0 where the pixel matches and elsewhere the object's share of the
pixel (:func:`soft_mask`: 1 inside, fractional at antialiased edges, like an alpha channel); an
object pixel that happens to match the background (a white highlight on white) is a hole in one
view, which the visual hull's two-vote carving ignores.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import torch
from torch import Tensor

from sdfrecon.config.errors import ConfigError
from sdfrecon.data.multiview import MultiViewDataset

BORDER_PX = 2
MIN_FRACTION = 0.9
MIN_TOLERANCE = 4.0 / 255.0
MAX_TOLERANCE = 24.0 / 255.0  # a border that varies more than this is a scene, not one colour with noise
MAX_COVERAGE = 0.9  # masks over more of the views than this: the "background" is the object's own colour


@dataclass(frozen=True)
class PlainBackground:
    """What :func:`detect_plain_background` found: the background ``color`` (RGB in [0, 1]), the
    ``tolerance`` of a match (largest channel difference), the share of border pixels that match
    (``border_fraction``), the share of pixels the masks cover more than half (``coverage``), whether that makes the background ``plain``
    (and if not, ``reason``), and the masks (N, H, W) float32 coverage in [0, 1] (None unless plain)."""

    color: tuple[float, float, float]
    tolerance: float
    border_fraction: float
    coverage: float
    plain: bool
    reason: str
    masks: Tensor | None = None

    def as_record(self) -> dict[str, Any]:
        """JSON-friendly, for the run's summary (no masks)."""
        return {"plain": self.plain, "color": [round(c, 4) for c in self.color],
                "tolerance": round(self.tolerance, 5), "border_fraction": round(self.border_fraction, 4),
                "coverage": round(self.coverage, 4), "reason": self.reason}


def _border(images: Tensor, b: int) -> Tensor:
    """The pixels (M, 3) of every view's border band ``b`` pixels wide."""
    top, bottom = images[:, :b], images[:, -b:]
    left, right = images[:, b:-b, :b], images[:, b:-b, -b:]
    return torch.cat([x.reshape(-1, 3) for x in (top, bottom, left, right)])


def soft_mask(image: Tensor, color: Tensor, tol: float) -> Tensor:
    """The coverage (H, W) in [0, 1] of one view (H, W, 3) over background ``color`` (3,): 0
    where the pixel matches it within ``tol`` (largest channel difference), else the object's
    share of the pixel as compositing made it, ``p − b = a (f − b)``, with the object's own colour
    ``f`` taken from the pixel of its 3×3 neighbourhood farthest from the background (an interior
    pixel: ``a = 1`` there; at an antialiased edge the edge pixel's fraction of it); a pixel whose
    whole neighbourhood differs from the background is inside, 1. Soft like an alpha channel, so a thin part's mask is not a pixel wider on each side than its coverage."""
    import torch.nn.functional as F

    d = image - color  # (H, W, 3)
    hit = d.abs().amax(-1) > tol
    norm2 = (d * d).sum(-1)
    h, w = norm2.shape
    _, idx = F.max_pool2d(norm2[None, None], 3, stride=1, padding=1, return_indices=True)
    f = d.reshape(-1, 3)[idx.reshape(-1)].reshape(h, w, 3)  # the neighbourhood's most object-like pixel
    a = ((d * f).sum(-1) / (f * f).sum(-1).clamp_min(1e-12)).clamp(0.0, 1.0)
    # a pixel whose whole neighbourhood is object is inside: 1 (next to another of the object's
    # colours the projection would read a seam as partial coverage)
    inside = -F.max_pool2d(-hit.float()[None, None], 3, stride=1, padding=1)[0, 0] > 0.5
    return torch.where(inside, torch.ones_like(a), torch.where(hit, a, torch.zeros_like(a)))


def detect_plain_background(images: Tensor, border_px: int = BORDER_PX, min_fraction: float = MIN_FRACTION,
                            min_tolerance: float = MIN_TOLERANCE) -> PlainBackground:
    """Decide whether ``images`` (N, H, W, 3) float in [0, 1] show one constant background colour
    and find their masks (see the module docstring for the rule)."""
    if images.ndim != 4 or images.shape[-1] != 3:
        raise ValueError(f"images must be (N, H, W, 3), got {tuple(images.shape)}")
    n, h, w, _ = images.shape
    b = int(border_px)
    if b < 1 or 2 * b >= min(h, w):
        raise ValueError(f"border_px must be in [1, {(min(h, w) - 1) // 2}] for {h}×{w} views, got {border_px}")
    band = _border(images.float(), b)
    color = band.median(0).values
    diff = (band - color).abs().amax(-1)
    noise = float(diff.median())
    tol = max(float(min_tolerance), 6.0 * noise)
    rgb = tuple(float(c) for c in color)
    if tol > MAX_TOLERANCE:
        fraction = float((diff <= MAX_TOLERANCE).float().mean())
        return PlainBackground(rgb, tol, fraction, 0.0, False,  # type: ignore[arg-type]
                               f"the views' border pixels vary: their median difference from their median colour "
                               f"is {noise * 255:.1f}/255 (a plain background's noise stays under "
                               f"{MAX_TOLERANCE * 255 / 6:.0f}/255)")
    fraction = float((diff <= tol).float().mean())
    if fraction < min_fraction:
        return PlainBackground(rgb, tol, fraction, 0.0, False,  # type: ignore[arg-type]
                               f"{fraction:.1%} of the views' border pixels match one colour (< {min_fraction:.0%})")
    masks = torch.empty(images.shape[:3], dtype=torch.float32)
    for i in range(n):  # a view at a time: no (N, H, W, 3) temporary
        masks[i] = soft_mask(images[i].float(), color, tol)
    coverage = float((masks > 0.5).float().mean())
    if coverage <= 0.0 or coverage > MAX_COVERAGE:
        return PlainBackground(rgb, tol, fraction, coverage, False,  # type: ignore[arg-type]
                               f"the masks would cover {coverage:.1%} of the views: "
                               + ("no object" if coverage <= 0.0 else "the border colour is the object's"))
    return PlainBackground(rgb, tol, fraction, coverage, True,  # type: ignore[arg-type]
                           f"{fraction:.1%} of the views' border pixels match one colour", masks)


def with_plain_background(ds: MultiViewDataset, mode: bool | str) -> tuple[MultiViewDataset, PlainBackground | None]:
    """``ds`` with masks from its plain background (``dataset.plain_background``): ``auto``, where
    it has no masks and :func:`detect_plain_background` finds one; ``true``, the same but a
    ConfigError naming the key when the views' background is not plain; ``false``, ``ds`` as it
    is. With masks, the dataset's background becomes the colour found (the fit composites onto it).
    Returns the dataset and the detection (None where none was tried)."""
    if mode is False or ds.masks is not None:
        return ds, None
    found = detect_plain_background(ds.images)
    if not found.plain:
        if mode is True:
            raise ConfigError("dataset.plain_background", f"{ds.source or ds.name}: the background is not plain: "
                              f"{found.reason} (set it to auto or false to fit without masks)")
        return ds, found
    return replace(ds, masks=found.masks, background=found.color), found
