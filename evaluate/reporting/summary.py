"""The per-controller summary of a study: every metric's mean, spread, rank, interval and test.

For every controller, metric and joint (:func:`summarize`): the mean and standard deviation over
the controller's completed episodes, and its rank among the controllers.

Ranking rule
------------
Every metric is better when lower. In each episode the controllers are ranked per metric and
joint: those that completed the episode by their value, those that diverged or failed after
all of them (tied, since the integrals of a truncated run are small only because the run is
short). A controller's score in a column is its mean rank over the episodes, and the final
rank orders the scores. The ranking is paired (controllers are compared on the same scenario)
and a divergence costs a controller one bad place per episode it happens in, no more. For a
single episode it is simply "completed runs by value, then the others". Equal keys share a
rank (1, 2, 2, 4). The best value of a column is the one ranked 1 (among controllers that
completed some episode).

Means and standard deviations are over the controller's completed episodes, so in a Monte
Carlo study over scenarios of different difficulty the best-ranked controller need not show
the smallest mean. A controller that completed none is shown with the mean over the finite
parts of its runs, flagged ``partial``; one with no scored sample at all (it failed at once)
has no value.

Statistics
----------
With more than one episode every cell also gets (:mod:`evaluate.scoring.bootstrap` and
:mod:`evaluate.scoring.significance`): the interquartile mean and a bootstrap confidence interval of the mean
(BCa, over the same completed episodes as the mean; the episodes are resampled jointly for the
whole table, so every controller, metric and joint sees the same resampled scenarios), and the
paired tests of its column: Friedman across the controllers, and a Wilcoxon signed-rank test of
each controller against the column's best (rank 1; the first in row order if several tie),
Holm-corrected over the controllers. For the tests an episode a controller did not complete is
worse than any completed one and ties with the other non-completed ones, as in the ranking. A
difference is *significant* when its Holm-adjusted p-value is below ``alpha`` and, with three
controllers or more, the Friedman test rejects at ``alpha`` too
(:func:`evaluate.scoring.significance.compare_to_best`). What cannot be computed is None with a note saying
why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.stats import rankdata

from agents.registry import describe
from evaluate.running.episode import EpisodeResult
from evaluate.scoring.bootstrap import bootstrap_ci, interquartile_mean
from evaluate.scoring.metrics import METRICS
from evaluate.scoring.significance import compare_to_best

__all__ = ["Cell", "ControllerSummary", "competition_rank", "summarize"]


@dataclass(frozen=True)
class Cell:
    """One controller's value of one metric on one joint.

    Attributes
    ----------
    mean, std : float or None
        Mean and sample standard deviation (``ddof=1``; 0 for one episode) over the episodes
        used, see ``partial``; None if no episode has a value.
    rank : int
        1 = best, by the ranking rule of the module docstring.
    episode_rank : float
        The mean over the episodes of the controller's rank in each, which ``rank`` orders.
    best : bool
        Whether the rank is 1 and the controller completed some episode.
    partial : bool
        The values come from diverged or failed runs only (their finite parts).
    iqm : float or None
        Interquartile mean over the same episodes as ``mean``.
    ci_low, ci_high : float or None
        Bootstrap confidence interval of the mean over the completed episodes; None, with the
        reason in ``ci_note``, if there is none (one episode, fewer than two completed, ...).
    p_value, p_value_holm : float or None
        Wilcoxon signed-rank test against the column's best, raw and Holm-adjusted; None, with
        the reason in ``test_note``, if there is no test (the best itself, one episode, equal
        to the best in every episode).
    significant_vs_best : bool
        The difference from the best is significant (module docstring, "Statistics").
    direction_vs_best : str
        ``"better"`` or ``"worse"`` than the best, by the sign of the signed-rank sum of the
        paired differences (:attr:`evaluate.scoring.significance.Comparison.direction`); ``""``
        without a test.
    friedman_p : float or None
        The Friedman test's p-value of the column (the same in every row); None, with the
        reason in ``friedman_note``, if there is none (fewer than 3 controllers, ...).
    ci_note, test_note, friedman_note : str
        Empty, or why a value is missing or, for ``test_note``, why a difference is not
        marked.
    """

    mean: float | None
    std: float | None
    rank: int
    episode_rank: float
    best: bool
    partial: bool
    iqm: float | None = None
    ci_low: float | None = None
    ci_high: float | None = None
    p_value: float | None = None
    p_value_holm: float | None = None
    significant_vs_best: bool = False
    direction_vs_best: str = ""
    friedman_p: float | None = None
    ci_note: str = ""
    test_note: str = ""
    friedman_note: str = ""


@dataclass(frozen=True)
class ControllerSummary:
    """A controller's row of the results table.

    Attributes
    ----------
    controller : str
        Registered name.
    n_episodes, n_ok, n_diverged, n_failed : int
        Episodes run, and how they ended.
    notes : tuple of str
        The note of every episode that did not end "ok" (``"ep 3: diverged at t = ..."`` in a
        study of several episodes).
    cells : dict of str to tuple of Cell
        Metric name (a key of :data:`evaluate.scoring.metrics.METRICS`) -> one cell per joint.
    config : dict
        The controller's ``config()`` (gains), from its first episode.
    confidence, alpha : float
        Level of the cells' confidence intervals and significance level of their tests.
    """

    controller: str
    n_episodes: int
    n_ok: int
    n_diverged: int
    n_failed: int
    notes: tuple[str, ...]
    cells: dict[str, tuple[Cell, ...]]
    config: dict[str, Any]
    confidence: float = 0.95
    alpha: float = 0.05

    @property
    def label(self) -> str:
        """The row's display name: the controller's label, or what a learned model given by
        its file is (its algorithm and base law: :func:`agents.registry.describe`)."""
        return self._description[0]

    @property
    def own_gains(self) -> str:
        """What the row's gains are when the table's gain set does not say it: a learned
        model's base and base gains, as trained (``""`` for every other row)."""
        return self._description[1]

    @property
    def _description(self) -> tuple[str, str]:
        path = self.config.get("model_path")
        return describe(self.controller, "", {} if path is None else {"model_path": path})

    @property
    def status(self) -> str:
        """"ok", the single note of a one-episode study, or the counts of a larger one."""
        if self.n_ok == self.n_episodes:
            return "ok" if self.n_episodes == 1 else f"{self.n_ok}/{self.n_episodes} ok"
        if self.n_episodes == 1:
            return self.notes[0]
        return (f"{self.n_ok}/{self.n_episodes} ok, {self.n_diverged} diverged, "
                f"{self.n_failed} failed")


def competition_rank(keys: Sequence[tuple[float, ...]]) -> list[int]:
    """Rank 1 for the smallest key; equal keys share the lowest rank (1, 2, 2, 4)."""
    return [1 + sum(other < key for other in keys) for key in keys]


def summarize(results: Sequence[EpisodeResult], controllers: Sequence[str],
              metrics: Sequence[str] = tuple(METRICS), *, confidence: float = 0.95,
              n_resamples: int = 9999, seed: int = 0,
              alpha: float = 0.05) -> list[ControllerSummary]:
    """Mean, spread, rank and statistics of each metric per controller and joint; rows in
    ``controllers`` order.

    Parameters
    ----------
    results : sequence of EpisodeResult
        Every episode of the study.
    controllers : sequence of str
        The controllers to summarise, in the order of the rows.
    metrics : sequence of str
        Keys of :data:`evaluate.scoring.metrics.METRICS`.
    confidence : float
        Level of the bootstrap confidence intervals.
    n_resamples : int
        Bootstrap resamples (one set for the whole table).
    seed : int
        Seed of the bootstrap: the same results give the same table.
    alpha : float
        Significance level of the tests against the best.

    Returns
    -------
    list of ControllerSummary
    """
    unknown = set(metrics) - set(METRICS)
    if unknown:
        raise ValueError(f"unknown metric(s) {sorted(unknown)}; known: {list(METRICS)}")
    if not results:
        raise ValueError("no results to summarize")
    if not controllers:
        return []
    runs = {name: [r for r in results if r.controller == name] for name in controllers}
    scored = {name: [r.metrics for r in rs if r.metrics is not None] for name, rs in runs.items()}
    completed = {name: [r for r in rs if r.status == "ok" and r.metrics is not None]
                 for name, rs in runs.items()}
    used = {name: [r.metrics for r in completed[name]] or scored[name] for name in controllers}
    episodes = sorted({r.episode for r in results})
    done = {(r.controller, r.episode): r.metrics for rs in completed.values() for r in rs}
    n_joints = next((len(getattr(ms[0], metrics[0])) for ms in scored.values() if ms), 3)
    columns = [(metric, j) for metric in metrics for j in range(n_joints)]

    # values[c, e, k]: column c, episode e, controller k; +inf where k did not complete e.
    values = np.array([[[getattr(done[name, e], metric)[j] if (name, e) in done else np.inf
                         for name in controllers] for e in episodes] for metric, j in columns],
                      dtype=float).reshape(len(columns), len(episodes), len(controllers))
    intervals = bootstrap_ci(
        np.where(np.isfinite(values), values, np.nan).transpose(1, 0, 2).reshape(
            len(episodes), -1),
        confidence=confidence, n_resamples=n_resamples, seed=seed)

    cells: dict[str, dict[str, list[Cell]]] = {name: {m: [] for m in metrics}
                                               for name in controllers}
    for c, (metric, j) in enumerate(columns):
        # Competition ranks within each episode ("min": 1, 2, 2, 4), +inf after every value.
        episode_rank = np.mean(rankdata(values[c], method="min", axis=1), axis=0)
        ranks = competition_rank([(float(r),) for r in episode_rank])
        friedman, comparisons = compare_to_best(values[c], ranks.index(1), alpha)
        for k, name in enumerate(controllers):
            col = np.array([getattr(m, metric)[j] for m in used[name]], dtype=float)
            interval, versus_best = intervals[c * len(controllers) + k], comparisons[k]
            cells[name][metric].append(Cell(
                mean=float(np.mean(col)) if col.size else None,
                std=float(np.std(col, ddof=1)) if col.size > 1 else (0.0 if col.size else None),
                rank=ranks[k], episode_rank=float(episode_rank[k]),
                best=ranks[k] == 1 and bool(completed[name]), partial=not completed[name],
                iqm=interquartile_mean(col) if col.size else None,
                ci_low=interval.low, ci_high=interval.high,
                p_value=versus_best.p_value, p_value_holm=versus_best.p_value_holm,
                significant_vs_best=versus_best.significant,
                direction_vs_best=versus_best.direction, friedman_p=friedman.p_value,
                ci_note=interval.note, test_note=versus_best.note,
                friedman_note=friedman.note))
    return [
        ControllerSummary(
            controller=name,
            n_episodes=len(rs),
            n_ok=sum(r.status == "ok" for r in rs),
            n_diverged=sum(r.status == "diverged" for r in rs),
            n_failed=sum(r.status == "failed" for r in rs),
            notes=tuple(f"ep {r.episode}: {r.note}" if len(rs) > 1 else r.note
                        for r in rs if r.status != "ok"),
            cells={metric: tuple(c) for metric, c in cells[name].items()},
            config=next((r.config for r in rs if r.config), {}),
            confidence=confidence,
            alpha=alpha,
        )
        for name, rs in runs.items()
    ]
