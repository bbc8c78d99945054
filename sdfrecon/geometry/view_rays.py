"""What a scan's view rays say about space: a point is a surface *seen from* its sensor.

Every point p of a scan was seen from a sensor origin o, so the open segment o → p crosses no
surface (up to the noise at its end). :class:`ViewRays` holds the segments of a point cloud in
the network's box ([-1, 1]³, network units) and gives

- :meth:`ViewRays.sample`: free-space samples on the segments, clipped to the box and stopped
  ``stop`` short of their point (the noise's reach), half spread along the whole visible segment
  and half in the last few stops before the point, where the surface's side is decided;
- :meth:`ViewRays.behind`: samples on the rays' continuation just behind their points, where a
  surface seen from one side may hide a solid of any thickness (the free-space bound checks it);
- :meth:`ViewRays.crossed`: the voxels of a grid that some segment crosses, known outside;
- :meth:`ViewRays.orient`: normals (known up to sign) turned toward their sensor, outward;
- :meth:`ViewRays.facing`: how squarely each ray meets its point's normal (a grazing return's sign
  is a guess).

:func:`estimate_noise` measures the scan's noise from the points alone (the spread of each
neighbourhood across its best-fitting plane), so margins scale with what the data shows.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor


def estimate_noise(points: np.ndarray, k: int = 16, n_probe: int = 4000, seed: int = 0) -> float:
    """The points' noise across the surface (network units): the median over up to ``n_probe``
    points of the RMS distance of its ``k`` nearest neighbours to their best-fitting plane,
    ×√(k/(k−3)) for the three degrees of freedom the plane takes. Curvature within a
    neighbourhood counts as noise too, so it is an upper bound on a smooth surface's noise and
    about the spacing's square over the radius of curvature on a clean scan."""
    pts = np.asarray(points, dtype=np.float64)
    k = int(min(max(k, 4), len(pts)))
    rng = np.random.default_rng(seed)
    probe = pts[rng.permutation(len(pts))[:n_probe]]
    _, idx = cKDTree(pts).query(probe, k=k, workers=-1)
    nb = pts[idx] - pts[idx].mean(axis=1, keepdims=True)
    lam = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", nb, nb))[:, 0]  # ascending: across the plane
    rms = np.sqrt(np.maximum(lam, 0.0) / k) * np.sqrt(k / max(k - 3, 1))
    return float(np.median(rms))


def _box_entry(origins: np.ndarray, ends: np.ndarray, half: float = 1.0) -> np.ndarray:
    """For segments origins → ends (N, 3), the parameter s ∈ [0, 1] at which each enters the box
    [−half, half]³ (0: it starts inside; ends are inside the box)."""
    d = ends - origins
    with np.errstate(divide="ignore", invalid="ignore"):
        s1 = (-half - origins) / d
        s2 = (half - origins) / d
    lo = np.where(np.abs(d) > 1e-12, np.minimum(s1, s2), -np.inf)
    return np.clip(lo.max(axis=1), 0.0, 1.0)


@dataclass
class ViewRays:
    """The view segments of ``points`` (N, 3) from ``origins`` (N, 3), both in network units;
    ``stop``: how far short of its point a segment is trusted (network units, > 0)."""

    points: np.ndarray
    origins: np.ndarray
    stop: float
    dirs: np.ndarray = field(init=False, repr=False)       # (N, 3) unit, sensor → point
    start: np.ndarray = field(init=False, repr=False)      # (N, 3) where the segment enters the box
    length: np.ndarray = field(init=False, repr=False)     # (N,) trusted length inside the box
    _t: dict = field(init=False, default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        p, o = np.asarray(self.points, np.float64), np.asarray(self.origins, np.float64)
        v = p - o
        dist = np.linalg.norm(v, axis=1)
        self.dirs = v / np.maximum(dist, 1e-12)[:, None]
        s0 = _box_entry(o, p)
        self.start = o + v * s0[:, None]
        self.length = np.maximum(dist * (1.0 - s0) - self.stop, 0.0)

    @property
    def usable(self) -> float:
        """The fraction of segments longer than nothing once stopped short (a sensor inside the
        noise of its points gives none)."""
        return float((self.length > 0).mean())

    def _tensors(self, device: torch.device) -> tuple[Tensor, Tensor, Tensor]:
        if device not in self._t:
            self._t[device] = tuple(torch.as_tensor(a, dtype=torch.float32, device=device)
                                    for a in (self.start, self.dirs, self.length))
        return self._t[device]

    def sample(self, n: int, device: torch.device, near_stops: float = 4.0) -> Tensor:
        """``n`` free-space samples (n, 3), network units: random segments; on the first half a
        uniform position along the trusted part, on the second within ``near_stops`` stops of its
        end (the space just in front of the surface)."""
        start, dirs, length = self._tensors(device)
        idx = torch.randint(0, len(length), (n,), device=device)
        ln = length[idx]
        u = torch.rand(n, device=device)
        near = torch.arange(n, device=device) >= n // 2
        t = torch.where(near, (ln - u * near_stops * self.stop).clamp_min(0.0), u * ln)
        return start[idx] + dirs[idx] * t[:, None]

    def behind(self, n: int, device: torch.device, depth: float) -> Tensor:
        """``n`` samples (n, 3), network units, on the rays' continuation behind their points, up
        to ``depth`` (network units) past them: space the sensor could not see into. A one-sided
        surface (a plate seen from above) has no data beneath, and few random samples land
        there: the free-space bound on these (signed where the carving says outside) keeps a
        solid from growing behind it unchecked."""
        _, dirs, _ = self._tensors(device)
        pts = self._points(device)
        idx = torch.randint(0, len(pts), (n,), device=device)
        s = torch.rand(n, device=device) * float(depth)
        return pts[idx] + dirs[idx] * s[:, None]

    def _points(self, device: torch.device) -> Tensor:
        key = ("points", device)
        if key not in self._t:
            self._t[key] = torch.as_tensor(self.points, dtype=torch.float32, device=device)
        return self._t[key]

    def crossed(self, resolution: int, samples_per_voxel: float = 2.0, chunk: int = 4096) -> np.ndarray:
        """(R, R, R) bool: the voxels of a ``resolution``³ grid over [-1, 1]³ that a trusted
        segment passes through (sampled every half voxel along each segment)."""
        r = int(resolution)
        grid = np.zeros((r, r, r), dtype=bool)
        step = 2.0 / r / samples_per_voxel
        for a in range(0, len(self.length), chunk):
            ln = self.length[a:a + chunk]
            m = int(np.ceil(ln.max(initial=0.0) / step)) + 1
            t = np.arange(m) * step                                    # (m,)
            ok = t[None, :] <= ln[:, None]                            # (c, m)
            x = self.start[a:a + chunk, None, :] + self.dirs[a:a + chunk, None, :] * t[None, :, None]
            ijk = np.floor((x[ok] + 1.0) * (r / 2.0)).astype(np.int64)
            ijk = ijk[((ijk >= 0) & (ijk < r)).all(1)]
            grid[ijk[:, 0], ijk[:, 1], ijk[:, 2]] = True
        return grid

    def orient(self, normals: np.ndarray) -> np.ndarray:
        """``normals`` (N, 3) up to sign, flipped where they face away from their sensor (N, 3)."""
        n = np.asarray(normals, dtype=np.float64)
        flip = (n * self.dirs).sum(1) > 0  # the sensor is outside: the normal points back along the ray
        return np.where(flip[:, None], -n, n)

    def facing(self, normals: np.ndarray) -> np.ndarray:
        """|cos| of the angle between each of ``normals`` (N, 3, unit) and its view ray (N,): 1 seen
        head-on, near 0 at grazing incidence, where noise along the ray and a curved neighbourhood
        can tilt an estimated normal past the ray and its orientation flips."""
        return np.abs((np.asarray(normals, dtype=np.float64) * self.dirs).sum(1))
