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
            versus = (f"{'worse*' if comparison.significant else 'n.s.'} "
                      f"(p_Holm = {comparison.p_value_holm:.2g})")
        lost = int(episodes - table.completed[:, k].sum())
        lines.append(f"| {_row_cells(row)} | {_fmt(geometric_mean(table.costs[:, k]))} {ci} | "
                     f"{_fmt(bootstrap.interquartile_mean(table.costs[:, k]))} | {lost} | "
                     f"{mean_rank[k]:.2f} | {versus} |")
    friedman_text = (f"p = {friedman.p_value:.2g}" if friedman.p_value is not None
                     else friedman.note)
    lines += ["", f"All {episodes} episodes of every row; the interval is a paired BCa bootstrap "
                  "of the mean log cost. Friedman test across the "
                  f"{plural(n_rows, 'row')}: {friedman_text}; * = significantly worse than the best at "
                  f"{alpha:g} (Wilcoxon signed-rank, Holm-corrected)."]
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


def report_markdown(record: Mapping[str, Any], selections: Mapping[str, Selection],
                    tables: Sequence[ResultTable], figure: str | None = None) -> str:
    """The study's report: budget and wall time, selection, tuned gains, edge warnings and
    the test tables (the text ``docs/tuning.md`` shows)."""
    budget, timing = record["budget"], record["wall_time_s"]
    log = record["optimization"]
    sets = record["scenario_sets"]
    noise = sets["noise"]
    mode = ("tracking and effort (multi-objective TPE)" if record["effort"] else "tracking") + (
        ", encoder noise" if noise["q_std"] or noise["qd_std"] else ", noise-free")
    lines = [
        f"### Study `{record['study_name']}`: {mode}", "",
        f"Command: `{record['command']}`", "",
        "| Budget | |", "| --- | --- |",
        f"| Controllers | {', '.join(label(c) for c in selections)} |",
        f"| Trials per controller | {budget['trials']} (trial 0 = the defaults), TPE "
        f"(multivariate, constant liar), seed {record['seed']}, "
        f"{budget['batch_trials']} trials per controller per round |",
        f"| Training set | {sets['train']['episodes']} randomized episodes "
        f"(seed {sets['train']['seed']}) + the nominal episode, per trial |",
        f"| Validation set | {sets['validation']['episodes']} episodes (seed "
        f"{sets['validation']['seed']}), the defaults and the {VALIDATION_CANDIDATES} best "
        "feasible trials re-scored |",
        f"| Test set | {sets['test']['episodes']} episodes (seed {sets['test']['seed']}), "
        "noise-free and with encoder noise, + the paper scenario |",
        f"| Episode length | {sets['duration_s']:g} s at 1 ms |",
        f"| Tuning noise | q_std = {noise['q_std']:g} rad, qd_std = {noise['qd_std']:g} rad/s |"
        if noise["q_std"] or noise["qd_std"] else "| Tuning noise | none |",
        f"| Optimization | {log['trials']} trials, {log['episodes']} episodes "
        f"({log['arm_steps']:.3g} arm-steps) in {plural(log['rounds'], 'batched round')}: "
        f"{timing['optimization']:.0f} s, {log['arm_steps'] / timing['optimization']:.3g} "
        "arm-steps/s |",
        f"| Validation, test | {timing['validation']:.0f} s, {timing['test']:.0f} s |",
        f"| Wall time, total | {timing['total']:.0f} s ({timing['total'] / 60:.1f} min) |",
        "", "Selection (objective: geometric mean of the penalised summed IAE, rad s):", "",
        "| Controller | Feasible trials | Train: default | Train: best | Selected trial | "
        "Train: selected | Validation: default | Validation: selected |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in selections.values():
        lines.append(f"| {label(s.controller)} | {s.feasible}/{s.trials} | "
                     f"{_fmt(s.default_train_objective)} | {_fmt(s.best_train_objective)} | "
                     f"{s.trial} | {_fmt(s.train_objective)} | "
                     f"{_fmt(s.default_validation_objective)} | "
                     f"{_fmt(s.validation_objective)} |")
    edges = [e for s in selections.values() for e in s.edges]
    lines += ["", "Edge warnings: " + ("; ".join(edges) if edges else
                                       "none (no selected multiplier within "
                                       f"{EDGE_FRACTION:.0%} of a bound of its range).")]
    lines += ["", "Tuned gains:", ""]
    lines += [gains_markdown(s) for s in selections.values()]
    lines += [table_markdown(t) for t in tables]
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
