"""Bootstrap intervals and the interquartile mean: the estimates of each series of a table.

Pure functions of arrays. :func:`bootstrap_ci` and :func:`interquartile_mean` give every cell
of a Monte Carlo table its interval and robust mean (:func:`evaluate.reporting.summary.summarize`);
:func:`stratified_bootstrap_ci` gives the interval of a leaderboard's score
(:mod:`evaluate.studies.leaderboard`). The data of one column of a table (one metric on one joint) is
a matrix of shape ``(episodes, series)``: every controller ran the same scenarios, so the
resamples are paired. The paired tests of a column are in :mod:`evaluate.scoring.significance`, which
re-exports the public names of this module.

Routine listings
----------------
Interval
    A confidence interval, or why there is none.
bootstrap_ci
    Bootstrap intervals of the mean of each series, episodes resampled jointly.
stratified_bootstrap_ci
    Bootstrap intervals of the stratum-balanced mean, episodes resampled within strata.
interquartile_mean
    The mean of the middle half.

See Also
--------
evaluate.scoring.significance : the paired tests (Friedman, Wilcoxon signed-rank, Holm).

Notes
-----
* ``NaN`` marks an episode without a value (the controller did not complete it). The
  statistic of :func:`bootstrap_ci` is the mean over the episodes that have one.
* The episode *index* is resampled, once for every series at the same time, so all
  controllers, metrics and joints of a table see the same resampled episodes (a paired
  bootstrap). The interval is scipy's BCa by default.
* A result that cannot be computed is ``None`` with a ``note`` saying why; nothing here raises
  on degenerate data (one episode, one series, identical values).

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


__all__ = ["Interval", "bootstrap_ci", "interquartile_mean", "stratified_bootstrap_ci"]
