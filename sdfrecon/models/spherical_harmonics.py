"""Real spherical harmonics of a unit direction, degrees 0–3 (the basis Plenoxels and 3D Gaussian
splatting use for view-dependent colour).

``sh_basis(dirs, degree)`` → (…, (degree + 1)²) values Y_lm(d), ordered by degree l and, within a
degree, by m = −l … l. They are orthonormal over the unit sphere: ∫ Y_i Y_j dω = δ_ij (tested by
quadrature). A colour that is a degree-L expansion in the view direction is a smooth function of
it: it can model shading that changes with the view (highlights, sheen), but not the parallax of
a surface that is not there, which needs detail in the direction at every point.
"""
from __future__ import annotations

from torch import Tensor
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.models.settings import SH_MAX_DEGREE as MAX_DEGREE

_C0 = 0.28209479177387814
_C1 = 0.4886025119029199
_C2 = (1.0925484305920792, -1.0925484305920792, 0.31539156525252005, -1.0925484305920792, 0.5462742152960396)
_C3 = (-0.5900435899266435, 2.890611442640554, -0.4570457994644658, 0.3731763325901154,
       -0.4570457994644658, 1.445305721320277, -0.5900435899266435)


def sh_count(degree: int) -> int:
    """The number of basis functions of degrees 0 … ``degree``: (degree + 1)²."""
    return (degree + 1) ** 2


def sh_basis(dirs: Tensor, degree: int, key: str = "degree") -> Tensor:
    """Real spherical harmonics Y_lm at unit directions ``dirs`` (…, 3) → (…, (degree + 1)²), in the
    order (l, m) = (0, 0), (1, −1), (1, 0), (1, 1), (2, −2), …; ``key`` names the config key a bad
    degree came from."""
    if isinstance(degree, bool) or not isinstance(degree, int) or not 0 <= degree <= MAX_DEGREE:
        raise ConfigError(key, f"must be an integer in [0, {MAX_DEGREE}], got {degree!r}")
    x, y, z = dirs.unbind(-1)
    out = [torch.full_like(x, _C0)]
    if degree >= 1:
        out += [-_C1 * y, _C1 * z, -_C1 * x]
    if degree >= 2:
        xx, yy, zz = x * x, y * y, z * z
        out += [_C2[0] * x * y, _C2[1] * y * z, _C2[2] * (2 * zz - xx - yy), _C2[3] * x * z, _C2[4] * (xx - yy)]
    if degree >= 3:
        out += [_C3[0] * y * (3 * xx - yy), _C3[1] * x * y * z, _C3[2] * y * (4 * zz - xx - yy),
                _C3[3] * z * (2 * zz - 3 * xx - 3 * yy), _C3[4] * x * (4 * zz - xx - yy),
                _C3[5] * z * (xx - yy), _C3[6] * x * (xx - 3 * yy)]
    return torch.stack(out, dim=-1)
