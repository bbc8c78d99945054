"""Where a coverage mask has an edge: the one rule the mask term of the image fit
(:func:`sdfrecon.tasks.image_fitter.mask_keep`: left out near edges) and the silhouette level
(:func:`sdfrecon.geometry.silhouette_level.edge_band`: measured near edges) share.

A pixel is *near an edge* within ``px`` pixels (Chebyshev) when its ``(2·px + 1)``-square
neighbourhood holds coverages at least ½ apart: both sides of a hard edge, and the fractional
pixels of an anti-aliased one (they lie between a covered and an empty pixel). A soft step of
less than ½ (a faint, semi-transparent fringe) is no edge.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

#: the least coverage step that makes an edge
EDGE_STEP = 0.5


def near_mask_edge(masks: Tensor, px: int) -> Tensor:
    """(N, H, W) bool: pixels of coverage ``masks`` (N, H, W, in [0, 1]) within ``px`` pixels of a
    coverage edge (see the module docstring); all False for ``px`` ≤ 0."""
    if px <= 0:
        return torch.zeros(masks.shape, dtype=torch.bool, device=masks.device)
    k = 2 * int(px) + 1
    m = masks.float().unsqueeze(1)
    hi = F.max_pool2d(m, k, stride=1, padding=int(px))
    lo = -F.max_pool2d(-m, k, stride=1, padding=int(px))
    return ((hi - lo) >= EDGE_STEP).squeeze(1)
