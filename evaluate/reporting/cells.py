"""The text every format of the results table shares: numbers, cells, title, legend and notes.

:mod:`evaluate.reporting.tables` renders the table as markdown, CSV, JSON or LaTeX; the pieces
of text that look the same in several formats are written here once: a number to ``digits``
significant digits (:func:`number`), a cell with its best mark, interval and significance mark
in a format's :class:`Style` (:func:`cell_text`), the blocks of metrics of the paper's layout
(:func:`blocks`), the title and the legend of the statistics (:func:`title`, :func:`legend`),
the statistics that could not be computed (:func:`not_computed`) and a count with its noun
(:func:`plural`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

from agents.registry import presentation
from evaluate.reporting.summary import Cell, ControllerSummary
from evaluate.scoring.metrics import METRICS

__all__ = ["CI_DIGITS", "METRICS_PER_BLOCK", "Style", "blocks", "cell_text", "friedman_text",
           "has_spread", "label", "legend", "n_joints", "not_computed", "number", "plural",
           "title"]

METRICS_PER_BLOCK = 2  # the paper prints IAE/ISE, then IATE/ISV
CI_DIGITS = 3  # significant digits of a confidence limit


def label(controller: str) -> str:
    """Display name of a controller: its class's ``label`` (:func:`agents.registry.presentation`),
    or its registry name."""
    return presentation(controller).label


def plural(count: int, noun: str) -> str:
    """``count`` and ``noun``, with an ``s`` unless ``count`` is 1 (for generated text).

    Examples
    --------
    >>> plural(1, "batched round"), plural(3, "row")
    ('1 batched round', '3 rows')
    """
    return f"{count} {noun}{'' if count == 1 else 's'}"


def number(x: float, digits: int = 4) -> str:
    """``digits`` significant digits (all the integer digits below 1e6), scientific below 1e-3
    and from 1e6 on.

    Examples
    --------
    >>> number(0.53234), number(1234567.0), number(12345.6), number(0.0)
    ('0.5323', '1.235e+06', '12346', '0')
    """
    if x == 0.0:
        return "0"
    magnitude = math.floor(math.log10(abs(x)))
    if -3 <= magnitude < 6:
        return f"{x:.{max(0, digits - 1 - magnitude)}f}"
    return f"{x:.{digits - 1}e}"


class Style(NamedTuple):
    """How a format writes a best value, a partial mark, the marks of a significant difference
    (worse, better than the best) and no value."""

    best: str
    partial: str
    worse: str
    better: str
    missing: str


def cell_text(cell: Cell, spread: bool, style: Style) -> str:
    """``0.5323``, or with a spread ``0.5323 [0.412, 0.677]*``: the mean styled as best if it
    is, the confidence interval (``[n/a]`` if there is none), ``*`` if significantly worse
    than the best, ``+`` if significantly better (the best is the best mean rank; a row can
    beat it in the signed-rank test); partial values marked, and shown without an interval."""
    if cell.mean is None:
        return style.missing
    text = style.best.format(number(cell.mean)) if cell.best else number(cell.mean)
    if cell.partial:
        return text + style.partial
    if spread:
        text += (" [n/a]" if cell.ci_low is None or cell.ci_high is None else
                 f" [{number(cell.ci_low, CI_DIGITS)}, {number(cell.ci_high, CI_DIGITS)}]")
        if cell.significant_vs_best:
            text += style.better if cell.direction_vs_best == "better" else style.worse
    return text


def blocks(metrics: Sequence[str]) -> list[Sequence[str]]:
    """The metrics in blocks of :data:`METRICS_PER_BLOCK`, as the paper prints its table."""
    return [metrics[i:i + METRICS_PER_BLOCK] for i in range(0, len(metrics), METRICS_PER_BLOCK)]


def n_joints(summaries: Sequence[ControllerSummary], metrics: Sequence[str]) -> int:
    """Joints per metric in the rows (3 when there are none)."""
    return len(summaries[0].cells[metrics[0]]) if summaries else 3


def has_spread(summaries: Sequence[ControllerSummary]) -> bool:
    """Whether any row summarises several episodes (a Monte Carlo table, with statistics)."""
    return any(s.n_episodes > 1 for s in summaries)


def _percent(x: float) -> str:
    return f"{100.0 * x:g} %"


def title(context: dict[str, Any], summaries: Sequence[ControllerSummary]) -> str:
    """The table's title: the ``context`` (scenario, seed, ...) and how to read the cells."""
    parts = [f"{k} {v}" for k, v in context.items()]
    if has_spread(summaries):
        parts.append(f"mean [{_percent(summaries[0].confidence)} CI] over episodes")
    return (f"Table 1 analog ({', '.join(parts)}). Lower is better; the best value of "
            "each column is in bold; † marks values from the finite part of runs that did "
            "not complete.")


def legend(summaries: Sequence[ControllerSummary]) -> str:
    """How to read the statistics of a Monte Carlo table."""
    first = summaries[0]
    protected = (", and only where the Friedman test of the column (last row) rejects too"
                 if len(summaries) >= 3 else "")
    return (f"[low, high]: {_percent(first.confidence)} bootstrap confidence interval of the "
            "mean over the completed episodes (BCa; the episodes resampled jointly for every "
            "controller). * is significantly worse than the best of its column at "
            f"{_percent(first.alpha)} "
            "(Wilcoxon signed-rank test against the best, Holm-corrected over the "
            f"controllers{protected}; a run that did not complete counts as worse than any "
            "that did); + is significantly better than the best, by the sign of the "
            "signed-rank sum. Details: docs/evaluation.md.")


def _column_labels(metrics: Sequence[str], joints: int) -> list[str]:
    return [f"{METRICS[m].label} j{j + 1}" for m in metrics for j in range(joints)]


def _where(columns: Sequence[str], all_columns: Sequence[str]) -> str:
    return "every column" if len(columns) == len(all_columns) else ", ".join(columns)


def not_computed(summaries: Sequence[ControllerSummary], metrics: Sequence[str]) -> list[str]:
    """One line per (controller, reason) without a confidence interval and per reason without
    a Friedman test, with the columns concerned; controllers that completed no episode are
    left out (their † says it)."""
    labels = _column_labels(metrics, n_joints(summaries, metrics))
    lines = []
    for s in summaries:
        cells = [c for m in metrics for c in s.cells[m]]
        by_reason: dict[str, list[str]] = {}
        for name, c in zip(labels, cells):
            if c.ci_note and not c.partial:
                by_reason.setdefault(c.ci_note, []).append(name)
        lines += [f"{_percent(s.confidence)} CI of {s.label}, "
                  f"{_where(columns, labels)}: {reason}" for reason, columns in by_reason.items()]
    friedman: dict[str, list[str]] = {}
    for name, c in zip(labels, (c for m in metrics for c in summaries[0].cells[m])):
        if c.friedman_note:
            friedman.setdefault(c.friedman_note, []).append(name)
    lines += [f"Friedman test, {_where(columns, labels)}: {reason}"
              for reason, columns in friedman.items()]
    return lines


def friedman_text(cell: Cell) -> str:
    """The Friedman test's p-value of a column, or ``n/a``."""
    return "n/a" if cell.friedman_p is None else number(cell.friedman_p, CI_DIGITS)
