"""Repeats over seeds (sdfrecon/records/replicates.py): mean ± std, Welch's comparison against scipy, the
replicate keys found among a sweep's parameters, and the grouping the report and service share."""
from __future__ import annotations

import math
import statistics

import pytest
from scipy import stats as sps

from sdfrecon.records.replicates import (Stat, best_group, difference, group_replicates, most_reliable, outcome,
                                         rank_groups, split_replicates, stat, t_two_sided_p)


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
    # a completed job without the metric counts in N, not in n
    assert groups[0].stats["psnr"] == Stat(25.0, 1.0, 3) and groups[1].stats["psnr"] == Stat(27.0, 0.0, 1, 2)
    assert group_replicates(jobs, ["n"]) == (["n"], [])  # no seed swept: nothing repeats


def test_outcome_of_a_job():
    assert outcome("completed") is True and outcome("completed", collapsed=True) is False
    assert [outcome(s) for s in ("failed", "interrupted", "error", "missing")] == [False] * 4
    assert outcome("running") is None  # not ended: not counted yet


def test_stat_counts_n_of_all_jobs():
    s = stat([24.0, 26.0, None], total=4)
    assert (s.n, s.total, s.success_rate, s.completed) == (2, 4, 0.5, "2 of 4 completed")
    assert s.describe("{:.1f}".format) == "25.0 ± 1.4 (2 of 4 completed)"
    assert stat([24.0, 26.0]).describe("{:.1f}".format) == "25.0 ± 1.4"  # n = N: no count shown
    assert Stat(1.0, 0.0, 2).total == 2
    with pytest.raises(ValueError):
        Stat(1.0, 0.0, 3, 2)


def collapsed_sweep():
    """Two configurations of four seeds each: ``steady`` completes all four; ``flaky`` has two fits
    collapse (recorded failed, with their floor PSNR in the summary) and its two survivors score
    higher than any of steady's; one more flaky job still runs (not counted)."""
    rows = [(j, {"m": "steady", "seed": s}, {"psnr": p}, outcome("completed"))
            for j, (s, p) in enumerate(zip(range(4), [24.0, 24.2, 23.9, 24.1]))]
    rows += [(4, {"m": "flaky", "seed": 0}, {"psnr": 27.0}, outcome("completed")),
             (5, {"m": "flaky", "seed": 1}, {"psnr": 9.0}, outcome("failed", collapsed=True)),
             (6, {"m": "flaky", "seed": 2}, {"psnr": 27.4}, outcome("completed")),
             (7, {"m": "flaky", "seed": 3}, {"psnr": 9.1}, outcome("completed", collapsed=True)),
             (8, {"m": "flaky", "seed": 4}, {}, outcome("running"))]
    return rows


def test_collapsed_jobs_count_and_the_less_reliable_configuration_never_wins():
    keys, groups = group_replicates(collapsed_sweep(), ["m", "seed"])
    steady, flaky = groups
    assert keys == ["m"] and flaky.group == {"m": "flaky"}
    assert flaky.jobs == [4, 6] and flaky.failed == [5, 7]  # the running job 8 is not counted yet
    st = flaky.stats["psnr"]
    assert (st.n, st.total, st.success_rate, st.completed) == (2, 4, 0.5, "2 of 4 completed")
    assert st.mean == pytest.approx(27.2)  # over the survivors only: the collapsed floors are not averaged in
    assert (flaky.total, flaky.success_rate, flaky.completed) == (4, 0.5, "2 of 4 completed")
    assert steady.stats["psnr"].success_rate == 1.0 and steady.completed == "4 of 4 completed"
    # ranking: success rate first, then the mean; flaky's better survivors do not make it the winner
    assert rank_groups(groups, "psnr", "higher") == [steady, flaky]
    assert best_group(groups, "psnr", "higher") is steady and most_reliable(groups, "psnr") == [steady]
    assert best_group([steady], "psnr", "higher") is None and best_group(groups, "psnr", "none") is None
    # the pairwise comparison: Welch's says beyond noise among survivors, the rule names the counts
    d = difference(steady.stats["psnr"], flaky.stats["psnr"])
    assert d.delta > 0 and d.beyond_noise is True and d.success_differs and d.more_reliable == "a"
    assert d.winner("higher") == "a" and d.winner("lower") == "a"
    assert d.verdict().startswith("unequal success: 2 of 4 completed against 4 of 4; no win by survivors")
    assert "beyond seed noise among them" in d.verdict() and not d.verdict().startswith("beyond")
    same = difference(stat([20.1, 20.4, 20.2], 4), stat([22.0, 21.6, 22.3], 4))  # 3 of 4 each: equal rates
    assert not same.success_differs and same.verdict() == "beyond seed noise" and same.winner("higher") == "b"
    assert same.winner("lower") == "a"
