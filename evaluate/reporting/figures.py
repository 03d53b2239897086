"""The paper's Figures 3-8 from trajectory records and the results table, as PNG files.

=========  ========================================================  ===========================
file       content                                                    paper
=========  ========================================================  ===========================
fig3       payload mass over time                                     Fig. 3, payload variation
fig4       joint angles of every controller, the reference, fault     Fig. 4, joint tracking
           onsets marked
fig5       tracking errors q_d - q                                    Fig. 5, tracking errors
fig6       applied (saturated) torques                                Fig. 6, control inputs
fig7       wrist-centre path in Cartesian space, 3-D                  Fig. 7, Cartesian path
fig8       grouped bars of the indices per joint and controller       Fig. 8, index histogram
=========  ========================================================  ===========================

Figures are drawn on :class:`matplotlib.figure.Figure` objects with the Agg canvas, never
through ``pyplot``, so importing this module leaves the caller's matplotlib backend alone.
Every controller has one colour in every figure, its class's ``color`` (:func:`colours`).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import mpl_toolkits.mplot3d  # noqa: F401  (registers the "3d" projection)
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from agents.registry import presentation
from evaluate.reporting.cells import label
from evaluate.reporting.summary import Cell, ControllerSummary
from evaluate.reporting.tables import PAPER_METRICS
from evaluate.running.trajectory import Trajectory
from evaluate.scoring.metrics import METRICS
from puma_env.dynamics import make_model

__all__ = ["DPI", "EXTRA_COLOURS", "FIGURE_FILES", "LOG_SCALE_RATIO", "ONSET_STYLE",
           "REFERENCE_STYLE", "colours", "control_figure", "error_figure", "figure_writers",
           "indices_figure", "payload_figure", "save_figures", "tracking_figure",
           "wrist_path_figure"]

#: Colours of the controllers whose class names none (``color = None``), in turn.
EXTRA_COLOURS = ("tab:pink", "tab:olive", "tab:cyan", "black")
REFERENCE_STYLE = {"color": "black", "linestyle": "--", "linewidth": 1.2}
ONSET_STYLE = {"color": "0.4", "linestyle": ":", "linewidth": 1.0}
LOG_SCALE_RATIO = 100.0  # bar charts switch to a log axis when max / min exceeds this
DPI = 150


def colours(controllers: Sequence[str]) -> dict[str, str]:
    """Colour per controller: its class's ``color`` (:func:`agents.registry.presentation`), else
    the next of :data:`EXTRA_COLOURS`."""
    extra = iter(EXTRA_COLOURS * (1 + len(controllers) // len(EXTRA_COLOURS)))
    return {name: presentation(name).color or next(extra) for name in controllers}


def _legend_label(trajectory: Trajectory) -> str:
    text = label(trajectory.controller)
    if trajectory.status == "diverged":
        return f"{text} (diverged at {trajectory.end_time:.2f} s)"
    if trajectory.status == "failed":
        return f"{text} (failed at {trajectory.end_time:.2f} s)"
    return text


def _plottable(trajectories: Mapping[str, Trajectory]) -> dict[str, Trajectory]:
    return {name: tr for name, tr in trajectories.items() if tr.num_steps >= 1}


def _mark_onsets(ax, onsets: Sequence[float], legend: bool) -> None:
    for i, onset in enumerate(onsets):
        ax.axvline(onset, **ONSET_STYLE, label="fault onset" if legend and i == 0 else None)


def _figure_legend(fig: Figure, handles: Sequence, labels: Sequence[str]) -> None:
    """A legend below the axes, outside the data, in the fewest rows that fit the figure's
    width, the entries spread evenly over the rows (none left alone on the last)."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    for rows in range(1, len(labels) + 1):
        legend = fig.legend(handles, labels, loc="outside lower center",
                            ncol=math.ceil(len(labels) / rows), fontsize=8, frameon=False)
        if legend.get_window_extent(renderer).width <= fig.bbox.width:
            return
        legend.remove()


def _unit(unit: str) -> str:
    """A unit of :data:`evaluate.scoring.metrics.METRICS` in mathtext: ``rad^2 s`` -> ``rad$^2$ s``."""
    return re.sub(r"\^(\d)", r"$^\1$", unit)


def _joint_figure(trajectories: Mapping[str, Trajectory], series: str, ylabel: str,
                  title: str, reference: str | None = None) -> Figure:
    """Three stacked axes, one per joint, of ``series`` against time for every controller."""
    runs = _plottable(trajectories)
    palette = colours(list(runs))
    fig = Figure(figsize=(9.0, 8.0), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    first = next(iter(runs.values()))
    for j, ax in enumerate(axes):
        if reference is not None:
            ax.plot(first.time, getattr(first, reference)[:, j], **REFERENCE_STYLE,
                    label="reference", zorder=3)
        for name, tr in runs.items():
            held = series in ("torque_applied", "torque_command")
            y = tr.held(series)[:, j] if held else getattr(tr, series)[:, j]
            ax.plot(tr.time, y, color=palette[name], linewidth=1.0, alpha=0.9,
                    drawstyle="steps-post" if held else "default", label=_legend_label(tr))
            if tr.status != "ok":
                ax.plot(tr.time[-1], y[-1], marker="x", color=palette[name], markersize=8)
        _mark_onsets(ax, first.fault_onsets, legend=j == 0)
        ax.set_ylabel(f"joint {j + 1}: {ylabel}")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time t (s)")
    axes[-1].set_xlim(first.time[0], max(tr.time[-1] for tr in runs.values()))
    _figure_legend(fig, *axes[0].get_legend_handles_labels())
    fig.suptitle(title)
    return fig


def payload_figure(trajectories: Mapping[str, Trajectory]) -> Figure:
    """Fig. 3: the payload mass of the scenario over the episode."""
    tr = max(_plottable(trajectories).values(), key=lambda t: t.time[-1])
    fig = Figure(figsize=(7.0, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.plot(tr.time, tr.payload_mass, color="black", linewidth=1.5)
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("payload mass $m_0$ (kg)")
    ax.set_ylim(0.0, 1.15 * max(float(tr.payload_mass.max()), 1.0))
    ax.set_xlim(tr.time[0], tr.time[-1])
    ax.grid(True, alpha=0.3)
    fig.suptitle(f"Fig. 3 analog: payload variation (scenario {tr.scenario.get('name', '?')})")
    return fig


def tracking_figure(trajectories: Mapping[str, Trajectory]) -> Figure:
    """Fig. 4: joint angles against the reference, fault onsets dotted."""
    return _joint_figure(trajectories, "q", "q (rad)", "Fig. 4 analog: joint tracking",
                         reference="q_ref")


def error_figure(trajectories: Mapping[str, Trajectory]) -> Figure:
    """Fig. 5: tracking errors ``q_d - q``."""
    return _joint_figure(trajectories, "tracking_error", "e = q_d - q (rad)",
                         "Fig. 5 analog: tracking errors")


def control_figure(trajectories: Mapping[str, Trajectory]) -> Figure:
    """Fig. 6: the applied (saturated) torques, held over each step."""
    return _joint_figure(trajectories, "torque_applied", "u (N m)",
                         "Fig. 6 analog: control inputs (applied torque)")


def wrist_path_figure(trajectories: Mapping[str, Trajectory]) -> Figure:
    """Fig. 7: the wrist-centre path of every controller and of the reference, in 3-D."""
    runs = _plottable(trajectories)
    palette = colours(list(runs))
    model = make_model()
    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    first = max(runs.values(), key=lambda t: t.time[-1])
    ref = model.wrist_position(first.q_ref)
    ax.plot(*ref.T, **REFERENCE_STYLE, label="reference", zorder=5)
    for name, tr in runs.items():
        path = model.wrist_position(tr.q)
        ax.plot(*path.T, color=palette[name], linewidth=1.2, label=_legend_label(tr))
        ax.scatter(*path[-1], color=palette[name], marker="x", s=30)
    ax.scatter(*ref[0], color="black", marker="o", s=25, label="start")
    ax.scatter(*ref[-1], color="black", marker="s", s=25, label="reference end")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    handles, labels = ax.get_legend_handles_labels()
    run_end = Line2D([], [], color="0.3", marker="x", linestyle="none")
    _figure_legend(fig, [*handles, run_end], [*labels, "end of each run"])
    fig.suptitle("Fig. 7 analog: wrist-centre path in Cartesian space")
    return fig


def _interval_bars(cells: Sequence[Cell], means: np.ndarray) -> np.ndarray | None:
    """Error bars (2 x joints) of the cells' confidence intervals, NaN (no bar) where a cell
    has none; None if no cell has one."""
    if all(c.ci_low is None for c in cells):
        return None
    low = np.array([np.nan if c.ci_low is None else c.ci_low for c in cells])
    high = np.array([np.nan if c.ci_high is None else c.ci_high for c in cells])
    # A BCa interval may miss a very skewed sample's mean by a hair.
    return np.maximum(np.vstack([means - low, high - means]), 0.0)


def indices_figure(summaries: Sequence[ControllerSummary],
                   metrics: Sequence[str] = PAPER_METRICS) -> Figure:
    """Fig. 8: per metric, bars grouped by joint, one bar per controller.

    The bars are the table's values (the means, in a Monte Carlo study), and in a study of
    several episodes each carries the table's bootstrap confidence interval of its mean
    (``Cell.ci_low``, ``Cell.ci_high``; none where the table has none). Such an interval lies
    within the data, hence above zero, so it stays on a log axis. An axis whose positive values
    span more than :data:`LOG_SCALE_RATIO` is logarithmic.
    """
    palette = colours([s.controller for s in summaries])
    fig = Figure(figsize=(3.4 * len(metrics), 4.2), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(metrics)))
    width = 0.8 / max(len(summaries), 1)
    spread = any(s.n_episodes > 1 for s in summaries)
    for ax, metric in zip(axes, metrics):
        n_joints = len(summaries[0].cells[metric])
        x = np.arange(n_joints)
        values = []
        for i, s in enumerate(summaries):
            means = np.array([c.mean if c.mean is not None else 0.0 for c in s.cells[metric]])
            values.extend(means[means > 0.0])
            yerr = _interval_bars(s.cells[metric], means) if spread else None
            ax.bar(x + (i - (len(summaries) - 1) / 2) * width, means, width, yerr=yerr,
                   capsize=2, color=palette[s.controller], label=label(s.controller))
        positive = np.array(values)
        if positive.size and positive.max() / positive.min() > LOG_SCALE_RATIO:
            ax.set_yscale("log")
        info = METRICS[metric]
        ax.set_title(info.label)
        ax.set_ylabel(f"{info.label} ({_unit(info.unit)})")
        ax.set_xticks(x, [f"joint {j + 1}" for j in x])
        ax.grid(True, axis="y", alpha=0.3)
    _figure_legend(fig, *axes[0].get_legend_handles_labels())
    if spread:
        kind = (f"mean over episodes, {100 * summaries[0].confidence:g} % bootstrap interval "
                "of the mean")
    else:
        kind = "one episode"
    fig.suptitle(f"Fig. 8 analog: performance indices ({kind}; lower is better)")
    return fig


FIGURE_FILES = ("fig3_payload.png", "fig4_tracking.png", "fig5_errors.png",
                "fig6_control.png", "fig7_wrist_path.png", "fig8_indices.png")


def figure_writers(trajectories: Mapping[str, Trajectory],
                   summaries: Sequence[ControllerSummary],
                   metrics: Sequence[str] = PAPER_METRICS
                   ) -> dict[str, Callable[[Path], None]]:
    """File name -> a function that draws that figure and writes it as PNG to a path.

    In the paper's order: all of :data:`FIGURE_FILES`, or only Fig. 8 without a trajectory to
    plot (a Monte Carlo study, or every run failed at once). Arguments as for
    :func:`save_figures`.
    """
    def writer(draw: Callable[[], Figure]) -> Callable[[Path], None]:
        return lambda path: draw().savefig(path, dpi=DPI)

    indices = writer(lambda: indices_figure(summaries, metrics))
    if not _plottable(trajectories):
        return {FIGURE_FILES[5]: indices}
    drawings = (payload_figure, tracking_figure, error_figure, control_figure,
                wrist_path_figure)
    return {**{name: writer(lambda draw=draw: draw(trajectories))
               for name, draw in zip(FIGURE_FILES, drawings)},
            FIGURE_FILES[5]: indices}


def save_figures(out_dir: str | os.PathLike[str], trajectories: Mapping[str, Trajectory],
                 summaries: Sequence[ControllerSummary],
                 metrics: Sequence[str] = PAPER_METRICS) -> list[Path]:
    """Write the figures as PNG into ``out_dir``, in the paper's order; return their paths.

    Parameters
    ----------
    out_dir : path
        Created if needed.
    trajectories : mapping of str to Trajectory
        Controller -> its trajectory, for Figures 3-7 (see :func:`figure_writers`).
    summaries : sequence of ControllerSummary
        The table's rows, for Fig. 8.
    metrics : sequence of str
        The metrics of Fig. 8.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, write in figure_writers(trajectories, summaries, metrics).items():
        write(out / name)
        paths.append(out / name)
    return paths
