"""The RL study's report: its tables of suite scores over seeds, its learning curves and its
performance profiles.

All read :func:`evaluate.studies.learning.analyse`'s output. The figure is drawn on a
:class:`matplotlib.figure.Figure` with the Agg canvas, never through ``pyplot``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evaluate.reporting.style import (CLIPPED_LABEL, clipped_handle, figure_legend, mark_clipped,
                                      robust_limits)

__all__ = ["curves_figure", "hyperparameter_markdown", "profiles_figure", "study_markdown"]


def _interval(low: float | None, high: float | None) -> str:
    return "no interval" if low is None or high is None else f"[{low:.4g}, {high:.4g}]"


def study_markdown(analysis: Mapping[str, Mapping[str, Any]], suite: str = "ftc-v1") -> str:
    """Markdown tables: per configuration (IQM over seeds of the suite score and its
    interval, the probability of improving on the reference with its interval); when the runs
    kept models at milestones, the same at every budget; and every seed's suite score."""
    lines = [f"| Configuration | Seeds | {suite} score, IQM over seeds [95 % CI] | Reference "
             "(alone) | Its score | P(improves on the reference) [95 % CI] | Lost episodes "
             "(per seed) |", "| --- | ---: | --- | --- | ---: | --- | --- |"]
    for name, a in analysis.items():
        ref = a["reference"]
        lines.append(
            f"| {name} | {len(a['seeds'])} | {a['iqm']:.4g} {_interval(*a['iqm_ci'])} | "
            f"{ref['controller']} ({ref['gains']}) | {ref['score']:.4g} | "
            f"{a['improvement_probability']:.2f} {_interval(*a['improvement_ci'])} | "
            f"{', '.join(str(n) for n in a['lost'])} |")
    if any(len(a.get("budgets", {})) > 1 for a in analysis.values()):
        lines += ["", f"| Configuration | Budget (decisions) | {suite} score, IQM [95 % CI] | "
                  "Reference's score | P(improves on the reference) [95 % CI] | Lost "
                  "episodes (all seeds) |", "| --- | ---: | --- | ---: | --- | ---: |"]
        for name, a in analysis.items():
            for budget, b in a["budgets"].items():
                lines.append(
                    f"| {name} | {int(budget):,} | {b['iqm']:.4g} {_interval(*b['iqm_ci'])} | "
                    f"{a['reference']['score']:.4g} | {b['improvement_probability']:.2f} "
                    f"{_interval(*b['improvement_ci'])} | {sum(b['lost'])} |")
    seeds = sorted({k for a in analysis.values() for k in a["seeds"]})
    lines += ["", "| Configuration | " + " | ".join(f"seed {k}" for k in seeds) + " |"]
    lines.append("| --- |" + " ---: |" * len(seeds))
    for name, a in analysis.items():
        by_seed = dict(zip(a["seeds"], a["scores"]))
        cells = [f"{by_seed[k]:.4g}" if k in by_seed else "" for k in seeds]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def hyperparameter_markdown(summary: Mapping[str, Any]) -> str:
    """The hyperparameter pass (:func:`evaluate.studies.learning.hyperparameter_pass`): per
    candidate, its seeds' validation scores, their IQM and wall time, and the choice."""
    design = summary["design"]
    lines = [f"Hyperparameter pass: {design['budget']:,} decisions per run on "
             f"{design['conditions']}, seeds {', '.join(map(str, design['seeds']))}, "
             f"validation on {design['validation_count']} held-out episodes.", "",
             "| Candidate | Validation scores (per seed) | Validation IQM | Wall time per run "
             "(s) | Chosen |", "| --- | --- | ---: | --- | --- |"]
    for name, c in summary["candidates"].items():
        lines.append(f"| {name} | {', '.join(f'{v:.4g}' for v in c['validation_scores'])} | "
                     f"{c['validation_iqm']:.4g} | "
                     f"{', '.join(f'{t:.0f}' for t in c['wall_time_s'])} | "
                     f"{'yes' if name == summary['chosen'] else ''} |")
    return "\n".join(lines) + "\n"


def curves_figure(analysis: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Validation score (IQM over seeds, 95 % interval shaded) against simulation steps and
    against wall-clock time, one line per configuration, and each reference controller's own
    validation score (dashed).

    The log axis is set by robust limits of the curves' points
    (:func:`evaluate.reporting.style.robust_limits`), never by a reference line or an interval:
    a point beyond it is drawn at the edge as a triangle, a reference beyond it is named at the
    edge with its value.
    """
    figure = Figure(figsize=(11.0, 4.4), layout="constrained")
    FigureCanvasAgg(figure)
    by_steps, by_time = figure.subplots(1, 2, sharey=True)
    axes_keys = ((by_steps, "simulation_steps", 1e-6), (by_time, "wall_time_s", 1.0 / 60.0))
    for axes in (by_steps, by_time):
        axes.set_yscale("log")
    points = {}
    for name, a in analysis.items():
        curve = a["curve"]
        for axes, key, scale in axes_keys:
            x = [p[key] * scale for p in curve]
            (line,) = axes.plot(x, [p["iqm"] for p in curve], marker="o", markersize=3,
                                label=f"{name} ({len(a['seeds'])} seeds)")
            points[axes, name] = (x, [p["iqm"] for p in curve], line.get_color())
            shown = [p for p in curve if p["low"] is not None]
            axes.fill_between([p[key] * scale for p in shown], [p["low"] for p in shown],
                              [p["high"] for p in shown], color=line.get_color(), alpha=0.15,
                              linewidth=0)
    low, high = robust_limits([p["iqm"] for a in analysis.values() for p in a["curve"]],
                              log=True)
    by_steps.set_ylim(low, high)
    steps = [p["simulation_steps"] for a in analysis.values() for p in a["curve"]]
    if max(steps) > 20 * min(steps):  # budgets over decades (milestones): a log axis
        by_steps.set_xscale("log")
    clipped = sum(mark_clipped(axes, x, y, colour) for (axes, _), (x, y, colour)
                  in points.items())
    references = {(a["reference"]["controller"], a["reference"]["gains"]):
                  a["reference_validation_score"] for a in analysis.values()}
    above = None  # the score of the last label written above its line, highest first
    for (controller, gains), score in sorted(references.items(), key=lambda r: -r[1]):
        for axes in (by_steps, by_time):
            axes.axhline(score, color="0.4", linestyle="--", linewidth=1.0)
        beyond = "" if low <= score <= high else (
            f": {score:.3g}, {'above' if score > high else 'below'} the axis")
        # a line within a factor 2 below a labelled one takes its label under it
        under = score > high or (above is not None and score > above / 2.0)
        above = None if under else score
        by_time.annotate(f"{controller} ({gains}) alone{beyond}", (1.0, min(max(score, low), high)),
                         xycoords=("axes fraction", "data"), ha="right",
                         va="top" if under else "bottom", fontsize=7, color="0.3")
    by_steps.set_xlabel("simulation steps (millions)")
    by_time.set_xlabel("wall-clock time of a run (min, median over seeds)")
    by_steps.set_ylabel("validation score: geometric mean of\nthe episode costs (rad s)")
    for axes in (by_steps, by_time):
        axes.grid(True, which="major", alpha=0.3)
    handles, labels = by_steps.get_legend_handles_labels()
    if clipped:
        handles, labels = [*handles, clipped_handle()], [*labels, CLIPPED_LABEL]
    figure_legend(figure, handles, labels)
    figure.suptitle("Learning curves: IQM over seeds of the held-out validation score, "
                    "95 % bootstrap interval over seeds (lower is better)", fontsize=10)
    return figure


def profiles_figure(analysis: Mapping[str, Mapping[str, Any]]) -> Figure:
    """Performance profiles at the full budget: per configuration, the fraction of (seed,
    family) pairs whose family score is at most a threshold times its reference's, with its
    95 % stratified bootstrap band; a tie with the reference is the line at 1."""
    figure = Figure(figsize=(6.4, 4.2), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots()
    for name, a in analysis.items():
        profile, ref = a["profile"], a["reference"]
        (line,) = axes.plot(profile["thresholds"], profile["fraction"],
                            label=f"{name} ({len(a['seeds'])} seeds) vs {ref['controller']} "
                                  f"({ref['gains']})")
        shown = [k for k, low in enumerate(profile["low"]) if low is not None]
        axes.fill_between([profile["thresholds"][k] for k in shown],
                          [profile["low"][k] for k in shown],
                          [profile["high"][k] for k in shown], color=line.get_color(),
                          alpha=0.15, linewidth=0)
    axes.axvline(1.0, color="0.4", linestyle="--", linewidth=1.0)
    axes.set_xscale("log")
    axes.set_ylim(0.0, 1.0)
    axes.set_xlabel("threshold: family score over the reference's (left of 1: better)")
    axes.set_ylabel("fraction of (seed, family) at or below")
    axes.grid(True, which="major", alpha=0.3)
    axes.legend(fontsize=7, loc="lower right")
    figure.suptitle("Performance profiles on the test suite (higher and further left is "
                    "better)", fontsize=10)
    return figure
