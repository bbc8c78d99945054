"""Repeats over seeds (sdfrecon/replicates.py): mean ± std, Welch's comparison against scipy, the
replicate keys found among a sweep's parameters, and the grouping the report and service share."""
from __future__ import annotations

import math
import statistics

import pytest
from scipy import stats as sps

from sdfrecon.replicates import (Stat, difference, group_replicates, split_replicates, stat, t_two_sided_p)


def test_stat_is_mean_and_sample_std_of_the_finite_numbers():
    xs = [26.1, 27.4, 26.9]
    s = stat([*xs, None, float("nan"), float("inf"), True, "x"])
    assert s.n == 3 and s.mean == pytest.approx(statistics.fmean(xs)) and s.std == pytest.approx(statistics.stdev(xs))
    assert s.sem == pytest.approx(statistics.stdev(xs) / math.sqrt(3))
    assert stat([5.0]) == Stat(5.0, 0.0, 1) and stat([None, "a"]) is None


def test_two_sided_p_matches_scipy_for_fractional_df():
    for t, df in ((0.0, 2.0), (3.37, 2.22), (4.1, 2.7), (2.0, 1.0), (-2.5, 4.4), (1.96, 1e4), (12.0, 3.0), (0.3, 0.6)):
        assert t_two_sided_p(t, df) == pytest.approx(2 * sps.t.sf(abs(t), df), rel=1e-9, abs=1e-14)
    assert t_two_sided_p(float("inf"), 3.0) == 0.0
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            t_two_sided_p(1.0, bad)


@pytest.mark.parametrize("a,b", [([20.1, 20.4, 20.2], [22.0, 21.6, 22.3]),   # far apart: beyond noise
                                 ([20.1, 21.4, 20.2], [20.9, 21.6, 20.3]),   # overlapping: within
                                 ([1.0, 2.0, 3.0, 4.0], [2.0, 2.5])])         # unequal counts
def test_welch_matches_scipy(a, b):
    d = difference(stat(a), stat(b))
    ref = sps.ttest_ind(b, a, equal_var=False)
    assert d.delta == pytest.approx(statistics.fmean(b) - statistics.fmean(a))
    assert d.t == pytest.approx(ref.statistic) and d.df == pytest.approx(ref.df) and d.p == pytest.approx(ref.pvalue)
    assert d.beyond_noise == bool(ref.pvalue < 0.05)
    assert d.verdict() == ("beyond seed noise" if d.beyond_noise else "within seed noise")


def test_difference_edge_cases():
    one = difference(stat([20.0]), stat([22.0, 22.5]))
    assert one.beyond_noise is None and one.t is None and one.verdict() == "one seed: no spread"
    flat = difference(stat([20.0, 20.0]), stat([21.0, 21.0]))
    assert flat.beyond_noise is True and flat.se == 0.0  # no spread at all, different means
    same = difference(stat([20.0, 20.0]), stat([20.0, 20.0]))
    assert same.beyond_noise is False and same.delta == 0.0
    half = difference(stat([20.0, 20.0]), stat([21.0, 23.0]))  # one side without spread
    assert half.t == pytest.approx(2.0 / 1.0) and half.df == pytest.approx(1.0) and half.beyond_noise is False
    assert half.p == pytest.approx(2 * sps.t.sf(2.0, 1.0))


def test_replicate_keys_include_what_follows_the_seed():
    rows = [(0, {"d": "v", "seed": 0, "view_seed": 0, "n": 20}, {}), (1, {"d": "v", "seed": 1, "view_seed": 1, "n": 20}, {}),
            (2, {"d": "v", "seed": 0, "view_seed": 0, "n": "all"}, {}), (3, {"d": "v", "seed": 1, "view_seed": 1, "n": "all"}, {})]
    assert split_replicates(["d", "n", "seed", "view_seed"], rows, lambda r, k: r[1].get(k)) == (["d", "n"], ["seed", "view_seed"])
    assert split_replicates(["d", "n"], rows, lambda r, k: r[1].get(k)) == (["d", "n"], [])


def test_group_replicates():
    jobs = [(j, {"n": n, "seed": s}, {"psnr": p}) for j, (n, s, p) in
            enumerate([(20, 0, 24.0), (20, 1, 25.0), (20, 2, 26.0), ("all", 0, 27.0), ("all", 1, None)])]
    keys, groups = group_replicates(jobs, ["n", "seed"])
    assert keys == ["n"] and [g.group for g in groups] == [{"n": 20}, {"n": "all"}]
    assert [g.jobs for g in groups] == [[0, 1, 2], [3, 4]]
    assert groups[0].stats["psnr"] == Stat(25.0, 1.0, 3) and groups[1].stats["psnr"] == Stat(27.0, 0.0, 1)
    assert group_replicates(jobs, ["n"]) == (["n"], [])  # no seed swept: nothing repeats
