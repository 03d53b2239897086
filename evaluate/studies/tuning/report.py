"""The report of a tuning run: the test tables, the tuned gains and the Pareto figure.

:func:`report_markdown` is the text ``docs/tuning.md`` shows for each shipped study (budget,
wall time, selection, tuned gains, edge warnings and the test tables of :func:`table_markdown`);
:func:`pareto_figure` draws a multi-objective study's fronts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.registry import gains_class_of
from evaluate.reporting import summary
from evaluate.reporting.cells import label, plural
from evaluate.scoring import bootstrap, significance
from evaluate.scoring.cost import geometric_mean
from evaluate.studies.tuning.selection import (VALIDATION_CANDIDATES, ResultTable, Selection,
                                               pareto_front)
from evaluate.studies.tuning.space import EDGE_FRACTION, default_point
from evaluate.studies.tuning.study import completed, is_feasible
from evaluate.studies.tuning.verdicts import TIE, PairVerdict, pair_verdicts, seed_scores

__all__ = ["gains_markdown", "pareto_figure", "report_markdown", "table_markdown"]

def _fmt(x: float) -> str:
    """Four significant digits, as every number of the report."""
    return f"{x:.4g}"


def _row_cells(row: str) -> str:
    """The controller and gains cells of a :class:`ResultTable` row (``"pid tuned"``)."""
    controller, _, tuned = row.partition(" ")
    return f"{label(controller)} | {'tuned' if tuned else 'default'}"


def table_markdown(table: ResultTable, alpha: float = 0.05) -> str:
    """A :class:`ResultTable` as markdown: per row the geometric mean of the episode costs with
    its 95 % bootstrap interval and the interquartile mean (lost episodes counted with their
    penalty), the episodes lost, the mean rank, and the Wilcoxon-Holm comparison with the best
    row (:mod:`evaluate.scoring.significance`; a lost episode ranks after every completed one)."""
    episodes, n_rows = table.costs.shape
    lines = [f"**{table.title}.** Summed IAE over joints 1-3 (rad s), lower is better; a lost "
             "(diverged or failed) episode costs its penalty."]
    if episodes == 1:
        lines += ["", "| Controller | Gains | Summed IAE | Status |", "| --- | --- | ---: | --- |"]
        for k, row in enumerate(table.rows):
            status = "ok" if table.completed[0, k] else "lost (penalty included)"
            lines.append(f"| {_row_cells(row)} | {_fmt(table.costs[0, k])} | {status} |")
        return "\n".join(lines) + "\n"
    ranked = np.where(table.completed, table.costs, np.inf)
    mean_rank = np.mean([summary.competition_rank([(x,) for x in row]) for row in ranked],
                        axis=0)
    best = int(np.argmin(mean_rank))
    intervals = bootstrap.bootstrap_ci(np.log(table.costs), seed=0)  # of the mean log cost
    friedman, comparisons = significance.compare_to_best(ranked, best, alpha)
    lines += ["", "| Controller | Gains | Geometric mean [95 % CI] | IQM | Lost | Mean rank | "
                  "vs best |", "| --- | --- | --- | ---: | ---: | ---: | --- |"]
    for k, row in enumerate(table.rows):
        interval, comparison = intervals[k], comparisons[k]
        ci = (f"[{_fmt(math.exp(interval.low))}, {_fmt(math.exp(interval.high))}]"
              if interval.low is not None else f"({interval.note})")
        if k == best:
            versus = "best"
        elif comparison.p_value_holm is None:
            versus = comparison.note or "-"
        else:
            versus = f"{comparison.mark()} (p_Holm = {comparison.p_value_holm:.2g})"
        lost = int(episodes - table.completed[:, k].sum())
        lines.append(f"| {_row_cells(row)} | {_fmt(geometric_mean(table.costs[:, k]))} {ci} | "
                     f"{_fmt(bootstrap.interquartile_mean(table.costs[:, k]))} | {lost} | "
                     f"{mean_rank[k]:.2f} | {versus} |")
    friedman_text = (f"p = {friedman.p_value:.2g}" if friedman.p_value is not None
                     else friedman.note)
    lines += ["", f"All {episodes} episodes of every row; the interval is a paired BCa bootstrap "
                  "of the mean log cost. Friedman test across the "
                  f"{plural(n_rows, 'row')}: {friedman_text}; worse* / better* = significantly "
                  "worse / better than "
                  f"the best-ranked row at {alpha:g} (Wilcoxon signed-rank, Holm-corrected; "
                  "the direction is the sign of the signed-rank sum of the paired "
                  "differences)."]
    return "\n".join(lines) + "\n"


def gains_markdown(selection: Selection) -> str:
    """The default and tuned values of every tuned gain of one controller."""
    cls = gains_class_of(selection.controller)
    default = cls().to_dict()
    lines = [f"**{label(selection.controller)}** (trial {selection.trial} of "
             f"{selection.trials})", "", "| Gain | Default | Tuned | Multiplier |",
             "| --- | --- | --- | --- |"]

    def show(value: Any) -> str:
        return ", ".join(_fmt(x) for x in value) if isinstance(value, list) else _fmt(value)

    for name, tunable in cls.search_space.items():
        keys = [f"{name}[{j}]" for j in (1, 2, 3)] if tunable.per_joint else [name]
        multiplier = ", ".join(_fmt(selection.multipliers[k]) for k in keys)
        lines.append(f"| {name} | {show(default[name])} | {show(selection.gains[name])} | "
                     f"{multiplier} |")
    return "\n".join(lines) + "\n"


def _spread_markdown(tables: Sequence[ResultTable], controllers: Sequence[str],
                     seeds: Sequence[int]) -> str:
    """Per test table and controller: the defaults' score and the tuned score of every study
    seed (geometric mean cost, rad s)."""
    head = " | ".join(f"seed {s}" for s in seeds)
    lines = ["**Spread over study seeds.** Geometric mean of the penalised summed IAE (rad s) "
             f"on each test table, of the defaults and of the tuned gains of each study seed "
             f"(seed {seeds[0]}'s are the gain file).", "",
             f"| Test table | Controller | Default | {head} | Tuned: min-max |",
             "| --- | --- | ---: | " + " | ".join("---:" for _ in seeds) + " | --- |"]
    for table in tables:
        if table.costs.shape[0] < 2:
            continue
        for c in controllers:
            scores = seed_scores(table, c, seeds)
            default = geometric_mean(table.costs[:, table.rows.index(c)])
            lines.append(f"| {table.title.split(' (')[0]} | {label(c)} | {_fmt(default)} | "
                         + " | ".join(_fmt(x) for x in scores)
                         + f" | {_fmt(min(scores))}-{_fmt(max(scores))} |")
    return "\n".join(lines) + "\n"


def _verdicts_markdown(tables: Sequence[ResultTable], controllers: Sequence[str],
                       seeds: Sequence[int]) -> str:
    """The verdicts between the tuned controllers on test set A, checked on test set B, for
    each noise condition (:func:`evaluate.studies.tuning.verdicts.pair_verdicts`)."""
    by_title = {t.title.split(" (")[0]: t for t in tables}
    lines = ["**Verdicts between tuned controllers.** Per study seed, a Wilcoxon signed-rank "
             "test of the paired episode costs of the two controllers' tuned gains, "
             "Holm-corrected over the pairs; the mark says how the second controller compares "
             "with the first (better* / worse* by the sign of the signed-rank sum, n.s.). A "
             f"verdict is stated only where every study seed shows it, else \"{TIE}\"; test "
             "set B, drawn independently, checks the verdicts of test set A."]
    for noise in ("noise-free", "encoder noise"):
        a, b = by_title.get(f"Test set A, {noise}"), by_title.get(f"Test set B, {noise}")
        if a is None or b is None or a.costs.shape[0] < 2:
            continue
        lines += ["", f"*{noise.capitalize()}:*", "",
                  "| First | Second | Test A: per seed | Test A: verdict | Test B: per seed | "
                  "Test B: verdict | Holds on B |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for va, vb in zip(pair_verdicts(a, controllers, seeds),
                          pair_verdicts(b, controllers, seeds)):
            holds = ("-" if va.winner is None else "yes" if vb.winner == va.winner else "no")
            lines.append(f"| {label(va.first)} | {label(va.second)} | {' '.join(va.marks)} | "
                         f"{_named(va)} | {' '.join(vb.marks)} | {_named(vb)} | "
                         f"{holds} |")
    return "\n".join(lines) + "\n"


def _named(verdict: PairVerdict) -> str:
    """A verdict with the controller's label (``"PID better"``)."""
    return TIE if verdict.winner is None else f"{label(verdict.winner)} better"


def report_markdown(record: Mapping[str, Any],
                    selections: Mapping[int, Mapping[str, Selection]],
                    tables: Sequence[ResultTable], figure: str | None = None) -> str:
    """The study's report: budget and wall time, selection, tuned gains, edge warnings, the
    test tables (defaults and the first seed's gains), the spread over study seeds and the
    verdicts (the text ``docs/tuning.md`` shows)."""
    budget, timing = record["budget"], record["wall_time_s"]
    seeds = list(selections)
    first = selections[seeds[0]]
    controllers = list(first)
    sets = record["scenario_sets"][str(seeds[0])]
    logs = record["optimization"]
    noise = sets["noise"]
    mode = ("tracking and effort (multi-objective TPE)" if record["effort"] else "tracking") + (
        f", {record['conditions']} conditions")
    trials = sum(log["trials"] for log in logs.values())
    episodes = sum(log["episodes"] for log in logs.values())
    arm_steps = sum(log["arm_steps"] for log in logs.values())
    rounds = sum(log["rounds"] for log in logs.values())
    widenings = {c: [len(logs[str(seed)]["widenings"].get(c, [])) for seed in seeds]
                 for c in controllers}
    lines = [
        f"### Study `{record['study_name']}`: {mode}", "",
        f"Command: `{record['command']}`", "",
        "| Budget | |", "| --- | --- |",
        f"| Controllers | {', '.join(label(c) for c in controllers)} |",
        f"| Rule | {budget['rule']} |",
        "| Trials per controller (first stage) | " + ", ".join(
            f"{label(c)} {n}" for c, n in budget["trials"].items()) + " |",
        "| Widened stages per study seed | " + ", ".join(
            f"{label(c)} {'/'.join(map(str, w))}" for c, w in widenings.items()) + " |",
        f"| Study seeds | {', '.join(map(str, seeds))} (TPE, multivariate, constant liar; "
        f"{budget['batch_trials']} trials per controller per round); the gain file is seed "
        f"{seeds[0]}'s |",
        f"| Training set | {sets['train']['episodes']} randomized episodes per study seed "
        f"(seed {seeds[0]}: {sets['train']['seed']}) + the nominal episode, per trial |",
        f"| Validation set | {sets['validation']['episodes']} episodes per study seed, the "
        f"defaults and the {VALIDATION_CANDIDATES} best feasible trials re-scored |",
        f"| Test sets | A and B, {sets['test A']['episodes']} episodes each (seeds "
        f"{sets['test A']['seed']}, {sets['test B']['seed']}; the same for every study seed), "
        "noise-free and with encoder noise, + the paper scenario |",
        f"| Episode length | {sets['duration_s']:g} s at 1 ms |",
        f"| Tuning conditions | {record['conditions']}"
        + (f": q_std = {noise['q_std']:g} rad, qd_std = {noise['qd_std']:g} rad/s"
           if noise["q_std"] or noise["qd_std"] else "")
        + (f"; randomized() options {record['real_joints']}" if record["real_joints"] else "")
        + " |",
        f"| Optimization (this run of the command; a resumed study counts only its new "
        f"trials) | {trials} trials, {episodes} episodes ({arm_steps:.3g} arm-steps) "
        f"in {plural(rounds, 'batched round')}: {timing['optimization']:.0f} s, "
        f"{arm_steps / timing['optimization']:.3g} arm-steps/s |",
        f"| Validation, test | {timing['validation']:.0f} s, {timing['test']:.0f} s |",
        f"| Wall time, total | {timing['total']:.0f} s ({timing['total'] / 60:.1f} min) |",
        "", "Selection (objective: geometric mean of the penalised summed IAE, rad s):", "",
        "| Controller | Study seed | Feasible trials | Train: default | Train: best | "
        "Selected trial | Train: selected | Validation: default | Validation: selected |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for c in controllers:
        for seed in seeds:
            s = selections[seed][c]
            lines.append(f"| {label(c)} | {seed} | {s.feasible}/{s.trials} | "
                         f"{_fmt(s.default_train_objective)} | {_fmt(s.best_train_objective)} | "
                         f"{s.trial} | {_fmt(s.train_objective)} | "
                         f"{_fmt(s.default_validation_objective)} | "
                         f"{_fmt(s.validation_objective)} |")
    edges = [f"{e} (seed {seed})" for seed in seeds for s in selections[seed].values()
             for e in s.edges]
    lines += ["", "Edge warnings (after the widenings): " + (
        "; ".join(edges) if edges else "none (no selected multiplier within "
                                       f"{EDGE_FRACTION:.0%} of a bound of its range).")]
    lines += ["", f"Tuned gains (study seed {seeds[0]}, the gain file):", ""]
    lines += [gains_markdown(s) for s in first.values()]
    shown = [row for c in controllers for row in (c, f"{c} tuned")]
    lines += [table_markdown(t.only(shown)) for t in tables]
    lines += [_spread_markdown(tables, controllers, seeds)]
    if len(seeds) > 1:
        lines += [_verdicts_markdown(tables, controllers, seeds)]
    if figure is not None:
        lines += [f"![Pareto fronts]({figure})", ""]
    return "\n".join(lines)


def pareto_figure(studies: Mapping[str, Any]) -> Any:
    """Every controller's Pareto front (tracking vs effort) on the same log-log axes, with
    each study's other feasible trials faint and its defaults marked (matplotlib, Agg).

    The axes are set by robust limits (:func:`evaluate.reporting.style.robust_limits`: the 2-98 %
    quantiles of every feasible trial, widened to show every front and default), so a few
    outlying trials do not crowd the fronts into a corner; those beyond the axes are drawn at
    the edge as triangles (:func:`evaluate.reporting.style.mark_clipped`). Each controller's
    defaults have a marker of its own (:func:`evaluate.reporting.style.markers`).
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    from evaluate.reporting.style import (CLIPPED_LABEL, clipped_handle, colours, mark_clipped,
                                          markers, robust_limits)

    palette, marker = colours(list(studies)), markers(list(studies))
    fig = Figure(figsize=(7.5, 5.2), layout="constrained")
    ax = fig.add_subplot()
    ax.set_xscale("log")
    ax.set_yscale("log")
    clouds, shown, handles = {}, ([], []), []
    for controller, study in studies.items():
        trials = completed(study)
        colour = palette[controller]
        feasible = [t for t in trials if is_feasible(t)]
        clouds[controller] = ([t.user_attrs["objective"] for t in feasible],
                              [t.user_attrs["effort"] for t in feasible])
        ax.scatter(*clouds[controller], s=6, alpha=0.25, color=colour, linewidths=0)
        front = pareto_front(trials)
        default = next(t for t in trials if t.params == default_point(controller))
        for t in (*front, default):
            shown[0].append(t.user_attrs["objective"])
            shown[1].append(t.user_attrs["effort"])
        ax.step([t.user_attrs["objective"] for t in front],
                [t.user_attrs["effort"] for t in front], where="post", color=colour,
                marker="o", markersize=3, linewidth=1.3)
        ax.plot([default.user_attrs["objective"]], [default.user_attrs["effort"]],
                marker=marker[controller], markersize=10, color=colour,
                markeredgecolor="black", markeredgewidth=0.8, linestyle="none", zorder=5)
        handles.append((Line2D([], [], color=colour, marker=marker[controller], markersize=7,
                               markeredgecolor="black", markeredgewidth=0.6),
                        f"{label(controller)} ({len(front)})"))
    ax.set_xlim(*robust_limits([x for xs, _ in clouds.values() for x in xs], log=True,
                               keep=shown[0]))
    ax.set_ylim(*robust_limits([y for _, ys in clouds.values() for y in ys], log=True,
                               keep=shown[1]))
    clipped = sum(mark_clipped(ax, xs, ys, palette[c]) for c, (xs, ys) in clouds.items())
    if clipped:
        handles.append((clipped_handle(), f"{CLIPPED_LABEL}: {clipped}"))
    ax.set_xlabel("tracking: geometric mean of the penalised summed IAE (rad s)")
    ax.set_ylabel("effort: geometric mean of the summed torque variation\nper second (N m/s)")
    ax.set_title("Pareto fronts on the training set (large marker: the default gains)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(*zip(*handles), title="controller (front size)", fontsize=8)
    return fig
