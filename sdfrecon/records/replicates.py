"""Repeats of one configuration over seeds: mean ± standard deviation, and whether a difference
between two configurations exceeds the seed-to-seed spread.

A sweep run with ``seeds=N`` (``python -m sdfrecon +sweep=views seeds=3``) trains every
configuration N times, with ``seed`` = 0 … N−1 (network initialisation, ray batches, evaluation
samples). The report and the service then show each configuration once, as mean ± sample
standard deviation over its seeds, and judge a difference of means by Welch's t-test: it
*exceeds the seed-to-seed spread* when the two-sided p-value of Welch's t (Student's t with the
Welch–Satterthwaite degrees of freedom, fractional) is below 5%. With one run on a side there is
no spread to compare with, and nothing is claimed.

**Failures count.** A configuration's *N* is every job of it that has finished: completed, failed
(a collapsed fit — ``summary.collapsed``, with its ``collapse_reason`` — is recorded as failed, or
as completed under ``task.eval.fail_on_collapse=false``: both count as failures here), interrupted,
unreadable (:func:`outcome`); a job still running is not counted until it ends. Its *n*, per
metric, is the jobs that completed (without collapsing) with a finite value of it. Mean ± std are
over the n survivors and always come with "n of N completed" when n < N (:attr:`Stat.completed`),
and ``success_rate`` = n / N.

**The rule of comparison: success rate first.** A configuration that fails more often never wins
by its survivors. A ranking of configurations (:func:`rank_groups`, :func:`best_group`, and the
best job of a sweep, drawn from :func:`most_reliable` configurations) orders by success rate,
highest first, and only then by the metric; a comparison of two configurations with different
success rates (:class:`Difference`, ``success_differs``) names both counts in its verdict and
declares the more reliable one the winner (:meth:`Difference.winner`), whatever the less reliable
one's survivors average — Welch's test still reports on the survivors, but no longer decides.

Torch-free (read by the service), standard library only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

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


#: statuses of a job that has not ended yet: not counted in a configuration's N until it does
UNFINISHED: tuple[str, ...] = ("running",)


def outcome(status: Any, collapsed: Any = False) -> bool | None:
    """How a job counts in its configuration's statistics: True — a survivor (``completed`` and
    not ``collapsed``); None — not ended yet (:data:`UNFINISHED`), left out; False — ended without
    a result (failed, collapsed, interrupted, unreadable, missing): counted in N, not in n."""
    if status in UNFINISHED:
        return None
    return status == "completed" and collapsed is not True


def _of(n: int, total: int) -> str:
    return f"{n} of {total} completed"


@dataclass(frozen=True)
class Stat:
    """Finite values of one metric over a configuration's seeds: their ``mean``, sample standard
    deviation ``std`` (0 for one value) and count ``n`` (the survivors with a value), out of
    ``total`` (N: every ended job of the configuration, failures included; n when not given)."""

    mean: float
    std: float
    n: int
    total: int = None  # type: ignore[assignment]  # N; None → n

    def __post_init__(self) -> None:
        if self.total is None:
            object.__setattr__(self, "total", self.n)
        if self.total < self.n:
            raise ValueError(f"{self.n} values out of {self.total} jobs")

    @property
    def sem(self) -> float:
        """The standard error of the mean, std / √n."""
        return self.std / math.sqrt(self.n)

    @property
    def success_rate(self) -> float:
        """n / N: the share of the configuration's jobs that completed with a value."""
        return self.n / self.total

    @property
    def completed(self) -> str:
        """``"2 of 4 completed"``."""
        return _of(self.n, self.total)

    def describe(self, fmt: Any = "{:.4g}".format) -> str:
        """``mean ± std`` as ``fmt`` prints a number (no ± for one value), followed by ``(n of N
        completed)`` when n < N."""
        text = fmt(self.mean) + (f" ± {fmt(self.std)}" if self.n > 1 else "")
        return text + (f" ({self.completed})" if self.n < self.total else "")


def _finite(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    f = float(v)
    return f if math.isfinite(f) else None


def stat(values: Iterable[Any], total: int | None = None) -> Stat | None:
    """Mean, sample standard deviation and count of the finite numbers in ``values`` (others
    ignored) out of ``total`` jobs (N; the count of values when None); None when there is none."""
    xs = [f for f in (_finite(v) for v in values) if f is not None]
    if not xs:
        return None
    mean = math.fsum(xs) / len(xs)
    var = math.fsum((x - mean) ** 2 for x in xs) / (len(xs) - 1) if len(xs) > 1 else 0.0
    return Stat(mean, math.sqrt(var), len(xs), total)


@dataclass(frozen=True)
class Difference:
    """``b − a`` of two configurations' means over seeds: the difference, its standard error,
    Welch's t, degrees of freedom and two-sided p (None with a single run on a side), whether it
    exceeds the seed-to-seed spread among the survivors (p < :data:`ALPHA`; None: cannot be told,
    too few seeds) and each side's (n, N) (``completed``: survivors with a value, ended jobs).

    The rule (module docstring): when the two success rates differ (``success_differs``), the more
    reliable side wins (:meth:`winner`) and the verdict names both counts; the survivors' Δ never
    makes the side that fails more often the better one."""

    delta: float
    se: float | None
    t: float | None
    df: float | None
    beyond_noise: bool | None
    p: float | None = None
    completed: tuple[tuple[int, int], tuple[int, int]] | None = None  # ((n_a, N_a), (n_b, N_b))

    @property
    def success_differs(self) -> bool:
        """Whether the two sides' success rates n / N differ."""
        if self.completed is None:
            return False
        (na, ta), (nb, tb) = self.completed
        return na * tb != nb * ta

    @property
    def more_reliable(self) -> str | None:
        """``"a"`` or ``"b"``: the side with the higher success rate; None when they are equal."""
        if not self.success_differs:
            return None
        (na, ta), (nb, tb) = self.completed  # type: ignore[misc]
        return "b" if nb * ta > na * tb else "a"

    def winner(self, better: str) -> str | None:
        """The side that wins the comparison for a metric where ``better`` (``higher`` | ``lower``)
        is better: the more reliable side when the success rates differ, whatever the means; else
        the side with the better mean when the Δ is beyond seed noise; else None (no winner)."""
        if self.success_differs:
            return self.more_reliable
        if not self.beyond_noise or better not in ("higher", "lower") or self.delta == 0.0:
            return None
        return "b" if (self.delta > 0) == (better == "higher") else "a"

    def verdict(self) -> str:
        """A few words for a table cell: ``beyond seed noise``, ``within seed noise`` or
        ``one seed: no spread``; with different success rates ``unequal success: 2 of 4
        completed against 4 of 4; no win by survivors (beyond seed noise among them)`` (b first)."""
        noise = ("one seed: no spread" if self.beyond_noise is None
                 else "beyond seed noise" if self.beyond_noise else "within seed noise")
        if not self.success_differs:
            return noise
        (na, ta), (nb, tb) = self.completed  # type: ignore[misc]
        return (f"unequal success: {_of(nb, tb)} against {na} of {ta}; no win by survivors "
                f"({noise} among them)")


def difference(a: Stat, b: Stat) -> Difference:
    """Welch's comparison of ``b`` against ``a`` (see the module docstring), over their survivors,
    with both sides' (n, N). Two sides with zero spread and different means are beyond noise;
    equal means never are."""
    delta = b.mean - a.mean
    counts = ((a.n, a.total), (b.n, b.total))
    if a.n < 2 or b.n < 2:
        return Difference(delta, None, None, None, None, completed=counts)
    va, vb = a.std ** 2 / a.n, b.std ** 2 / b.n
    se = math.sqrt(va + vb)
    if se == 0.0:
        return Difference(delta, 0.0, None, None, delta != 0.0, completed=counts)
    t = delta / se
    df = (va + vb) ** 2 / ((va ** 2 / (a.n - 1) if va else 0.0) + (vb ** 2 / (b.n - 1) if vb else 0.0))
    p = t_two_sided_p(t, df)
    return Difference(delta, se, t, df, p < ALPHA, p, counts)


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
    (``group``), its surviving jobs (``jobs``: completed, one per seed), those that ended without a
    result (``failed``: failed, collapsed, interrupted) and each metric's :class:`Stat` over the
    survivors, out of all of them (N = ``total``)."""

    group: dict[str, Any]
    jobs: list[Any]
    stats: dict[str, Stat]
    failed: list[Any] = field(default_factory=list)

    @property
    def total(self) -> int:
        """N: every ended job of the configuration."""
        return len(self.jobs) + len(self.failed)

    @property
    def success_rate(self) -> float:
        """The share of its ended jobs that completed (0 with none)."""
        return len(self.jobs) / self.total if self.total else 0.0

    @property
    def completed(self) -> str:
        """``"2 of 4 completed"``."""
        return _of(len(self.jobs), self.total)

    def rate(self, metric: str) -> float:
        """The success rate for ``metric``: survivors with a finite value of it out of N."""
        st = self.stats.get(metric)
        return st.success_rate if st is not None else 0.0


def _row_outcome(row: Sequence[Any]) -> bool | None:
    """A row's :func:`outcome` (its fourth item; a row of three is a survivor)."""
    return True if len(row) < 4 else row[3]


def group_replicates(jobs: Sequence[Sequence[Any]], params: Sequence[str]) -> tuple[list[str], list[ReplicateGroup]]:
    """Group a sweep's jobs — (job id, parameters, metrics[, outcome]): give every job with its
    :func:`outcome` (True: survivor, False: ended without a result, None: still running, left out);
    a row of three counts as a survivor — by configuration: the swept ``params`` other than the
    replicate keys (:func:`split_replicates`). Returns the configuration keys and the groups in
    first-seen order, each with its survivors, its failures and its metrics' :class:`Stat` over
    the survivors out of N (see the module docstring); ``[]`` groups when no replicate key is
    swept (nothing repeats)."""
    rows_in = [r for r in jobs if _row_outcome(r) is not None]
    config, reps = split_replicates(params, rows_in, lambda row, k: row[1].get(k))
    if not reps:
        return config, []
    groups: dict[str, list[Sequence[Any]]] = {}
    for row in rows_in:
        groups.setdefault(repr([str(row[1].get(k)) for k in config]), []).append(row)
    out = []
    for rows in groups.values():
        ok = [r for r in rows if _row_outcome(r)]
        keys = dict.fromkeys(k for r in ok for k in r[2])
        stats = {k: st for k in keys if (st := stat((r[2].get(k) for r in ok), len(rows))) is not None}
        out.append(ReplicateGroup({k: rows[0][1].get(k) for k in config}, [r[0] for r in ok], stats,
                                  [r[0] for r in rows if not _row_outcome(r)]))
    return config, out


def _rank_key(g: ReplicateGroup, metric: str, better: str) -> tuple[float, float]:
    st = g.stats.get(metric)
    if st is None:
        return (0.0, math.inf)
    return (-st.success_rate, -st.mean if better == "higher" else st.mean)


def rank_groups(groups: Sequence[ReplicateGroup], metric: str, better: str) -> list[ReplicateGroup]:
    """``groups`` best first by THE RULE: success rate for ``metric`` (survivors with a value out of
    N) highest first, then the survivors' mean by ``better`` (``higher`` | ``lower``); those without
    a survivor last. A configuration that fails more often ranks below every one that fails less,
    whatever its survivors' mean. Ties keep their order."""
    if better not in ("higher", "lower"):
        raise ValueError(f"no ranking by a metric whose better is {better!r}")
    return sorted(groups, key=lambda g: _rank_key(g, metric, better))


def best_group(groups: Sequence[ReplicateGroup], metric: str, better: str) -> ReplicateGroup | None:
    """The first of :func:`rank_groups`, or None with fewer than two groups, a direction of
    ``none``, no survivor with the metric, or a tie with the second (same success rate and mean)."""
    if better not in ("higher", "lower") or len(groups) < 2:
        return None
    ranked = rank_groups(groups, metric, better)
    if metric not in ranked[0].stats or _rank_key(ranked[0], metric, better) == _rank_key(ranked[1], metric, better):
        return None
    return ranked[0]


def most_reliable(groups: Sequence[ReplicateGroup], metric: str) -> list[ReplicateGroup]:
    """The groups with the highest success rate for ``metric`` among those with a survivor holding
    it: the only ones whose jobs may be a sweep's best job (the rule of the module docstring)."""
    scored = [g for g in groups if metric in g.stats]
    top = max((g.rate(metric) for g in scored), default=None)
    return [g for g in scored if g.rate(metric) == top]
