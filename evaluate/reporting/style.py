"""The look every figure of the project shares: colours, line and marker styles, legends and
robust axis limits.

The paper's figures (:mod:`evaluate.reporting.figures`), the tuning study's Pareto fronts
(:func:`evaluate.studies.tuning.report.pareto_figure`) and the RL study's learning curves
(:mod:`evaluate.reporting.learning`) draw with these, so a controller looks the same in every
figure and an outlier is treated the same way everywhere: the axes are set by quantiles of the
data (:func:`robust_limits`) and a point beyond them is drawn at the edge, as a triangle
pointing the way it left (:func:`mark_clipped`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from agents.registry import presentation

__all__ = ["CLIPPED_LABEL", "DPI", "EXTRA_COLOURS", "MARKERS", "ONSET_STYLE", "REFERENCE_STYLE",
           "SATURATION_STYLE", "clipped_handle", "colours", "dashes", "figure_legend",
           "mark_clipped", "markers", "robust_limits"]

#: Colours of the controllers whose class names none (``color = None``), in turn.
EXTRA_COLOURS = ("tab:pink", "tab:olive", "tab:cyan", "black")
#: The reference: a wide light band under the controllers, which stay visible on top of it.
REFERENCE_STYLE = {"color": "0.72", "linestyle": "-", "linewidth": 4.0, "zorder": 1}
ONSET_STYLE = {"color": "0.35", "linestyle": ":", "linewidth": 1.0}
SATURATION_STYLE = {"color": "black", "linestyle": "--", "linewidth": 0.9}
#: Marker of each controller in turn (dots of Fig. 8, run ends of Fig. 7, default gains).
MARKERS = ("o", "s", "D", "^", "v", "P", "X", "<", ">", "h")
#: Dash pattern of each controller in turn, so that curves lying on each other all show: one
#: per line of a figure of the default rows (seven laws and SAC), none repeated before the
#: ninth.
DASHES = ((), (5, 2), (2, 1.5), (6, 2, 1.5, 2), (1, 1), (8, 2, 1, 2, 1, 2), (3, 1, 1, 1),
          (10, 3))
CLIPPED_LABEL = "beyond the axis (drawn at its edge)"
DPI = 150


def colours(controllers: Sequence[str]) -> dict[str, str]:
    """Colour per controller: its class's ``color`` (:func:`agents.registry.presentation`), else
    the next of :data:`EXTRA_COLOURS`."""
    extra = iter(EXTRA_COLOURS * (1 + len(controllers) // len(EXTRA_COLOURS)))
    return {name: presentation(name).color or next(extra) for name in controllers}


def markers(controllers: Sequence[str]) -> dict[str, str]:
    """Marker per controller, :data:`MARKERS` in turn."""
    return {name: MARKERS[k % len(MARKERS)] for k, name in enumerate(controllers)}


def dashes(controllers: Sequence[str]) -> dict[str, tuple[float, ...]]:
    """Dash pattern per controller (``()`` is solid), :data:`DASHES` in turn."""
    return {name: DASHES[k % len(DASHES)] for k, name in enumerate(controllers)}


def figure_legend(fig: Figure, handles: Sequence, labels: Sequence[str]) -> None:
    """A legend below the axes, outside the data, in the fewest rows that fit the figure's
    width, the entries spread evenly over the rows (none left alone on the last)."""
    renderer = FigureCanvasAgg(fig).get_renderer()
    for rows in range(1, len(labels) + 1):
        legend = fig.legend(handles, labels, loc="outside lower center",
                            ncol=math.ceil(len(labels) / rows), fontsize=8, frameon=False)
        if legend.get_window_extent(renderer).width <= fig.bbox.width:
            return
        legend.remove()


def robust_limits(values: Iterable[float], *, log: bool = False,
                  quantiles: tuple[float, float] = (0.02, 0.98),
                  keep: Iterable[float] = (), pad: float = 0.06) -> tuple[float, float]:
    """Axis limits from quantiles of ``values``, widened to show every value of ``keep``.

    Parameters
    ----------
    values : iterable of float
        The data; non-finite values (and on a log axis non-positive ones) are ignored.
    log : bool
        Limits of a logarithmic axis: quantiles and padding in log10.
    quantiles : (float, float)
        The lower and upper quantile that set the limits.
    keep : iterable of float
        Values that must be inside (the fronts of a study, a reference line).
    pad : float
        Margin on either side, a fraction of the span.

    Returns
    -------
    (float, float)
        ``(low, high)``; ``(0, 1)`` (``(0.1, 10)`` on a log axis) without any usable value.

    Examples
    --------
    >>> robust_limits([1.0, 2.0, 3.0, 1000.0], quantiles=(0.0, 0.75), pad=0.0)
    (1.0, 252.25)
    """
    def usable(xs: Iterable[float]) -> np.ndarray:
        x = np.asarray(list(xs), dtype=float)
        x = x[np.isfinite(x) & (x > 0.0)] if log else x[np.isfinite(x)]
        return np.log10(x) if log else x

    data, kept = usable(values), usable(keep)
    if not data.size and not kept.size:
        return (0.1, 10.0) if log else (0.0, 1.0)
    low, high = np.quantile(data, quantiles) if data.size else (kept.min(), kept.max())
    low, high = min([low, *kept]), max([high, *kept])
    # A single value: half a decade, or 5 % of the value, either side.
    margin = pad * (high - low) if high > low else (0.5 if log else max(abs(high), 1.0) * 0.05)
    low, high = float(low - margin), float(high + margin)
    return (10.0 ** low, 10.0 ** high) if log else (low, high)


def mark_clipped(ax: Axes, x: Sequence[float], y: Sequence[float], color: str) -> int:
    """Draw the points of ``(x, y)`` outside the axes' current limits at the edge they left by,
    as triangles pointing out (above and below first); returns how many there were."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    (x0, x1), (y0, y1) = sorted(ax.get_xlim()), sorted(ax.get_ylim())
    above, below = y > y1, y < y0
    right, left = (x > x1) & ~above & ~below, (x < x0) & ~above & ~below
    for marker, side in (("^", above), ("v", below), (">", right), ("<", left)):
        if side.any():
            ax.plot(np.clip(x[side], x0, x1), np.clip(y[side], y0, y1), linestyle="none",
                    marker=marker, markersize=5, color=color, markeredgecolor="black",
                    markeredgewidth=0.4, clip_on=False, zorder=4)
    return int((above | below | right | left).sum())


def clipped_handle() -> Line2D:
    """A legend entry for the points of :func:`mark_clipped`."""
    return Line2D([], [], linestyle="none", marker="^", color="0.5", markeredgecolor="black",
                  markeredgewidth=0.4, markersize=5)
