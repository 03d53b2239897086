"""The leaderboard of a benchmark suite (:mod:`puma_env.episodes.suites`): scores, intervals, ranks.

``puma-eval --suite NAME`` runs every episode of the suite for every row (a controller with a
gain set) and scores each row in three steps (``docs/leaderboard.md``, "The score"):

1. **episode cost**: :func:`evaluate.scoring.cost.episode_cost`, the summed IAE over joints 1-3
   (rad s) of the episode's finite part, plus, for a lost (diverged or failed) episode, the
   penalty ``3 x 4 pi rad x (time lost + 1 s)``: the cost that ``puma-tune`` minimizes;
2. **family score**: the geometric mean of the costs of the family's episodes;
3. **score**: the geometric mean of the family scores, so that every family weighs the same
   whatever its number of episodes.

Lower is better. The 95 % interval of the score is a BCa bootstrap over episodes, stratified by
family and paired across the rows (:func:`evaluate.scoring.bootstrap.stratified_bootstrap_ci` of the
family-balanced mean log cost, whose exponential is the score). The rows are ranked by score;
each is compared with the best by a Wilcoxon signed-rank test on the per-episode log costs
(the ratio of the two costs in each episode), Holm-corrected over the rows and protected by a
Friedman test (:func:`evaluate.scoring.significance.compare_to_best`).

A leaderboard is a JSON document (:func:`document`, schema
``evaluate/schemas/leaderboard-v1.json``, :func:`schema`) with the suite's name, version and
checksum, the package version, and per row the gains, every episode's cost and status, the
family scores and the score with its interval; :func:`markdown` renders one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.registry import describe
from evaluate.reporting.cells import plural
from evaluate.reporting.summary import competition_rank
from evaluate.running.episode import EpisodeResult, EpisodeTask
from evaluate.scoring import bootstrap, significance
from evaluate.scoring.cost import LOST_ERROR, LOST_MARGIN, episode_cost
from puma_env.episodes.scenario import Scenario

__all__ = ["BOOTSTRAP_SEED", "CONFIDENCE", "COST_FLOOR", "FORMAT", "RESAMPLES", "Row",
           "SCHEMA_PATH", "SCHEMA_VERSION", "SCORE_DEFINITION", "STATISTICS_DEFINITION",
           "Scores", "document", "episode_costs", "findings_markdown", "markdown", "schema",
           "score", "suite_tasks", "versus_text"]

FORMAT = "puma-faulty leaderboard"
SCHEMA_VERSION = 1
SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schemas" / "leaderboard-v1.json"
#: Episode costs below this (rad s) count as this: a perfect episode would make a geometric
#: mean 0 whatever the others.
COST_FLOOR = 1e-9
#: The interval's level, and the bootstrap's resamples and seed (the same costs always give
#: the same intervals).
CONFIDENCE, RESAMPLES, BOOTSTRAP_SEED = 0.95, 9999, 0
SCORE_DEFINITION = (
    "Episode cost: the summed IAE over joints 1-3 (rad s), plus for a lost (diverged or failed) "
    f"episode 3 x {LOST_ERROR:.4g} rad x (time lost + {LOST_MARGIN:g} s) (evaluate.scoring.cost."
    "episode_cost, the cost puma-tune minimizes). Family score: the geometric mean of its "
    "episodes' costs. Score: the geometric mean of the family scores (every family weighs the "
    "same). Lower is better.")
STATISTICS_DEFINITION = (
    "[low, high]: 95 % BCa bootstrap interval of the score, episodes resampled within their "
    "family, jointly for every row. vs best: Wilcoxon signed-rank test of the per-episode log "
    "costs against the best row, Holm-corrected over the rows; worse* / better* = significantly "
    "worse / better than the best row at 5 % (and the Friedman test across the rows rejects), "
    "by the sign of the signed-rank sum of the paired differences; n.s. = not significant.")


@dataclass(frozen=True)
class Row:
    """One row of a leaderboard: a controller with a gain set.

    Attributes
    ----------
    controller : str
        Registered name.
    gains : str
        The gain set's name: ``"default"``, a shipped set (``"tuned"``) or a file's stem, with
        ``"+set"`` when ``--set`` changed some gains.
    policy_kwargs : dict
        Keyword arguments of :func:`agents.registry.make` (the gains, SAC's model path).
    """

    controller: str
    gains: str = "default"
    policy_kwargs: dict[str, Any] = field(default_factory=dict)


def suite_tasks(episodes: Sequence[tuple[str, Scenario, int]], rows: Sequence[Row], *,
                imports: Sequence[str] = ()) -> list[EpisodeTask]:
    """Every row on every episode: task ``i * len(rows) + r`` is row ``r`` on episode ``i``."""
    return [EpisodeTask(controller=row.controller, scenario=scenario, seed=seed, episode=i,
                        policy_kwargs=row.policy_kwargs, imports=tuple(imports))
            for i, (_, scenario, seed) in enumerate(episodes) for row in rows]


def episode_costs(results: Sequence[EpisodeResult], durations: Sequence[float],
                  n_rows: int) -> np.ndarray:
    """The cost matrix (episodes, rows) of :func:`suite_tasks`' results, floored at
    :data:`COST_FLOOR`."""
    costs = [max(episode_cost(r, durations[k // n_rows]), COST_FLOOR)
             for k, r in enumerate(results)]
    return np.asarray(costs, dtype=float).reshape(len(durations), n_rows)


@dataclass(frozen=True)
class Scores:
    """What :func:`score` computes for every row (arrays over the rows, in row order).

    Attributes
    ----------
    families : tuple of str
        The family names, in suite order.
    family_scores : numpy.ndarray, shape (rows, families)
    score, ci_low, ci_high : numpy.ndarray, shape (rows,)
        The score and its interval (NaN where there is none, ``ci_note`` says why).
    ci_note : tuple of str
    rank : list of int
        Competition rank by score (1 = best; ties share).
    best : int
        The row ranked first (the first of them in row order if several tie).
    friedman : evaluate.scoring.significance.TestResult
    comparisons : list of evaluate.scoring.significance.Comparison
        Each row against the best.
    """

    families: tuple[str, ...]
    family_scores: np.ndarray
    score: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    ci_note: tuple[str, ...]
    rank: list[int]
    best: int
    friedman: significance.TestResult
    comparisons: list[significance.Comparison]


def score(costs: Any, families: Sequence[str], *, confidence: float = CONFIDENCE,
          n_resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED,
          alpha: float = 0.05) -> Scores:
    """Family scores, scores, intervals, ranks and tests of a cost matrix.

    Parameters
    ----------
    costs : array_like, shape (episodes, rows)
        Positive episode costs (:func:`episode_costs`).
    families : sequence of str, length episodes
        The family of each episode.
    confidence, n_resamples, seed
        Of the bootstrap (seeded: the same costs give the same intervals).
    alpha : float
        Level of the tests.

    Examples
    --------
    >>> s = score([[1.0, 2.0], [4.0, 2.0], [8.0, 2.0]], ["a", "a", "b"])
    >>> s.family_scores.round(12).tolist(), s.score.round(12).tolist()
    ([[2.0, 8.0], [2.0, 2.0]], [4.0, 2.0])
    """
    c = np.asarray(costs, dtype=float)
    labels = np.asarray(families)
    if c.ndim != 2 or labels.shape != (c.shape[0],):
        raise ValueError(f"need costs (episodes, rows) and one family per episode, got shapes "
                         f"{c.shape} and {labels.shape}")
    if not (np.isfinite(c).all() and (c > 0).all()):
        raise ValueError("costs must be positive and finite")
    names = tuple(dict.fromkeys(labels.tolist()))
    logs = np.log(c)
    family_logs = np.array([logs[labels == name].mean(axis=0) for name in names]).T
    score_logs = family_logs.mean(axis=1)
    intervals = bootstrap.stratified_bootstrap_ci(logs, labels, confidence=confidence,
                                              n_resamples=n_resamples, seed=seed)
    rank = competition_rank([(float(x),) for x in score_logs])
    best = rank.index(1)
    friedman, comparisons = significance.compare_to_best(logs, best, alpha)
    nan = float("nan")
    return Scores(
        families=names, family_scores=np.exp(family_logs), score=np.exp(score_logs),
        ci_low=np.array([nan if i.low is None else math.exp(i.low) for i in intervals]),
        ci_high=np.array([nan if i.high is None else math.exp(i.high) for i in intervals]),
        ci_note=tuple(i.note for i in intervals), rank=rank, best=best, friedman=friedman,
        comparisons=comparisons)


def _number(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def document(suite: Mapping[str, Any], rows: Sequence[Row], configs: Sequence[dict[str, Any]],
             episodes: Sequence[tuple[str, Scenario, int]], results: Sequence[EpisodeResult],
             *, run: Mapping[str, Any], alpha: float = 0.05) -> dict[str, Any]:
    """The leaderboard as a JSON-ready document (schema: :data:`SCHEMA_PATH`).

    Parameters
    ----------
    suite : mapping
        ``name``, ``version``, ``sha256``, ``complete`` and ``duration_s`` (the ``--duration``
        cut, or None) of the suite run.
    rows : sequence of Row
    configs : sequence of dict
        Each row's ``config()`` (gains and period).
    episodes : sequence of (family, Scenario, seed)
        The episodes as run.
    results : sequence of EpisodeResult
        In :func:`suite_tasks` order.
    run : mapping
        ``command``, ``package`` (name, version, git commit, versions) and ``wall_time_s``.
    """
    families = [family for family, _, _ in episodes]
    costs = episode_costs(results, [s.duration for _, s, _ in episodes], len(rows))
    scores = score(costs, families, alpha=alpha)
    entries = []
    for r, row in enumerate(rows):
        own = results[r::len(rows)]
        lost = [res.status != "ok" for res in own]
        comparison = scores.comparisons[r]
        shown, gains = describe(row.controller, row.gains, row.policy_kwargs)
        entries.append({
            "rank": scores.rank[r], "controller": row.controller, "label": shown,
            "gains": gains, "config": configs[r],
            "score": float(scores.score[r]), "ci_low": _number(scores.ci_low[r]),
            "ci_high": _number(scores.ci_high[r]), "ci_note": scores.ci_note[r],
            "lost": int(sum(lost)),
            "families": {name: {"score": float(scores.family_scores[r, f]),
                                "episodes": families.count(name),
                                "lost": int(sum(x for x, fam in zip(lost, families)
                                                if fam == name))}
                         for f, name in enumerate(scores.families)},
            "vs_best": {"best": r == scores.best, "p_value": comparison.p_value,
                        "p_value_holm": comparison.p_value_holm,
                        "significant": comparison.significant, "note": comparison.note,
                        "direction": comparison.direction},
            "episodes": [{"index": i, "family": families[i], "scenario": episodes[i][1].name,
                          "seed": episodes[i][2], "status": res.status,
                          "cost": float(costs[i, r]), "end_time": res.end_time,
                          "error": res.error} for i, res in enumerate(own)],
        })
    order = sorted(range(len(rows)), key=lambda r: (scores.rank[r], r))
    return {
        "format": FORMAT, "schema_version": SCHEMA_VERSION,
        "suite": {**suite, "episodes": len(episodes),
                  "families": [{"name": n, "episodes": families.count(n)}
                               for n in scores.families]},
        "scoring": {"definition": SCORE_DEFINITION, "unit": "rad s",
                    "cost_floor": COST_FLOOR, "confidence": CONFIDENCE,
                    "bootstrap": {"method": "BCa", "resamples": RESAMPLES,
                                  "seed": BOOTSTRAP_SEED, "stratified_by": "family"},
                    "test": "Wilcoxon signed-rank on log costs vs the best, Holm, Friedman",
                    "alpha": alpha},
        "friedman": {"statistic": scores.friedman.statistic,
                     "p_value": scores.friedman.p_value, "note": scores.friedman.note},
        **run,
        "entries": [entries[r] for r in order],
    }


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4g}"


def versus_text(versus: Mapping[str, Any]) -> str:
    """An entry's comparison with the best row (its ``vs_best``) in words: ``best``,
    ``worse* (p_Holm = ...)``, ``n.s. (p_Holm = ...)`` or why there is no test.

    Examples
    --------
    >>> versus_text({"best": False, "p_value_holm": 3.7e-07, "significant": True,
    ...              "direction": "worse", "note": ""})
    'worse* (p_Holm = 3.7e-07)'
    """
    if versus["best"]:
        return "best"
    if versus["p_value_holm"] is None:
        return versus["note"] or "-"
    # A file written before the direction was recorded has none: the mark alone.
    mark = f"{versus.get('direction', '')}*" if versus["significant"] else "n.s."
    return f"{mark} (p_Holm = {versus['p_value_holm']:.2g})"


def markdown(board: Mapping[str, Any]) -> str:
    """The leaderboard table of a :func:`document`: per row its rank, score with interval,
    episodes lost, score per family (with its losses) and comparison with the best."""
    suite = board["suite"]
    families = [f["name"] for f in suite["families"]]
    lines = [f"Leaderboard of suite {suite['name']} (version {suite['version']}, "
             f"{suite['episodes']} episodes, sha256 {suite['sha256'][:12]}...). Lower is "
             "better."]
    if not suite["complete"]:
        lines += ["", f"**Not the released suite: episodes cut to {suite['duration_s']:g} s "
                      "(--duration); not comparable with other leaderboards.**"]
    sizes = {f["name"]: f["episodes"] for f in suite["families"]}
    lines += ["", "| Rank | Controller | Gains | Score [95 % CI] | Lost | "
              + " | ".join(f"{name} ({sizes[name]})" for name in families) + " | vs best |",
              "| ---: | --- | --- | --- | ---: | " + " | ".join("---:" for _ in families)
              + " | --- |"]
    for entry in board["entries"]:
        ci = (f"[{_fmt(entry['ci_low'])}, {_fmt(entry['ci_high'])}]"
              if entry["ci_low"] is not None else f"({entry['ci_note']})")
        cells = []
        for name in families:
            family = entry["families"][name]
            cells.append(_fmt(family["score"])
                         + (f" ({family['lost']} lost)" if family["lost"] else ""))
        lines.append(f"| {entry['rank']} | {entry['label']} | {entry['gains']} | "
                     f"{_fmt(entry['score'])} {ci} | {entry['lost']} | "
                     + " | ".join(cells) + f" | {versus_text(entry['vs_best'])} |")
    friedman = board["friedman"]
    friedman_text = (f"p = {friedman['p_value']:.2g}" if friedman["p_value"] is not None
                     else friedman["note"])
    lines += ["", board["scoring"]["definition"], "", STATISTICS_DEFINITION
              + f" Friedman test across the {plural(len(board['entries']), 'row')}: "
              f"{friedman_text}."]
    return "\n".join(lines) + "\n"


def schema() -> dict[str, Any]:
    """The JSON Schema of a leaderboard document (draft 2020-12)."""
    return json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))


def _row(entry: Mapping[str, Any]) -> str:
    return f"{entry['label']} ({entry['gains']})"


def findings_markdown(board: Mapping[str, Any]) -> str:
    """The facts the prose of docs/leaderboard.md rests on, computed from a results file:
    per family the three best rows and the rows that lost half of its episodes or more, and
    the weight of one family in the score."""
    families = [f["name"] for f in board["suite"]["families"]]
    entries = board["entries"]
    sizes = {f["name"]: f.get("episodes") for f in board["suite"]["families"]}
    smallest = min(families, key=lambda name: sizes[name] or 0)
    if sizes[smallest] == 1:
        weight = (f"Every family weighs 1/{len(families)} of the log score, the single "
                  f"`{smallest}` episode included: losing it multiplies a row's score by "
                  f"(penalty / its {smallest} cost)^(1/{len(families)}).")
    else:
        weight = (f"Every family weighs 1/{len(families)} of the log score, whatever its size: "
                  f"one of the {sizes[smallest]} episodes of `{smallest}` weighs "
                  f"1/{len(families) * (sizes[smallest] or 1)} of it.")
    lines = [weight, "",
             "| Family | Best three rows | Rows that lost half of its episodes or more |",
             "| --- | --- | --- |"]
    for name in families:
        ranked = sorted(entries, key=lambda e: e["families"][name]["score"])
        size = ranked[0]["families"][name]["episodes"]
        losing = [f"{_row(e)}: {e['families'][name]['lost']}/{size}" for e in entries
                  if 2 * e["families"][name]["lost"] >= size and e["families"][name]["lost"]]
        lines.append(f"| `{name}` | " + ", ".join(_row(e) for e in ranked[:3]) + " | "
                     + ("; ".join(losing) or "none") + " |")
    return "\n".join(lines) + "\n"
