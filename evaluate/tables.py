"""The results table (the paper's Table 1 analog) as markdown, CSV, JSON or LaTeX.

Every renderer reads a list of :class:`evaluate.montecarlo.ControllerSummary` rows and the
metric names to show (the paper's IAE, ISE, IATE and ISV by default). Columns are (metric,
joint) pairs, labelled with the metric's unit from :data:`evaluate.metric_types.METRICS`; the best
value of each column (rank 1, see :mod:`evaluate.montecarlo`) is marked: bold in markdown and
LaTeX, ``best = true`` in CSV and JSON. A study of several episodes (Monte Carlo) shows
``mean [low, high]`` (the bootstrap confidence interval of the mean), ``*`` where the
difference from the column's best is significant, a legend line, a row of the Friedman tests'
p-values under each block and the reasons of any statistic that could not be computed
(:mod:`evaluate.stats`); CSV and JSON hold every statistic, with the standard deviation and
the interquartile mean. A single episode's table has no statistics.

* markdown: the paper's layout, two metrics per block, a status column, then a rank table.
* CSV: long ("tidy") format, one row per controller, metric and joint, numbers in full
  precision, so that spreadsheets and pandas read it without parsing marks out of cells.
* JSON: one object with the context, the metric units, the statistics' levels and, per
  controller, every metric for every joint (mean, std, rank, ..., the statistics); strict JSON
  (no NaN).
* LaTeX: a booktabs ``tabular`` in the paper's layout (needs ``\\usepackage{booktabs}``).

:func:`compare_paper` prints the paper's Table 1 beside ours, with the reasons the absolute
values differ and what the paper's own numbers imply (:mod:`evaluate.paper`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Sequence
from typing import Any, NamedTuple

from agents.registry import presentation
from evaluate import paper
from evaluate.metric_types import METRICS
from evaluate.montecarlo import Cell, ControllerSummary
from puma_env import scenarios

__all__ = ["CI_DIGITS", "CSV_COLUMNS", "FORMATS", "LATEX_PREAMBLE_NOTE", "METRICS_PER_BLOCK",
           "PAPER_METRICS", "STATISTICS", "compare_paper", "label", "rank_statement", "render",
           "to_csv", "to_dict", "to_json", "to_latex", "to_markdown"]

PAPER_METRICS = ("iae", "ise", "iate", "isv")
"""The indices of the paper's Table 1, eq. (50)-(53)."""

FORMATS = ("markdown", "csv", "json", "latex")

METRICS_PER_BLOCK = 2  # the paper prints IAE/ISE, then IATE/ISV

def label(controller: str) -> str:
    """Display name of a controller: its class's ``label`` (:func:`agents.registry.presentation`),
    or its registry name."""
    return presentation(controller).label


def _number(x: float, digits: int = 4) -> str:
    """``digits`` significant digits (all the integer digits below 1e6), scientific below 1e-3
    and from 1e6 on."""
    if x == 0.0:
        return "0"
    magnitude = math.floor(math.log10(abs(x)))
    if -3 <= magnitude < 6:
        return f"{x:.{max(0, digits - 1 - magnitude)}f}"
    return f"{x:.{digits - 1}e}"


class _Style(NamedTuple):
    """How a format writes a best value, a partial mark, a significance mark and no value."""

    best: str
    partial: str
    significant: str
    missing: str


_MARKDOWN = _Style("**{}**", "†", "*", "–")
_PLAIN = _Style("{}", "†", "*", "–")
_LATEX = _Style(r"\textbf{{{}}}", r"$^\dagger$", r"$^{*}$", "--")

CI_DIGITS = 3  # significant digits of a confidence limit


def _cell_text(cell: Cell, spread: bool, style: _Style) -> str:
    """``0.5323``, or with a spread ``0.5323 [0.412, 0.677]*``: the mean styled as best if it
    is, the confidence interval (``[n/a]`` if there is none), ``*`` if significantly different
    from the best; partial values marked, and shown without an interval."""
    if cell.mean is None:
        return style.missing
    text = style.best.format(_number(cell.mean)) if cell.best else _number(cell.mean)
    if cell.partial:
        return text + style.partial
    if spread:
        text += (" [n/a]" if cell.ci_low is None or cell.ci_high is None else
                 f" [{_number(cell.ci_low, CI_DIGITS)}, {_number(cell.ci_high, CI_DIGITS)}]")
        text += style.significant if cell.significant_vs_best else ""
    return text


def _blocks(metrics: Sequence[str]) -> list[Sequence[str]]:
    return [metrics[i:i + METRICS_PER_BLOCK] for i in range(0, len(metrics), METRICS_PER_BLOCK)]


def _n_joints(summaries: Sequence[ControllerSummary], metrics: Sequence[str]) -> int:
    return len(summaries[0].cells[metrics[0]]) if summaries else 3


def _spread(summaries: Sequence[ControllerSummary]) -> bool:
    return any(s.n_episodes > 1 for s in summaries)


def _percent(x: float) -> str:
    return f"{100.0 * x:g} %"


def _title(context: dict[str, Any], summaries: Sequence[ControllerSummary]) -> str:
    parts = [f"{k} {v}" for k, v in context.items()]
    if _spread(summaries):
        parts.append(f"mean [{_percent(summaries[0].confidence)} CI] over episodes")
    return (f"Table 1 analog ({', '.join(parts)}). Lower is better; the best value of "
            "each column is in bold; † marks values from the finite part of runs that did "
            "not complete.")


def _legend(summaries: Sequence[ControllerSummary]) -> str:
    """How to read the statistics of a Monte Carlo table."""
    first = summaries[0]
    protected = (", and only where the Friedman test of the column (last row) rejects too"
                 if len(summaries) >= 3 else "")
    return (f"[low, high]: {_percent(first.confidence)} bootstrap confidence interval of the "
            "mean over the completed episodes (BCa; the episodes resampled jointly for every "
            f"controller). * differs from the best of its column at {_percent(first.alpha)} "
            "(Wilcoxon signed-rank test against the best, Holm-corrected over the "
            f"controllers{protected}; a run that did not complete counts as worse than any "
            "that did). Details: docs/evaluation.md.")


def _column_labels(metrics: Sequence[str], n_joints: int) -> list[str]:
    return [f"{METRICS[m].label} j{j + 1}" for m in metrics for j in range(n_joints)]


def _where(columns: Sequence[str], all_columns: Sequence[str]) -> str:
    return "every column" if len(columns) == len(all_columns) else ", ".join(columns)


def _not_computed(summaries: Sequence[ControllerSummary], metrics: Sequence[str]) -> list[str]:
    """One line per (controller, reason) without a confidence interval and per reason without
    a Friedman test, with the columns concerned; controllers that completed no episode are
    left out (their † says it)."""
    labels = _column_labels(metrics, _n_joints(summaries, metrics))
    lines = []
    for s in summaries:
        cells = [c for m in metrics for c in s.cells[m]]
        by_reason: dict[str, list[str]] = {}
        for name, c in zip(labels, cells):
            if c.ci_note and not c.partial:
                by_reason.setdefault(c.ci_note, []).append(name)
        lines += [f"{_percent(s.confidence)} CI of {label(s.controller)}, "
                  f"{_where(columns, labels)}: {reason}" for reason, columns in by_reason.items()]
    friedman: dict[str, list[str]] = {}
    for name, c in zip(labels, (c for m in metrics for c in summaries[0].cells[m])):
        if c.friedman_note:
            friedman.setdefault(c.friedman_note, []).append(name)
    lines += [f"Friedman test, {_where(columns, labels)}: {reason}"
              for reason, columns in friedman.items()]
    return lines


def _friedman_text(cell: Cell) -> str:
    return "n/a" if cell.friedman_p is None else _number(cell.friedman_p, CI_DIGITS)


# --- markdown ---------------------------------------------------------------------------------


def _markdown_grid(header: list[str], rows: list[list[str]], align: str) -> str:
    """A pipe table; ``align`` has one letter a column, ``l`` (text) or ``r`` (numbers)."""
    rules = [{"l": "---", "r": "---:", "c": ":---:"}[a] for a in align]
    escape = lambda cells: [cell.replace("|", "\\|") for cell in cells]  # noqa: E731
    lines = [escape(header), rules, *map(escape, rows)]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def _metric_headers(metric: str, n_joints: int) -> list[str]:
    info = METRICS[metric]
    return [f"{info.label} j{j + 1} ({info.unit})" for j in range(n_joints)]


def to_markdown(summaries: Sequence[ControllerSummary], metrics: Sequence[str] = PAPER_METRICS,
                context: dict[str, Any] | None = None) -> str:
    """The table in the paper's layout (two metrics a block), then every controller's ranks.

    Parameters
    ----------
    summaries : sequence of ControllerSummary
        The rows.
    metrics : sequence of str
        Keys of :data:`evaluate.metric_types.METRICS`, in column order.
    context : dict, optional
        Shown in the title (scenario, seed, ...).

    Returns
    -------
    str
    """
    spread = _spread(summaries)
    n = _n_joints(summaries, metrics)
    out = [_title(context or {}, summaries), ""]
    if spread:
        out += [_legend(summaries), ""]
    for b, block in enumerate(_blocks(metrics)):
        header = ["Controller", *(h for m in block for h in _metric_headers(m, n))]
        rows = [[label(s.controller),
                 *(_cell_text(c, spread, _MARKDOWN) for m in block for c in s.cells[m])]
                for s in summaries]
        if b == 0:
            header.append("Status")
            for row, s in zip(rows, summaries):
                row.append(s.status)
        if spread:
            rows.append(["Friedman p",
                         *(_friedman_text(c) for m in block for c in summaries[0].cells[m]),
                         *([""] if b == 0 else [])])
        align = "l" + "r" * n * len(block) + ("l" if b == 0 else "")
        out += [_markdown_grid(header, rows, align), ""]
    missing = _not_computed(summaries, metrics) if spread else []
    if missing:
        out += ["Not computed:", *(f"- {line}" for line in missing), ""]
    out += [f"Ranks per joint (1 = best of {len(summaries)}), j1 / j2 / j3:", ""]
    header = ["Controller", *(METRICS[m].label for m in metrics), "Mean rank"]
    rows = [[label(s.controller), *(" / ".join(str(c.rank) for c in s.cells[m]) for m in metrics),
             f"{_mean_rank(s, metrics):.2f}"] for s in summaries]
    out.append(_markdown_grid(header, rows, "l" + "c" * len(metrics) + "r"))
    notes = [f"- {label(s.controller)}: {'; '.join(s.notes)}" for s in summaries
             if s.notes and s.n_episodes > 1]
    if notes:
        out += ["", "Episodes that did not complete:", *notes]
    return "\n".join(out) + "\n"


def _mean_rank(summary: ControllerSummary, metrics: Sequence[str]) -> float:
    ranks = [c.rank for m in metrics for c in summary.cells[m]]
    return sum(ranks) / len(ranks)


def rank_statement(summaries: Sequence[ControllerSummary], controller: str,
                   metrics: Sequence[str] = PAPER_METRICS) -> str:
    """One sentence on how ``controller`` ranks, whatever the result.

    Examples
    --------
    ``"AFT2FTSMC is best in 3 of 12 columns (IAE j2, ...); mean rank 2.1 of 5."``
    """
    summary = next((s for s in summaries if s.controller == controller), None)
    if summary is None:
        return f"{label(controller)} was not evaluated."
    firsts = [f"{METRICS[m].label} j{j + 1}" for m in metrics
              for j, c in enumerate(summary.cells[m]) if c.best]
    total = sum(len(summary.cells[m]) for m in metrics)
    where = f" ({', '.join(firsts)})" if firsts else ""
    return (f"{label(controller)} is best in {len(firsts)} of {total} columns{where}; "
            f"mean rank {_mean_rank(summary, metrics):.2f} of {len(summaries)}.")


# --- CSV --------------------------------------------------------------------------------------

#: The statistics of a cell, in CSV columns and JSON keys (:class:`evaluate.montecarlo.Cell`).
STATISTICS = ("iqm", "ci_low", "ci_high", "p_value", "p_value_holm", "significant_vs_best",
              "friedman_p", "ci_note", "test_note", "friedman_note")

CSV_COLUMNS = ("controller", "label", "status", "metric", "unit", "joint", "mean", "std", "rank",
               "episode_rank", "best", "partial", "n_episodes", "n_ok", "n_diverged",
               "n_failed", "confidence", *STATISTICS)


def _csv_value(value: Any) -> Any:
    """Full precision for floats, ``true``/``false``, empty for None."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    return repr(value) if isinstance(value, float) else value


def to_csv(summaries: Sequence[ControllerSummary],
           metrics: Sequence[str] = PAPER_METRICS) -> str:
    """Long format: one row per controller, metric and joint (columns :data:`CSV_COLUMNS`).

    Numbers are written in full precision, booleans as ``true``/``false``, a missing value
    (no mean, no interval, no test) as an empty field.
    """
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for s in summaries:
        for m in metrics:
            for j, c in enumerate(s.cells[m]):
                writer.writerow(map(_csv_value, [
                    s.controller, label(s.controller), s.status, METRICS[m].label,
                    METRICS[m].unit, j + 1, c.mean, c.std, c.rank, c.episode_rank, c.best,
                    c.partial, s.n_episodes, s.n_ok, s.n_diverged, s.n_failed, s.confidence,
                    *(getattr(c, name) for name in STATISTICS)]))
    return buffer.getvalue()


# --- JSON -------------------------------------------------------------------------------------


def to_dict(summaries: Sequence[ControllerSummary], metrics: Sequence[str] = PAPER_METRICS,
            context: dict[str, Any] | None = None) -> dict[str, Any]:
    """The table as plain data: what :func:`to_json` writes."""
    return {
        **(context or {}),
        "metrics": {m: METRICS[m]._asdict() for m in metrics},
        "statistics": {"confidence": summaries[0].confidence, "alpha": summaries[0].alpha}
        if summaries else {},
        "controllers": [
            {
                "name": s.controller,
                "label": label(s.controller),
                "status": s.status,
                "n_episodes": s.n_episodes,
                "n_ok": s.n_ok,
                "n_diverged": s.n_diverged,
                "n_failed": s.n_failed,
                "notes": list(s.notes),
                "config": s.config,
                "metrics": {m: [{"joint": j + 1, "mean": c.mean, "std": c.std, "rank": c.rank,
                                 "episode_rank": c.episode_rank, "best": c.best,
                                 "partial": c.partial,
                                 **{name: getattr(c, name) for name in STATISTICS}}
                                for j, c in enumerate(s.cells[m])] for m in metrics},
            }
            for s in summaries
        ],
    }


def to_json(summaries: Sequence[ControllerSummary], metrics: Sequence[str] = PAPER_METRICS,
            context: dict[str, Any] | None = None) -> str:
    """Strict JSON of :func:`to_dict` (raises on a non-finite number)."""
    return json.dumps(to_dict(summaries, metrics, context), indent=2, allow_nan=False) + "\n"


# --- LaTeX ------------------------------------------------------------------------------------

LATEX_PREAMBLE_NOTE = r"% needs \usepackage{booktabs} in the preamble"
"""First line of :func:`to_latex`: the one package the table needs."""

_LATEX_SPECIAL = re.compile(r"([&%$#_{}])")


def _latex_escape(text: str) -> str:
    return _LATEX_SPECIAL.sub(r"\\\1", text).replace("±", r"$\pm$").replace("†", r"$^\dagger$")


def _latex_unit(unit: str) -> str:
    """``"N^2 m^2 s"`` -> ``"N$^{2}$\\,m$^{2}$\\,s"``."""
    return re.sub(r"\^(\d)", r"$^{\1}$", unit).replace(" ", r"\,")


def to_latex(summaries: Sequence[ControllerSummary], metrics: Sequence[str] = PAPER_METRICS,
             context: dict[str, Any] | None = None) -> str:
    """A booktabs ``table`` in the paper's layout, opening with a comment that says so.

    It needs ``\\usepackage{booktabs}`` in the document's preamble (for ``\\toprule``,
    ``\\midrule``, ``\\cmidrule`` and ``\\bottomrule``).
    """
    spread = _spread(summaries)
    n = _n_joints(summaries, metrics)
    blocks = _blocks(metrics)
    width = 1 + n * max(len(b) for b in blocks)
    caption = _title(context or {}, summaries) + (f" {_legend(summaries)}" if spread else "")
    lines = [LATEX_PREAMBLE_NOTE, r"\begin{table}", r"\centering",
             rf"\caption{{{_latex_escape(caption)}}}",
             rf"\begin{{tabular}}{{l{'r' * (width - 1)}}}", r"\toprule"]
    for b, block in enumerate(blocks):
        if b:
            lines.append(r"\midrule")
        groups = " & ".join(
            rf"\multicolumn{{{n}}}{{c}}{{{METRICS[m].label} ({_latex_unit(METRICS[m].unit)})}}"
            for m in block)
        rules = "".join(rf"\cmidrule(lr){{{2 + i * n}-{1 + (i + 1) * n}}}"
                        for i in range(len(block)))
        joints = " & ".join(str(j + 1) for _ in block for j in range(n))
        lines += [rf"Controller & {groups} \\", rules, rf"Joint & {joints} \\", r"\midrule"]
        for s in summaries:
            cells = " & ".join(_cell_text(c, spread, _LATEX) for m in block for c in s.cells[m])
            lines.append(rf"{_latex_escape(label(s.controller))} & {cells} \\")
        if spread:
            p_values = " & ".join(_friedman_text(c) for m in block for c in summaries[0].cells[m])
            lines.append(rf"Friedman $p$ & {p_values} \\")
    lines.append(r"\bottomrule")
    footnotes = [f"{label(s.controller)}: {s.status}" for s in summaries
                 if s.status != "ok" and not s.status.endswith(" ok")]
    if spread:
        footnotes += [f"Not computed: {line}" for line in _not_computed(summaries, metrics)]
    lines += [rf"\multicolumn{{{width}}}{{l}}{{\footnotesize {_latex_escape(text)}}} \\"
              for text in footnotes]
    lines += [r"\end{tabular}", r"\end{table}"]
    return "\n".join(lines) + "\n"


def render(summaries: Sequence[ControllerSummary], fmt: str,
           metrics: Sequence[str] = PAPER_METRICS, context: dict[str, Any] | None = None) -> str:
    """The table in one of :data:`FORMATS`."""
    if fmt == "markdown":
        return to_markdown(summaries, metrics, context)
    if fmt == "csv":
        return to_csv(summaries, metrics)
    if fmt == "json":
        return to_json(summaries, metrics, context)
    if fmt == "latex":
        return to_latex(summaries, metrics, context)
    raise ValueError(f"unknown format {fmt!r}; one of {FORMATS}")


# --- the paper's Table 1 beside ours ------------------------------------------------------------


def compare_paper(summaries: Sequence[ControllerSummary],
                  metrics: Sequence[str] = PAPER_METRICS, unlike_paper: str | None = None) -> str:
    """Markdown: the paper's Table 1, our rows below it, and why the numbers differ.

    Only the paper's metrics (IAE, ISE, IATE, ISV) are compared, in the same units.

    Parameters
    ----------
    summaries : sequence of ControllerSummary
        Our rows.
    metrics : sequence of str
        The metrics of the run; those of the paper among them are compared.
    unlike_paper : str, optional
        What the run was, when it was not the paper's scenario (``"scenario 'nominal', 1 s,
        no fault"``); the text then opens with a warning that the rows are not comparable.
    """
    shown = [m for m in metrics if m in PAPER_METRICS] or list(PAPER_METRICS)
    out = []
    if unlike_paper is not None:
        scenario = scenarios.paper()
        faults = ", ".join(f"{f.magnitude:g} N m on joint {f.joint} at {f.onset:g} s"
                           for f in scenario.faults)
        out += [f"**Not comparable: this run is {unlike_paper}, not the paper's scenario** "
                f"({scenario.duration:g} s, faults of {faults}; run `puma-eval --compare-paper` "
                "without --scenario, --duration or --episodes to compare like with like).", ""]
    out += ["The paper's Table 1 (Rahali et al. 2025, section 5) and ours, same indices and "
            "units:", ""]
    for block in _blocks(shown):
        header = ["Source", "Controller", *(h for m in block for h in _metric_headers(m, 3))]
        rows = [["paper", name, *(f"{v:g}" for m in block for v in values[m])]
                for name, values in paper.TABLE1.items()]
        rows += [["ours", label(s.controller),
                  *(_cell_text(c, _spread(summaries), _PLAIN) for m in block
                    for c in s.cells[m])] for s in summaries]
        out += [_markdown_grid(header, rows, "ll" + "r" * 3 * len(block)), ""]
    out.append("Why the absolute values differ:")
    out += [f"- {reason}" for reason in paper.DIFFERENCES]
    out += ["", "What the paper's own numbers imply:"]
    out += [f"- {line}" for line in paper.implications()]
    return "\n".join(out) + "\n"
