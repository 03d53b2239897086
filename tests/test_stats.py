"""The statistics of Monte Carlo tables (evaluate.scoring.significance), checked against scipy and against
data whose answer is known; then their place in summarize and in the tables.

Every statistic here is deterministic (seeded), so the tolerances below are fixed numbers that
a wrong implementation (a 90 % interval, unpaired draws, a missing correction) would miss.
"""

from __future__ import annotations

import csv
import io
import json
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats as sps

from evaluate.reporting import tables
from evaluate.reporting.summary import summarize
from evaluate.running.episode import EpisodeResult
from evaluate.scoring import significance
from evaluate.scoring.bootstrap import Interval, bootstrap_ci, interquartile_mean
from evaluate.scoring.metrics import METRICS, EpisodeMetrics

FAST = 999  # resamples, for tests that do not look at the interval's accuracy


# --- interquartile mean -------------------------------------------------------------------------


def test_interquartile_mean_of_a_known_array():
    # Sorted: -50, 1, 2, 3, 4, 5, 6, 100; the middle half is 2, 3, 4, 5.
    assert interquartile_mean([100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0]) == 3.5
    assert interquartile_mean([1.0, 2.0, 9.0]) == 4.0  # int(0.75) = 0 cut: the mean
    x = np.random.default_rng(0).lognormal(size=101)
    assert interquartile_mean(x) == pytest.approx(sps.trim_mean(x, 0.25), rel=1e-15)
    with pytest.raises(ValueError):
        interquartile_mean([])


# --- bootstrap ----------------------------------------------------------------------------------


@pytest.mark.parametrize("method", ["BCa", "percentile"])
def test_bootstrap_ci_is_scipys_interval_of_the_mean(method):
    x = np.random.default_rng(1).exponential(size=30)
    ours = bootstrap_ci(x, seed=7, method=method)[0]
    theirs = sps.bootstrap((x,), np.mean, method=method, rng=np.random.default_rng(7))
    assert ours.note == ""
    assert ours.low == pytest.approx(theirs.confidence_interval.low, rel=1e-12)
    assert ours.high == pytest.approx(theirs.confidence_interval.high, rel=1e-12)


def test_bootstrap_ci_resamples_the_episodes_jointly_and_is_seeded():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(25, 3))
    joint = bootstrap_ci(x, seed=3, n_resamples=FAST)
    # Each series alone, with the same seed, meets the same resampled episodes.
    alone = [bootstrap_ci(x[:, s], seed=3, n_resamples=FAST)[0] for s in range(3)]
    for j, a in zip(joint, alone):
        assert (j.low, j.high) == pytest.approx((a.low, a.high), rel=1e-12)
    assert bootstrap_ci(x, seed=3, n_resamples=FAST) == joint
    assert bootstrap_ci(x, seed=4, n_resamples=FAST) != joint


def test_bootstrap_ci_with_missing_episodes_is_the_mean_over_the_drawn_ones_that_have_a_value():
    rng = np.random.default_rng(4)
    x = rng.lognormal(size=40)
    x[[3, 17, 30]] = np.nan  # episodes the controller did not complete
    ours = bootstrap_ci(x, seed=5)[0]
    theirs = sps.bootstrap((x,), lambda s, axis: np.nanmean(s, axis=axis), vectorized=True,
                           rng=np.random.default_rng(5))
    assert ours.low == pytest.approx(theirs.confidence_interval.low, rel=1e-12)
    assert ours.high == pytest.approx(theirs.confidence_interval.high, rel=1e-12)


def test_bootstrap_ci_covers_the_true_mean_about_95_percent_of_the_time():
    # 1000 independent samples of 100 draws of N(1, 1): the 95 % interval covers 1 in 954 of
    # them with these seeds (the binomial spread is +-7); a 90 % interval covers 895, a 99 %
    # one 982, both outside the bounds.
    x = np.random.default_rng(2025).normal(1.0, 1.0, size=(100, 1000))
    intervals = bootstrap_ci(x, seed=0, n_resamples=1999)
    low = np.array([i.low for i in intervals])
    high = np.array([i.high for i in intervals])
    coverage = np.mean((low <= 1.0) & (1.0 <= high))
    assert 0.93 <= coverage <= 0.97
    # ... and not by being wide: the normal-theory width is 2 * 1.96 / sqrt(100).
    assert np.mean(high - low) == pytest.approx(2 * 1.96 / math.sqrt(100), rel=0.05)


def test_bootstrap_ci_says_why_there_is_no_interval():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bootstrap_ci([1.0]) == [Interval(None, None, "one episode")]
        few, constant, rare = bootstrap_ci(
            [[1.0, 2.0, np.nan], [np.nan, 2.0, np.nan], [np.nan, 2.0, np.nan],
             [np.nan, 2.0, np.nan], [np.nan, 2.0, 5.0], [np.nan, 2.0, 6.0]], n_resamples=FAST)
    assert few == Interval(None, None, "1 of 6 episodes completed")
    assert constant == Interval(2.0, 2.0)  # a point: every resample has mean 2
    # Two values in six episodes: some resamples draw neither, where the mean is undefined.
    assert rare.low is None and rare.note.startswith("no completed episode in ")
    with pytest.raises(ValueError, match="confidence"):
        bootstrap_ci([1.0, 2.0], confidence=95)


@settings(max_examples=40, deadline=None)
@given(arrays(float, st.tuples(st.integers(2, 12), st.integers(1, 3)),
              elements=st.one_of(st.floats(0.0, 1e3), st.just(np.nan))))
def test_bootstrap_ci_never_fails_and_stays_within_the_data(x):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        intervals = bootstrap_ci(x, n_resamples=199)
    for s, interval in enumerate(intervals):
        values = x[~np.isnan(x[:, s]), s]
        if interval.low is None:
            assert interval.note and interval.high is None
        else:
            slack = 1e-12 * np.abs(values).max()  # a weighted mean of equal values rounds
            assert values.min() - slack <= interval.low <= interval.high <= values.max() + slack


# --- Holm ---------------------------------------------------------------------------------------


def test_holm_on_the_textbook_example():
    # Holm (1979), as in most textbooks: four hypotheses at alpha = 0.05 with p = 0.01, 0.04,
    # 0.03, 0.005. Sorted: 0.005 <= 0.05/4 rejects H4; 0.01 <= 0.05/3 rejects H1; 0.03 >
    # 0.05/2 stops, so H3 and H2 stand. Adjusted: 4 * 0.005, 3 * 0.01, max(2 * 0.03, 0.03),
    # max(1 * 0.04, 0.06).
    adjusted = significance.holm([0.01, 0.04, 0.03, 0.005])
    np.testing.assert_allclose(adjusted, [0.03, 0.06, 0.06, 0.02], rtol=1e-15)
    assert (adjusted < 0.05).tolist() == [True, False, False, True]
    np.testing.assert_allclose(significance.holm([0.3, 0.6]), [0.6, 0.6])  # capped, monotone
    assert significance.holm([0.02]).tolist() == [0.02] and significance.holm([]).size == 0
    with pytest.raises(ValueError):
        significance.holm([0.5, 1.5])


def _holm_step_down(p: list[float], alpha: float) -> set[int]:
    """The procedure as Holm states it: reject in increasing order while p_(j) <= alpha/(m-j)."""
    rejected = set()
    for j, i in enumerate(sorted(range(len(p)), key=lambda i: p[i])):
        if p[i] > alpha / (len(p) - j):
            break
        rejected.add(i)
    return rejected


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=8), st.floats(0.001, 0.2))
def test_holm_adjusted_p_values_reject_what_the_step_down_procedure_rejects(p, alpha):
    adjusted = significance.holm(p)
    assert {i for i, a in enumerate(adjusted) if a <= alpha} == _holm_step_down(p, alpha)
    assert (adjusted >= np.asarray(p)).all() and (adjusted <= 1.0).all()
    bonferroni = {i for i, x in enumerate(p) if x * len(p) <= alpha}
    assert bonferroni <= _holm_step_down(p, alpha)


# --- Friedman -----------------------------------------------------------------------------------


def test_friedman_is_scipys_and_a_non_completed_run_is_the_worst():
    rng = np.random.default_rng(6)
    x = rng.lognormal(size=(15, 4))
    result = significance.friedman(x)
    expected = sps.friedmanchisquare(*x.T)
    assert (result.statistic, result.p_value) == pytest.approx(
        (expected.statistic, expected.pvalue), rel=1e-12)
    # +inf (did not complete) ranks after every completed run, tied with the other ones.
    x[[2, 5], 1] = x[5, 3] = np.inf
    worst = np.where(np.isinf(x), 1e300, x)
    assert significance.friedman(x).p_value == pytest.approx(
        sps.friedmanchisquare(*worst.T).pvalue, rel=1e-12)


def test_friedman_says_why_there_is_no_test():
    x = np.random.default_rng(7).normal(size=(10, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert significance.friedman(x[:, :2]) == (None, None, "needs at least 3 controllers, got 2")
        assert significance.friedman(x[:, :1]).note == "needs at least 3 controllers, got 1"
        assert significance.friedman(x[:1]) == (None, None, "needs at least 2 episodes")
        tied = np.repeat(x[:, :1], 3, axis=1)
        assert significance.friedman(tied).note == "every controller ties in every episode"
        assert significance.friedman(np.full((5, 3), np.inf)).note == (
            "every controller ties in every episode")
    with pytest.raises(ValueError, match="inf"):
        significance.friedman(np.where(x > 1.0, np.nan, x))


# --- Wilcoxon against the best ------------------------------------------------------------------


def test_wilcoxon_holm_is_scipys_signed_rank_test_holm_corrected():
    rng = np.random.default_rng(8)
    x = rng.lognormal(size=(30, 4)) + np.array([0.0, 0.1, 0.5, 1.0])
    comparisons = significance.wilcoxon_holm(x, best=0)
    raw = [sps.wilcoxon(x[:, c], x[:, 0]).pvalue for c in (1, 2, 3)]
    assert comparisons[0] == (None, None, False, "the best", "")
    assert [c.p_value for c in comparisons[1:]] == pytest.approx(raw, rel=1e-12)
    assert [c.p_value_holm for c in comparisons[1:]] == pytest.approx(significance.holm(raw).tolist())
    assert [c.significant for c in comparisons[1:]] == [a < 0.05 for a in significance.holm(raw)]


def test_two_identical_controllers_are_never_significantly_different():
    x = np.random.default_rng(9).lognormal(size=(40, 1))
    x[[4, 9], 0] = np.inf
    comparisons = significance.wilcoxon_holm(np.hstack([x, x]), best=0)
    assert comparisons[1] == (None, None, False, "equal to the best in every episode", "")


def test_a_row_that_beats_the_best_ranked_one_in_most_episodes_is_marked_better():
    """The best is the best mean rank; the signed-rank test weighs the sizes of the
    differences, so a row can be significantly *better* than it: it must say so."""
    rng = np.random.default_rng(3)
    best = rng.lognormal(size=64)
    # 30 % lower cost in 48 of 64 episodes, 5 % higher in the other 16
    challenger = best * np.where(np.arange(64) < 48, 0.7, 1.05)
    comparisons = significance.wilcoxon_holm(np.column_stack([best, challenger]), best=0)
    assert comparisons[1].significant and comparisons[1].direction == "better"
    assert comparisons[1].mark() == "better*"
    worse = significance.wilcoxon_holm(np.column_stack([challenger, best]), best=0)[1]
    assert worse.direction == "worse" and worse.mark() == "worse*"
    # the direction is the sign of R+ - R- of (row - best)
    d = challenger - best
    ranks = sps.rankdata(np.abs(d))
    assert ranks[d > 0].sum() < ranks[d < 0].sum()


@settings(max_examples=60, deadline=None)
@given(arrays(float, st.tuples(st.integers(1, 30), st.integers(1, 4)),
              elements=st.one_of(st.floats(0.0, 1e6), st.just(np.inf))),
       st.integers(0, 3))
def test_a_copy_of_any_controller_is_never_significantly_different_from_it(x, best):
    best = best % x.shape[1]
    copied = np.hstack([x, x[:, [best]]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _, comparisons = significance.compare_to_best(copied, best)
    assert not comparisons[-1].significant and comparisons[-1].p_value is None
    assert len(comparisons) == x.shape[1] + 1 and not comparisons[best].significant


@pytest.mark.parametrize("n, significant", [(5, False), (6, True), (10, True)])
def test_a_controller_better_on_every_episode_is_significant_with_six_episodes_or_more(
        n, significant):
    # All n differences positive: the exact two-sided p-value is 2 / 2**n, 0.0625 for 5
    # episodes, 0.03125 for 6.
    rng = np.random.default_rng(n)
    worse = rng.lognormal(size=n)
    x = np.column_stack([worse - rng.uniform(0.01, 0.5, size=n), worse])
    comparison = significance.wilcoxon_holm(x, best=0)[1]
    assert comparison.p_value == pytest.approx(2.0 / 2**n, rel=1e-12)
    assert comparison.significant is significant


def test_divergence_is_the_largest_difference_and_a_double_divergence_no_difference():
    rng = np.random.default_rng(10)
    best = rng.lognormal(size=12)
    other = best + rng.normal(0.0, 0.2, size=12)
    other[[1, 4]] = np.inf           # only the other diverged: it lost by the most there is
    best[7] = other[7] = np.inf      # both diverged: nothing to compare, dropped
    p_value = significance.wilcoxon_holm(np.column_stack([best, other]), best=0)[1].p_value
    d = np.delete(other - np.where(np.isinf(best), 0.0, best), 7)
    d[np.isinf(d)] = 1e6  # larger than any finite difference: the same ranks
    # Two tied divergences: the tie-corrected normal approximation.
    assert p_value == pytest.approx(sps.wilcoxon(d, method="asymptotic").pvalue, rel=1e-12)


def test_wilcoxon_holm_edge_cases_do_not_fail():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert significance.wilcoxon_holm([[1.0]], best=0) == [(None, None, False, "the best", "")]
        one_episode = significance.wilcoxon_holm([[1.0, 2.0, 3.0]], best=0)
        assert [c.note for c in one_episode[1:]] == ["needs at least 2 episodes"] * 2
        same = significance.wilcoxon_holm(np.ones((8, 3)), best=1)
        assert [c.note for c in same] == ["equal to the best in every episode", "the best",
                                          "equal to the best in every episode"]
    with pytest.raises(ValueError, match="best"):
        significance.wilcoxon_holm(np.ones((4, 2)), best=2)


def test_differences_are_marked_only_when_the_friedman_test_rejects_too():
    # Eight episodes, three controllers. A beats B in every episode (Wilcoxon p = 2/2**8); C
    # is first in half the episodes and last in the other half. Rank sums 12, 20, 16: Friedman
    # chi2 = 12 / (8 * 3 * 4) * (144 + 400 + 256) - 3 * 8 * 4 = 4, p = exp(-2).
    a = np.linspace(1.0, 2.0, 8)
    c = np.where(np.arange(8) < 4, a - 0.5, a + 5.0)
    x = np.column_stack([a, a + 0.1, c])
    friedman, comparisons = significance.compare_to_best(x, best=0)
    assert friedman.p_value == pytest.approx(math.exp(-2.0), rel=1e-12)
    assert comparisons[1].p_value_holm < 0.05 and not comparisons[1].significant
    assert comparisons[1].note == "not marked: Friedman p = 0.14 >= 0.05"
    # With two controllers there is no Friedman test and nothing to protect.
    _, two = significance.compare_to_best(x[:, :2], best=0)
    assert two[1].significant and two[1].note == ""


# --- in summarize and in the tables -------------------------------------------------------------


def episode(controller: str, i: int, value: float, status: str = "ok") -> EpisodeResult:
    """An episode whose every metric is (value, 2 value, 3 value) on joints 1-3."""
    values = (value, 2.0 * value, 3.0 * value)
    return EpisodeResult(controller, i, status,
                         EpisodeMetrics(**{m: values for m in METRICS}, faults=(), t_start=0.0,
                                        t_end=1.0, settle_threshold=0.01), 1.0)


def study(n: int = 12) -> list[EpisodeResult]:
    """steady: 1.0 +- noise everywhere; twin: the same values; fragile: 100 times smaller but
    diverged in 10 of 12 episodes; slow: 1.5 times steady's values, worse in every episode."""
    noise = np.random.default_rng(11).uniform(-0.2, 0.2, size=n)
    results = []
    for i, e in enumerate(noise):
        results += [episode("steady", i, 1.0 + e), episode("twin", i, 1.0 + e),
                    episode("fragile", i, 0.01 + 0.01 * e, "ok" if i < 2 else "diverged"),
                    episode("slow", i, 1.5 * (1.0 + e))]
    return results


NAMES = ["steady", "twin", "fragile", "slow"]


def test_summarize_fills_the_statistics_of_every_cell():
    rows = {s.controller: s for s in summarize(study(), NAMES)}
    steady, twin, fragile, slow = (rows[n].cells["iae"][0] for n in NAMES)
    assert steady.best and steady.test_note == "the best" and steady.p_value is None
    # The twin has the same values: never significant.
    assert twin.rank == 1 and not twin.significant_vs_best
    assert twin.test_note == "equal to the best in every episode"
    assert (twin.ci_low, twin.ci_high) == (steady.ci_low, steady.ci_high)  # same draws
    # Small values, but diverged in 10 of 12 episodes: ranked by the ranking rule, worse.
    assert fragile.mean < 0.012 and fragile.rank == 4
    assert fragile.significant_vs_best and fragile.p_value_holm < 0.05
    assert slow.significant_vs_best and slow.p_value == pytest.approx(2.0 / 2**12)
    assert steady.ci_low < steady.mean < steady.ci_high
    assert steady.iqm == pytest.approx(interquartile_mean(
        [r.metrics.iae[0] for r in study() if r.controller == "steady"]))
    assert steady.friedman_p == fragile.friedman_p < 1e-3 and steady.friedman_note == ""
    # 2 of 12 completed: some resamples draw neither.
    assert fragile.ci_low is None and fragile.ci_note.startswith("no completed episode in ")
    assert rows["steady"].confidence == 0.95 and rows["steady"].alpha == 0.05


def test_summarize_statistics_are_seeded_and_their_levels_are_arguments():
    results = study()
    first = summarize(results, NAMES, n_resamples=FAST)
    assert summarize(results, NAMES, n_resamples=FAST) == first
    other = summarize(results, NAMES, n_resamples=FAST, seed=1)
    assert other[0].cells["iae"][0].ci_low != first[0].cells["iae"][0].ci_low
    assert other[0].cells["iae"][0].p_value_holm == first[0].cells["iae"][0].p_value_holm
    wide = summarize(results, NAMES, n_resamples=FAST, confidence=0.99)[0]
    narrow = first[0].cells["iae"][0]
    assert wide.cells["iae"][0].ci_low < narrow.ci_low < narrow.ci_high < wide.cells["iae"][
        0].ci_high
    strict = summarize(results, NAMES, n_resamples=FAST, alpha=1e-6)
    assert not any(c.significant_vs_best for s in strict for c in s.cells["iae"])


def test_summarize_of_one_episode_or_one_controller_says_why_there_are_no_statistics():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        single = summarize([episode("a", 0, 1.0), episode("b", 0, 2.0)], ["a", "b"])
        alone = summarize(study(), ["steady"])[0].cells["ise"][1]
    cell = single[1].cells["iae"][0]
    assert cell.iqm == 2.0 and cell.ci_low is None and cell.ci_note == "one episode"
    assert cell.test_note == "needs at least 2 episodes" and not cell.significant_vs_best
    assert alone.ci_low is not None and alone.test_note == "the best"
    assert alone.friedman_note == "needs at least 3 controllers, got 1"


def test_markdown_monte_carlo_table_has_intervals_marks_legend_and_friedman_row():
    text = tables.to_markdown(summarize(study(), NAMES),
                              context={"scenario": "test", "episodes": 12})
    assert "mean [95 % CI] over episodes" in text
    assert "* is significantly worse than the best of its column at 5 % (Wilcoxon signed-rank" in text
    rows: dict[str, str] = {}
    for line in text.splitlines():  # the first block: its rows are the first ones so named
        if line.startswith("| "):
            rows.setdefault(line.split(" | ")[0], line)
    assert rows["| steady"].count("**") == 2 * 6 and "*" not in rows["| steady"].replace("**", "")
    assert rows["| twin"].count("] |") == 6 and "]*" not in rows["| twin"]
    assert rows["| slow"].count("]*") == 6
    assert rows["| fragile"].count("[n/a]*") == 6  # no interval, significantly worse
    assert rows["| Friedman p"].count(" | ") == 7
    assert "- 95 % CI of fragile, every column: no completed episode in " in text


def test_csv_json_and_latex_carry_the_statistics():
    summaries = summarize(study(), NAMES, n_resamples=FAST)
    rows = list(csv.DictReader(io.StringIO(tables.to_csv(summaries))))
    assert set(tables.STATISTICS) <= set(rows[0])
    steady = next(r for r in rows if r["controller"] == "steady")
    assert float(steady["ci_low"]) < float(steady["mean"]) < float(steady["ci_high"])
    assert steady["significant_vs_best"] == "false" and steady["p_value"] == ""
    fragile = next(r for r in rows if r["controller"] == "fragile")
    assert fragile["significant_vs_best"] == "true" and fragile["ci_low"] == ""
    data = json.loads(tables.to_json(summaries))
    assert data["statistics"] == {"confidence": 0.95, "alpha": 0.05}
    cell = data["controllers"][2]["metrics"]["iae"][0]
    assert cell["ci_low"] is None and cell["significant_vs_best"] is True
    assert cell["ci_note"].startswith("no completed episode")
    latex = tables.to_latex(summaries)
    assert latex.count(r"]$^{*}$") == 2 * 12 and r"Friedman $p$ &" in latex
    assert latex.count(r"\begin{") == latex.count(r"\end{") == 2


def test_single_episode_tables_show_no_statistics():
    summaries = summarize([episode("a", 0, 1.0), episode("b", 0, 2.0)], ["a", "b"])
    for text in (tables.to_markdown(summaries), tables.to_latex(summaries)):
        assert "[" not in text.replace("[38]", "") and "Friedman" not in text
        assert "Not computed" not in text
