"""Statistics of a Monte Carlo table: bootstrap intervals, the interquartile mean, paired tests.

Pure functions of arrays, used by :func:`evaluate.montecarlo.summarize`. The data of one
column of the table (one metric on one joint) is a matrix of shape ``(episodes,
controllers)``: every controller ran the same scenarios, so the comparisons are paired.

Conventions
-----------
* **Bootstrap** (:func:`bootstrap_ci`): ``NaN`` marks an episode without a value (the
  controller did not complete it). The statistic is the mean over the episodes that have one.
  The episode *index* is resampled, once for every series at the same time, so all
  controllers, metrics and joints of a table see the same resampled episodes (a paired
  bootstrap). The interval is scipy's BCa by default.
* **Tests** (:func:`friedman`, :func:`wilcoxon_holm`, :func:`compare_to_best`): ``+inf`` marks
  an episode the controller did not complete. It is worse than any completed run and ties
  with the other non-completed runs, which is the ranking rule of
  :mod:`evaluate.montecarlo`: the Friedman test ranks within each episode, and in a Wilcoxon
  signed-rank test an episode only one of the pair completed is the largest difference there
  is, one neither completed is a zero difference (dropped, ``zero_method="wilcox"``).
* A result that cannot be computed is ``None`` with a ``note`` saying why; nothing here raises
  on degenerate data (one episode, one controller, identical values).

See ``docs/evaluation.md``, section "Statistics of a Monte Carlo table", for the reasoning.
"""

from __future__ import annotations

import warnings
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats
from puma_env.typing import BoolArray, FloatArray

BOOTSTRAP_BATCH_ELEMENTS = 2**20
"""Resamples are drawn in batches of about this many episode indices (8 MB of counts)."""


class Interval(NamedTuple):
    """A confidence interval, or why there is none.

    Attributes
    ----------
    low, high : float or None
        The limits; None if the interval is not available.
    note : str
        Empty, or the reason the interval is not available.
    """

    low: float | None
    high: float | None
    note: str = ""


class TestResult(NamedTuple):
    """A test's statistic and p-value, or why there is none."""

    statistic: float | None
    p_value: float | None
    note: str = ""


class Comparison(NamedTuple):
    """One controller against the best of its column.

    Attributes
    ----------
    p_value : float or None
        Two-sided Wilcoxon signed-rank p-value; None if there is no test (``note``).
    p_value_holm : float or None
        ``p_value`` adjusted by Holm's step-down over the comparisons of the column.
    significant : bool
        The difference is significant at the level asked for.
    note : str
        Empty, or why there is no test or no significance mark.
    """

    p_value: float | None
    p_value_holm: float | None
    significant: bool
    note: str = ""


def interquartile_mean(values: ArrayLike) -> float:
    """The mean of the middle half: ``scipy.stats.trim_mean(values, 0.25)``.

    ``int(0.25 n)`` values are cut from each end, so for fewer than 4 values it is the mean.

    Parameters
    ----------
    values : array_like, 1-D, non-empty

    Returns
    -------
    float

    Examples
    --------
    >>> interquartile_mean([100.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, -50.0])
    3.5
    """
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"need a non-empty 1-D array, got shape {x.shape}")
    return float(stats.trim_mean(x, 0.25))


def _index_counts(index: NDArray[np.integer], n: int) -> FloatArray:
    """How often each of ``n`` episodes occurs in each resample of episode indices.

    ``index`` has shape ``(..., m)``; the result ``(..., n)``.
    """
    index = np.asarray(index, dtype=np.intp)
    rows = index.reshape(-1, index.shape[-1])
    offsets = n * np.arange(rows.shape[0])[:, None]
    counts = np.bincount((rows + offsets).ravel(), minlength=n * rows.shape[0])
    return counts.reshape(*index.shape[:-1], n).astype(float)


def bootstrap_ci(values: ArrayLike, *, confidence: float = 0.95, n_resamples: int = 9999,
                 seed: int = 0, method: str = "BCa") -> list[Interval]:
    """Bootstrap confidence intervals of the mean of each series, resampling episodes jointly.

    Every series is resampled with the same draws of the episode index (``scipy.stats.bootstrap``
    on ``arange(n_episodes)``, with a statistic that maps a resample of indices to the mean of
    every series over it), so the intervals of a table are paired: they come from the same
    resampled sets of scenarios. A series' mean in a resample is over the drawn episodes that
    have a value (weighted by how often each is drawn).

    Parameters
    ----------
    values : array_like, shape (n_episodes,) or (n_episodes, n_series)
        ``NaN`` where a series has no value (an episode the controller did not complete).
    confidence : float
        Confidence level, in (0, 1).
    n_resamples : int
        Bootstrap resamples.
    seed : int
        Seed of the resampling (``numpy.random.default_rng(seed)``): same data, same intervals.
    method : {"BCa", "percentile", "basic"}
        ``scipy.stats.bootstrap``'s method.

    Returns
    -------
    list of Interval
        One per series. No interval (``None``, with a note) for a series with fewer than two
        values, or when in some resample it has no value at all (its mean is undefined there);
        a series whose values are all equal gets the point interval ``(x, x)``.
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    x = np.asarray(values, dtype=float)
    if x.ndim not in (1, 2):
        raise ValueError(f"values must be 1-D or 2-D, got shape {x.shape}")
    if x.ndim == 1:
        x = x[:, None]
    n, n_series = x.shape
    present = ~np.isnan(x)
    intervals: dict[int, Interval] = {}
    for s in range(n_series):
        observed = x[present[:, s], s]
        if n < 2:
            intervals[s] = Interval(None, None, "one episode")
        elif observed.size < 2:
            intervals[s] = Interval(None, None, f"{observed.size} of {n} episodes completed")
        elif np.ptp(observed) == 0.0:  # the mean of every resample that has a value
            intervals[s] = Interval(float(observed[0]), float(observed[0]))
    todo = [s for s in range(n_series) if s not in intervals]
    if todo:
        intervals.update(zip(todo, _bootstrap_means(x[:, todo], present[:, todo], confidence,
                                                    n_resamples, seed, method)))
    return [intervals[s] for s in range(n_series)]


def _bootstrap_means(x: FloatArray, present: BoolArray, confidence: float,
                     n_resamples: int, seed: int, method: str) -> list[Interval]:
    """:func:`bootstrap_ci` of series with at least two distinct values."""
    n = x.shape[0]
    filled = np.where(present, x, 0.0)
    weights = present.astype(float)

    def means(index: NDArray[np.integer], axis: int = -1) -> FloatArray:
        """The mean of every series over each resample of indices; series on axis 0."""
        counts = _index_counts(np.moveaxis(index, axis, -1), n)
        with np.errstate(invalid="ignore", divide="ignore"):
            result = (counts @ filled) / (counts @ weights)  # NaN: no value in the resample
        return np.moveaxis(result, -1, 0)

    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        # An undefined mean in some resample makes scipy warn and return NaN: reported below.
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)
        result = stats.bootstrap((np.arange(n),), means, n_resamples=n_resamples,
                                 batch=max(1, BOOTSTRAP_BATCH_ELEMENTS // n), vectorized=True,
                                 confidence_level=confidence, method=method,
                                 rng=np.random.default_rng(seed))
    low = np.atleast_1d(result.confidence_interval.low)
    high = np.atleast_1d(result.confidence_interval.high)
    undefined = np.isnan(np.atleast_2d(result.bootstrap_distribution)).sum(axis=-1)
    out = []
    for lo, hi, bad in zip(low, high, undefined):
        if bad:
            out.append(Interval(None, None, f"no completed episode in {bad} of {n_resamples} "
                                            "resamples"))
        elif np.isnan(lo) or np.isnan(hi):
            out.append(Interval(None, None, f"{method} interval undefined"))
        else:
            out.append(Interval(float(lo), float(hi)))
    return out


def stratified_bootstrap_ci(values: ArrayLike, strata: ArrayLike, *,
                            confidence: float = 0.95, n_resamples: int = 9999, seed: int = 0,
                            method: str = "BCa") -> list[Interval]:
    """Bootstrap intervals of the stratum-balanced mean of each series, resampling episodes
    within their strata, jointly for every series.

    The statistic is the mean over the strata of the mean within each stratum, so every
    stratum weighs the same whatever its size; a resample draws, in every stratum, as many of
    its episodes with replacement as it has (``scipy.stats.bootstrap`` with one sample of
    episode indices per stratum), the same draws for every series (paired, as
    :func:`bootstrap_ci`). A stratum of one episode is not resampled: it adds a constant.

    Parameters
    ----------
    values : array_like, shape (n_episodes,) or (n_episodes, n_series)
        Finite numbers (no missing values).
    strata : array_like, shape (n_episodes,)
        The stratum of each episode (any labels).
    confidence, n_resamples, seed, method
        As in :func:`bootstrap_ci`.

    Returns
    -------
    list of Interval
        One per series: no interval (``None``, with a note) when no stratum has two
        episodes; the point interval ``(x, x)`` when no resampled stratum varies.

    Examples
    --------
    >>> [i.low for i in stratified_bootstrap_ci([1.0, 1.0, 3.0, 3.0], ["a", "a", "b", "b"])]
    [2.0]
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    x = np.asarray(values, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    labels = np.asarray(strata)
    if x.ndim != 2 or labels.shape != (x.shape[0],) or x.shape[0] == 0:
        raise ValueError(f"need values (n_episodes, n_series) and strata (n_episodes,), got "
                         f"shapes {x.shape} and {labels.shape}")
    if not np.isfinite(x).all():
        raise ValueError("values must be finite")
    groups = [x[labels == label] for label in dict.fromkeys(labels.tolist())]
    fixed = np.zeros(x.shape[1]) + sum(g.mean(axis=0) for g in groups if len(g) == 1)
    varied = [g for g in groups if len(g) > 1]
    point = (fixed + sum(g.mean(axis=0) for g in varied)) / len(groups)
    if not varied:
        return [Interval(None, None, "no stratum of two episodes")] * x.shape[1]
    constant = np.all([np.ptp(g, axis=0) == 0.0 for g in varied], axis=0)
    intervals = {s: Interval(float(point[s]), float(point[s])) for s in np.flatnonzero(constant)}
    todo = np.flatnonzero(~constant)
    if todo.size:
        intervals.update(zip(todo, _stratified_means(
            [g[:, todo] for g in varied], fixed[todo],
            len(groups), confidence, n_resamples, seed, method)))
    return [intervals[s] for s in range(x.shape[1])]


def _stratified_means(varied: list[FloatArray], fixed: FloatArray, n_strata: int,
                      confidence: float, n_resamples: int, seed: int,
                      method: str) -> list[Interval]:
    """:func:`stratified_bootstrap_ci` of series that vary in some stratum."""
    n = sum(len(g) for g in varied)

    def means(*indices: NDArray[np.integer], axis: int = -1) -> FloatArray:
        total = fixed
        for group, index in zip(varied, indices):
            counts = _index_counts(np.moveaxis(index, axis, -1), len(group))
            total = total + counts @ group / len(group)
        return np.moveaxis(total / n_strata, -1, 0)

    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)  # NaN: reported below
        result = stats.bootstrap(tuple(np.arange(len(g)) for g in varied), means,
                                 n_resamples=n_resamples, vectorized=True,
                                 batch=max(1, BOOTSTRAP_BATCH_ELEMENTS // n),
                                 confidence_level=confidence, method=method,
                                 rng=np.random.default_rng(seed))
    low = np.atleast_1d(result.confidence_interval.low)
    high = np.atleast_1d(result.confidence_interval.high)
    return [Interval(None, None, f"{method} interval undefined")
            if np.isnan(lo) or np.isnan(hi) else Interval(float(lo), float(hi))
            for lo, hi in zip(low, high)]


def _paired_matrix(values: ArrayLike) -> FloatArray:
    """``values`` as a float matrix (episodes, controllers), checked: no NaN, no -inf."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"values must be (episodes, controllers), got shape {x.shape}")
    if np.isnan(x).any() or (x == -np.inf).any():
        raise ValueError("values must be numbers or +inf (a run that did not complete)")
    return x


def friedman(values: ArrayLike) -> TestResult:
    """Friedman's test that all controllers perform alike, episodes as blocks.

    ``scipy.stats.friedmanchisquare`` (tie-corrected, chi-square approximation, which scipy
    calls reliable for more than 10 episodes).

    Parameters
    ----------
    values : array_like, shape (n_episodes, n_controllers)
        Lower is better; ``+inf`` for an episode the controller did not complete.

    Returns
    -------
    TestResult
        No test (``None``) with fewer than 3 controllers or 2 episodes, or when every
        controller ties with every other in every episode.
    """
    x = _paired_matrix(values)
    n, k = x.shape
    if k < 3:
        return TestResult(None, None, f"needs at least 3 controllers, got {k}")
    if n < 2:
        return TestResult(None, None, "needs at least 2 episodes")
    if (x == x[:, :1]).all():
        return TestResult(None, None, "every controller ties in every episode")
    result = stats.friedmanchisquare(*x.T)
    return TestResult(float(result.statistic), float(result.pvalue))


def holm(p_values: ArrayLike) -> FloatArray:
    """Holm's step-down adjusted p-values (Holm 1979), in the order given.

    With the ``m`` p-values sorted, ``p_(1) <= ... <= p_(m)``, the adjusted value of the
    ``i``-th is ``max_{j <= i} min(1, (m - j + 1) p_(j))``; rejecting where it is below
    ``alpha`` controls the family-wise error rate at ``alpha``.

    Parameters
    ----------
    p_values : array_like, 1-D

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> holm([0.01, 0.04, 0.03, 0.005]).tolist()
    [0.03, 0.06, 0.06, 0.02]
    """
    p = np.asarray(p_values, dtype=float)
    if p.ndim != 1 or np.isnan(p).any() or (p < 0.0).any() or (p > 1.0).any():
        raise ValueError("p_values must be a 1-D array of numbers in [0, 1]")
    order = np.argsort(p, kind="stable")
    scaled = (p.size - np.arange(p.size)) * p[order]
    adjusted = np.empty_like(p)
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return adjusted


WILCOXON_EXACT_MAX = 50
"""Up to this many non-zero differences without ties the Wilcoxon p-value is exact."""


def _signed_rank_p(difference: FloatArray) -> TestResult:
    """Two-sided Wilcoxon signed-rank test of paired differences (``+-inf`` allowed).

    Exact without ties up to :data:`WILCOXON_EXACT_MAX` differences, else the tie-corrected
    normal approximation (scipy's exact test is wrong with ties, and its exhaustive
    permutations take seconds a test).
    """
    nonzero = difference[difference != 0.0]
    if nonzero.size == 0:
        return TestResult(None, None, "equal to the best in every episode")
    ties = np.unique(np.abs(nonzero)).size < nonzero.size
    method = "exact" if nonzero.size <= WILCOXON_EXACT_MAX and not ties else "asymptotic"
    result = stats.wilcoxon(nonzero, zero_method="wilcox", method=method)
    return TestResult(float(result.statistic), float(result.pvalue))


def wilcoxon_holm(values: ArrayLike, best: int, alpha: float = 0.05) -> list[Comparison]:
    """Each controller against ``best``: Wilcoxon signed-rank tests, Holm-corrected.

    The paired difference of an episode is ``values[:, c] - values[:, best]``, 0 where neither
    completed it (both ``+inf``); zero differences are dropped (``zero_method="wilcox"``); the
    p-value is exact for up to :data:`WILCOXON_EXACT_MAX` differences without ties, else from
    the tie-corrected normal approximation (``scipy.stats.wilcoxon``, ``method="exact"`` or
    ``"asymptotic"``). Holm's correction runs over the controllers that have a test.

    Parameters
    ----------
    values : array_like, shape (n_episodes, n_controllers)
        Lower is better; ``+inf`` for an episode the controller did not complete.
    best : int
        Column of the reference controller.
    alpha : float
        Significance level of the adjusted p-values.

    Returns
    -------
    list of Comparison
        One per controller; no test for the best itself, with a single episode, or for a
        controller equal to the best in every episode.
    """
    x = _paired_matrix(values)
    if not 0 <= best < x.shape[1]:
        raise ValueError(f"best must be a column of values, got {best}")
    tests: list[TestResult] = []
    for c in range(x.shape[1]):
        if c == best:
            tests.append(TestResult(None, None, "the best"))
            continue
        if x.shape[0] < 2:
            tests.append(TestResult(None, None, "needs at least 2 episodes"))
            continue
        both_out = np.isinf(x[:, c]) & np.isinf(x[:, best])
        difference = x[:, c] - np.where(both_out, 0.0, x[:, best])  # inf - inf: no NaN
        tests.append(_signed_rank_p(np.where(both_out, 0.0, difference)))
    tested = [c for c, t in enumerate(tests) if t.p_value is not None]
    adjusted = dict(zip(tested, holm([tests[c].p_value for c in tested])))
    return [Comparison(t.p_value, None, False, t.note) if c not in adjusted else
            Comparison(t.p_value, float(adjusted[c]), bool(adjusted[c] < alpha))
            for c, t in enumerate(tests)]


def compare_to_best(values: ArrayLike, best: int,
                    alpha: float = 0.05) -> tuple[TestResult, list[Comparison]]:
    """The tests of one column: Friedman, then Wilcoxon against the best, Holm-corrected.

    A difference is marked significant only if its Holm-adjusted p-value is below ``alpha``
    and, with three controllers or more, the Friedman test rejects at ``alpha`` too. The best
    is chosen from the same data, which makes the comparisons against it too eager under the
    hypothesis that all controllers are alike; the Friedman test, which does not depend on
    that choice, protects them (with two controllers the two-sided test is symmetric and needs
    no protection).

    Parameters
    ----------
    values : array_like, shape (n_episodes, n_controllers)
        Lower is better; ``+inf`` for an episode the controller did not complete.
    best : int
        Column of the best controller (the best mean rank).
    alpha : float
        Significance level.

    Returns
    -------
    (TestResult, list of Comparison)
        The Friedman test and one comparison per controller.
    """
    omnibus = friedman(values)
    comparisons = wilcoxon_holm(values, best, alpha)
    if len(comparisons) < 3 or (omnibus.p_value is not None and omnibus.p_value < alpha):
        return omnibus, comparisons
    why = (f"Friedman p = {omnibus.p_value:.2g} >= {alpha:g}" if omnibus.p_value is not None
           else f"Friedman test n/a: {omnibus.note}")
    return omnibus, [c._replace(significant=False, note=c.note or f"not marked: {why}")
                     for c in comparisons]


__all__ = ["Comparison", "Interval", "TestResult", "bootstrap_ci", "compare_to_best",
           "friedman", "holm", "interquartile_mean", "stratified_bootstrap_ci", "wilcoxon_holm"]
