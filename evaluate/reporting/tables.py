"""The results table (the paper's Table 1 analog) as markdown, CSV, JSON or LaTeX.

Every renderer reads a list of :class:`evaluate.reporting.summary.ControllerSummary` rows and the
metric names to show (the paper's IAE, ISE, IATE and ISV by default). Columns are (metric,
joint) pairs, labelled with the metric's unit from :data:`evaluate.scoring.metrics.METRICS`; the best
value of each column (rank 1, see :mod:`evaluate.studies.montecarlo`) is marked: bold in markdown and
LaTeX, ``best = true`` in CSV and JSON. A study of several episodes (Monte Carlo) shows
``mean [low, high]`` (the bootstrap confidence interval of the mean), ``*`` where the
difference from the column's best is significant, a legend line, a row of the Friedman tests'
p-values under each block and the reasons of any statistic that could not be computed
(:mod:`evaluate.scoring.significance`); CSV and JSON hold every statistic, with the standard deviation and
the interquartile mean. A single episode's table has no statistics.

* markdown: the paper's layout, two metrics per block, a status column, then a rank table.
* CSV: long ("tidy") format, one row per controller, metric and joint, numbers in full
  precision, so that spreadsheets and pandas read it without parsing marks out of cells.
* JSON: one object with the context, the metric units, the statistics' levels and, per
  controller, every metric for every joint (mean, std, rank, ..., the statistics); strict JSON
  (no NaN).
* LaTeX: a booktabs ``tabular`` in the paper's layout (needs ``\\usepackage{booktabs}``).

:func:`compare_paper` prints the paper's Table 1 beside ours, with the reasons the absolute
values differ and what the paper's own numbers imply (:mod:`evaluate.reporting.paper_table`).
"""

from __future__ import annotations

import csv
import io
import json
import re
from collections.abc import Sequence
from typing import Any

from evaluate.reporting import paper_table
from evaluate.reporting.cells import (Style, blocks, cell_text, friedman_text, has_spread, label,
                                      legend, n_joints, not_computed, title)
from evaluate.reporting.summary import ControllerSummary
from evaluate.scoring.metrics import METRICS
from puma_env.episodes import scenarios

__all__ = ["CSV_COLUMNS", "FORMATS", "LATEX_PREAMBLE_NOTE", "PAPER_METRICS", "STATISTICS",
           "compare_paper", "rank_statement", "render", "to_csv", "to_dict", "to_json",
           "to_latex", "to_markdown"]

PAPER_METRICS = ("iae", "ise", "iate", "isv")
"""The indices of the paper's Table 1, eq. (50)-(53)."""

FORMATS = ("markdown", "csv", "json", "latex")

_MARKDOWN = Style("**{}**", "†", "*", "+", "–")
_PLAIN = Style("{}", "†", "*", "+", "–")
_LATEX = Style(r"\textbf{{{}}}", r"$^\dagger$", r"$^{*}$", r"$^{+}$", "--")


# --- markdown ---------------------------------------------------------------------------------


def _markdown_grid(header: list[str], rows: list[list[str]], align: str) -> str:
    """A pipe table; ``align`` has one letter a column, ``l`` (text) or ``r`` (numbers)."""
    rules = [{"l": "---", "r": "---:", "c": ":---:"}[a] for a in align]
    escape = lambda cells: [cell.replace("|", "\\|") for cell in cells]  # noqa: E731
    lines = [escape(header), rules, *map(escape, rows)]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def _metric_headers(metric: str, joints: int) -> list[str]:
    info = METRICS[metric]
    return [f"{info.label} j{j + 1} ({info.unit})" for j in range(joints)]


def to_markdown(summaries: Sequence[ControllerSummary], metrics: Sequence[str] = PAPER_METRICS,
                context: dict[str, Any] | None = None) -> str:
    """The table in the paper's layout (two metrics a block), then every controller's ranks.

    Parameters
    ----------
    summaries : sequence of ControllerSummary
        The rows.
    metrics : sequence of str
        Keys of :data:`evaluate.scoring.metrics.METRICS`, in column order.
    context : dict, optional
        Shown in the title (scenario, seed, ...).

    Returns
    -------
    str
    """
    spread = has_spread(summaries)
    n = n_joints(summaries, metrics)
    out = [title(context or {}, summaries), ""]
    if spread:
        out += [legend(summaries), ""]
    for b, block in enumerate(blocks(metrics)):
        header = ["Controller", *(h for m in block for h in _metric_headers(m, n))]
        rows = [[s.label,
                 *(cell_text(c, spread, _MARKDOWN) for m in block for c in s.cells[m])]
                for s in summaries]
        if b == 0:
            header.append("Status")
            for row, s in zip(rows, summaries):
                row.append(s.status)
        if spread:
            rows.append(["Friedman p",
                         *(friedman_text(c) for m in block for c in summaries[0].cells[m]),
                         *([""] if b == 0 else [])])
        align = "l" + "r" * n * len(block) + ("l" if b == 0 else "")
        out += [_markdown_grid(header, rows, align), ""]
    missing = not_computed(summaries, metrics) if spread else []
    if missing:
        out += ["Not computed:", *(f"- {line}" for line in missing), ""]
    out += [f"Ranks per joint (1 = best of {len(summaries)}), j1 / j2 / j3:", ""]
    header = ["Controller", *(METRICS[m].label for m in metrics), "Mean rank"]
    rows = [[s.label, *(" / ".join(str(c.rank) for c in s.cells[m]) for m in metrics),
             f"{_mean_rank(s, metrics):.2f}"] for s in summaries]
    out.append(_markdown_grid(header, rows, "l" + "c" * len(metrics) + "r"))
    notes = [f"- {s.label}: {'; '.join(s.notes)}" for s in summaries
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

#: The statistics of a cell, in CSV columns and JSON keys (:class:`evaluate.reporting.summary.Cell`).
STATISTICS = ("iqm", "ci_low", "ci_high", "p_value", "p_value_holm", "significant_vs_best",
              "direction_vs_best", "friedman_p", "ci_note", "test_note", "friedman_note")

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
                    s.controller, s.label, s.status, METRICS[m].label,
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
                "label": s.label,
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
    spread = has_spread(summaries)
    n = n_joints(summaries, metrics)
    metric_blocks = blocks(metrics)
    width = 1 + n * max(len(b) for b in metric_blocks)
    caption = title(context or {}, summaries) + (f" {legend(summaries)}" if spread else "")
    lines = [LATEX_PREAMBLE_NOTE, r"\begin{table}", r"\centering",
             rf"\caption{{{_latex_escape(caption)}}}",
             rf"\begin{{tabular}}{{l{'r' * (width - 1)}}}", r"\toprule"]
    for b, block in enumerate(metric_blocks):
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
            cells = " & ".join(cell_text(c, spread, _LATEX) for m in block for c in s.cells[m])
            lines.append(rf"{_latex_escape(s.label)} & {cells} \\")
        if spread:
            p_values = " & ".join(friedman_text(c) for m in block for c in summaries[0].cells[m])
            lines.append(rf"Friedman $p$ & {p_values} \\")
    lines.append(r"\bottomrule")
    footnotes = [f"{s.label}: {s.status}" for s in summaries
                 if s.status != "ok" and not s.status.endswith(" ok")]
    if spread:
        footnotes += [f"Not computed: {line}" for line in not_computed(summaries, metrics)]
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
    for block in blocks(shown):
        header = ["Source", "Controller", *(h for m in block for h in _metric_headers(m, 3))]
        rows = [["paper", name, *(f"{v:g}" for m in block for v in values[m])]
                for name, values in paper_table.TABLE1.items()]
        rows += [["ours", s.label,
                  *(cell_text(c, has_spread(summaries), _PLAIN) for m in block
                    for c in s.cells[m])] for s in summaries]
        out += [_markdown_grid(header, rows, "ll" + "r" * 3 * len(block)), ""]
    out.append("Why the absolute values differ:")
    out += [f"- {reason}" for reason in paper_table.DIFFERENCES]
    out += ["", "What the paper's own numbers imply:"]
    out += [f"- {line}" for line in paper_table.implications()]
    return "\n".join(out) + "\n"
