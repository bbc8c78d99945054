"""Repeats of one configuration over seeds: mean ± standard deviation, and whether a difference
between two configurations exceeds the seed-to-seed spread.

A sweep run with ``seeds=N`` (``python -m sdfrecon +sweep=views seeds=3``) trains every
configuration N times, with ``seed`` = 0 … N−1 (network initialisation, ray batches, evaluation
samples). The report and the service then show each configuration once, as mean ± sample
standard deviation over its seeds, and judge a difference of means by Welch's t-test: it
*exceeds the seed-to-seed spread* when the two-sided p-value of Welch's t (Student's t with the
Welch–Satterthwaite degrees of freedom, fractional) is below 5%. With one run on a side there is
no spread to compare with, and nothing is claimed.

Torch-free (read by the service), standard library only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

#: config keys that number a repeat rather than name a configuration
REPLICATE_KEYS: tuple[str, ...] = ("seed",)

#: the two-sided level at which a difference counts as beyond the seed-to-seed spread
ALPHA = 0.05


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        m2 = 2 * m
        for num in (m * (b - m) * x / ((qam + m2) * (a + m2)), -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """The regularised incomplete beta function I_x(a, b), 0 ≤ x ≤ 1."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x))
    if x < (a + 1.0) / (a + b + 2.0):
        return front * _betacf(a, b, x) / a
    return 1.0 - front * _betacf(b, a, 1.0 - x) / b


def t_two_sided_p(t: float, df: float) -> float:
    """P(|T| ≥ |t|) for Student's t with ``df`` > 0 degrees of freedom (fractional allowed, as
    Welch's are): I_{df/(df+t²)}(df/2, 1/2)."""
    if not df > 0 or not math.isfinite(df):
        raise ValueError(f"degrees of freedom must be finite and > 0, got {df!r}")
    if not math.isfinite(t):
        return 0.0
    return _betainc(0.5 * df, 0.5, df / (df + t * t))


@dataclass(frozen=True)
class Stat:
    """Finite values of one metric over a configuration's seeds: their ``mean``, sample standard
    deviation ``std`` (0 for one value) and count ``n``."""

    mean: float
    std: float
    n: int

    @property
    def sem(self) -> float:
        """The standard error of the mean, std / √n."""
        return self.std / math.sqrt(self.n)


def _finite(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def stat(values: Iterable[Any]) -> Stat | None:
    """Mean, sample standard deviation and count of the finite numbers in ``values`` (others
    ignored); None when there is none."""
    xs = [f for f in (_finite(v) for v in values) if f is not None]
    if not xs:
        return None
    mean = math.fsum(xs) / len(xs)
    var = math.fsum((x - mean) ** 2 for x in xs) / (len(xs) - 1) if len(xs) > 1 else 0.0
    return Stat(mean, math.sqrt(var), len(xs))


@dataclass(frozen=True)
class Difference:
    """``b − a`` of two configurations' means over seeds: the difference, its standard error,
    Welch's t, degrees of freedom and two-sided p (None with a single run on a side) and whether
    it exceeds the seed-to-seed spread (p < :data:`ALPHA`; None: cannot be told, too few seeds)."""

    delta: float
    se: float | None
    t: float | None
    df: float | None
    beyond_noise: bool | None
    p: float | None = None

    def verdict(self) -> str:
        """A few words for a table cell: ``beyond seed noise``, ``within seed noise`` or
        ``one seed: no spread``."""
        if self.beyond_noise is None:
            return "one seed: no spread"
        return "beyond seed noise" if self.beyond_noise else "within seed noise"


def difference(a: Stat, b: Stat) -> Difference:
    """Welch's comparison of ``b`` against ``a`` (see the module docstring). Two sides with zero
    spread and different means are beyond noise; equal means never are."""
    delta = b.mean - a.mean
    if a.n < 2 or b.n < 2:
        return Difference(delta, None, None, None, None)
    va, vb = a.std ** 2 / a.n, b.std ** 2 / b.n
    se = math.sqrt(va + vb)
    if se == 0.0:
        return Difference(delta, 0.0, None, None, delta != 0.0)
    t = delta / se
    df = (va + vb) ** 2 / ((va ** 2 / (a.n - 1) if va else 0.0) + (vb ** 2 / (b.n - 1) if vb else 0.0))
    p = t_two_sided_p(t, df)
    return Difference(delta, se, t, df, p < ALPHA, p)


def split_replicates(params: Sequence[str], rows: Sequence[Any] | None = None,
                     get: Any = None) -> tuple[list[str], list[str]]:
    """Split swept parameter names into (configuration keys, replicate keys): the
    :data:`REPLICATE_KEYS` and, given the jobs' ``rows`` and a ``get(row, key)``, any other key whose
    values follow a replicate key's job for job (``dataset.view_seed: ${seed}``)."""
    reps = [p for p in params if p in REPLICATE_KEYS]
    if reps and rows is not None and get is not None:
        columns = {r: [str(get(row, r)) for row in rows] for r in reps}
        for p in params:
            if p not in reps and any([str(get(row, p)) for row in rows] == c for c in columns.values()):
                reps.append(p)
    return [p for p in params if p not in reps], reps


@dataclass
class ReplicateGroup:
    """One configuration of a sweep and its repeats: the configuration's parameter values
    (``group``), its jobs (one per seed) and each metric's :class:`Stat` over them."""

    group: dict[str, Any]
    jobs: list[Any]
    stats: dict[str, Stat]


def group_replicates(jobs: Sequence[tuple[Any, Mapping[str, Any], Mapping[str, Any]]],
                     params: Sequence[str]) -> tuple[list[str], list[ReplicateGroup]]:
    """Group a sweep's jobs — (job id, parameters, metrics), completed ones — by configuration:
    the swept ``params`` other than the replicate keys (:func:`split_replicates`). Returns the
    configuration keys and the groups in first-seen order; ``[]`` groups when no replicate key is
    swept (nothing repeats)."""
    config, reps = split_replicates(params, jobs, lambda row, k: row[1].get(k))
    if not reps:
        return config, []
    groups: dict[str, list[tuple[Any, Mapping[str, Any], Mapping[str, Any]]]] = {}
    for row in jobs:
        groups.setdefault(repr([str(row[1].get(k)) for k in config]), []).append(row)
    out = []
    for rows in groups.values():
        keys = dict.fromkeys(k for _, _, ms in rows for k in ms)
        stats = {k: st for k in keys if (st := stat(ms.get(k) for _, _, ms in rows)) is not None}
        out.append(ReplicateGroup({k: rows[0][1].get(k) for k in config}, [j for j, _, _ in rows], stats))
    return config, out
