"""Statistics over the training runs (seeds) of learned agents, as Agarwal et al. (2021) advise.

A configuration's results form a matrix of shape ``(runs, tasks)``: one score per seed and
task (lower is better, as every cost here). The interquartile mean pools all runs and tasks;
the probability of improvement of X over Y is the mean over tasks of P(X < Y) for a run of
each; the performance profile is, at each threshold, the fraction of runs at or below it
averaged over tasks; all get stratified bootstrap intervals, the runs resampled within each
task. Agarwal,
Schwarzer, Castro, Courville and Bellemare, "Deep reinforcement learning at the edge of the
statistical precipice", NeurIPS 2021; the reasoning in ``docs/rl.md``.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from numpy.typing import ArrayLike

from evaluate.scoring.bootstrap import Interval, interquartile_mean
from puma_env.typing import FloatArray

__all__ = ["improvement_probability", "iqm_interval", "performance_profile",
           "stratified_run_bootstrap"]


def _runs_by_tasks(name: str, values: ArrayLike) -> FloatArray:
    x = np.asarray(values, dtype=float)
    x = x[:, None] if x.ndim == 1 else x
    if x.ndim != 2 or x.shape[0] == 0 or not np.isfinite(x).all():
        raise ValueError(f"{name} must be finite scores of shape (runs, tasks), got shape "
                         f"{np.shape(values)}")
    return x


def stratified_run_bootstrap(statistic: Callable[..., float], samples: list[FloatArray], *,
                             confidence: float = 0.95, n_resamples: int = 2000,
                             seed: int = 0) -> Interval:
    """Percentile interval of ``statistic(*samples)``, each sample's runs resampled with
    replacement within every task (column), independently per sample and per task.

    A sample with one run is held fixed (a deterministic controller: nothing to resample).
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if all(len(s) < 2 for s in samples):
        return Interval(None, None, "one run: no interval")
    rng = np.random.default_rng(seed)
    values = np.empty(n_resamples)
    for b in range(n_resamples):
        drawn = []
        for s in samples:
            if len(s) < 2:
                drawn.append(s)
                continue
            rows = rng.integers(0, len(s), size=s.shape)  # per task, its own runs
            drawn.append(np.take_along_axis(s, rows, axis=0))
        values[b] = statistic(*drawn)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(values, [tail, 100.0 - tail])
    return Interval(float(low), float(high), "")


def iqm_interval(scores: ArrayLike, *, confidence: float = 0.95, n_resamples: int = 2000,
                 seed: int = 0) -> tuple[float, Interval]:
    """The interquartile mean of all runs and tasks, and its stratified bootstrap interval.

    Examples
    --------
    >>> iqm, ci = iqm_interval([[1.0], [2.0], [3.0], [4.0]])
    >>> iqm
    2.5
    """
    x = _runs_by_tasks("scores", scores)
    interval = stratified_run_bootstrap(lambda s: interquartile_mean(s.ravel()), [x],
                                        confidence=confidence, n_resamples=n_resamples,
                                        seed=seed)
    return interquartile_mean(x.ravel()), interval


def _improvement(x: FloatArray, y: FloatArray) -> float:
    """Mean over tasks of P(X < Y) + P(X = Y) / 2 (the Mann-Whitney U over n_x n_y)."""
    less = (x[:, None, :] < y[None, :, :]).mean(axis=(0, 1))
    ties = (x[:, None, :] == y[None, :, :]).mean(axis=(0, 1))
    return float(np.mean(less + 0.5 * ties))


def improvement_probability(x: ArrayLike, y: ArrayLike, *, confidence: float = 0.95,
                            n_resamples: int = 2000, seed: int = 0) -> tuple[float, Interval]:
    """P(X improves on Y): for a run of each, the chance that X's cost on a task is the lower
    (ties count half), averaged over the tasks; with its stratified bootstrap interval.

    Parameters
    ----------
    x, y : array_like, shape (runs, tasks)
        Costs of the two configurations on the same tasks (y may be one run: a deterministic
        controller).

    Examples
    --------
    >>> p, _ = improvement_probability([[1.0, 5.0], [2.0, 6.0]], [[3.0, 4.0]])
    >>> p
    0.5
    """
    a, b = _runs_by_tasks("x", x), _runs_by_tasks("y", y)
    if a.shape[1] != b.shape[1]:
        raise ValueError(f"x and y need the same tasks, got {a.shape[1]} and {b.shape[1]}")
    interval = stratified_run_bootstrap(_improvement, [a, b], confidence=confidence,
                                        n_resamples=n_resamples, seed=seed)
    return _improvement(a, b), interval


def _profile_at(x: FloatArray, threshold: float) -> float:
    return float(np.mean(x <= threshold))  # runs per task are equal: the mean over tasks


def performance_profile(costs: ArrayLike, thresholds: ArrayLike, *, confidence: float = 0.95,
                        n_resamples: int = 2000, seed: int = 0
                        ) -> tuple[FloatArray, list[Interval]]:
    """The performance profile of costs: at each threshold, the fraction of runs whose cost
    is at or below it, averaged over tasks (Agarwal et al.'s run-score distribution, lower
    being better here); with a stratified bootstrap interval at each threshold.

    Parameters
    ----------
    costs : array_like, shape (runs, tasks)
        For instance each run's family score over its base law's (a ratio: 1 is a tie).
    thresholds : array_like, shape (m,)

    Examples
    --------
    >>> fraction, _ = performance_profile([[0.5, 2.0], [1.0, 1.0]], [1.0])
    >>> float(fraction[0])
    0.75
    """
    x = _runs_by_tasks("costs", costs)
    taus = np.asarray(thresholds, dtype=float).ravel()
    fraction = np.array([_profile_at(x, t) for t in taus])
    intervals = [stratified_run_bootstrap(lambda s, t=t: _profile_at(s, t), [x],
                                          confidence=confidence, n_resamples=n_resamples,
                                          seed=seed) for t in taus]
    return fraction, intervals
