"""The FDI study's outputs: the table of the detectors (markdown, JSON) and the figure of their
detection delay against their false-alarm rate over a threshold sweep.

Pure functions of the episodes' FDI records (:class:`evaluate.scoring.fdi.EpisodeFdi`, their
sweeps) and of the summaries and curves :mod:`evaluate.scoring.fdi` computes from them; the
figure is drawn with matplotlib's object API (no ``pyplot``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evaluate.reporting.style import DPI
from evaluate.scoring.fdi import (ACTUATOR_FAMILY, FDI_METRICS, SENSOR_FAMILY, EpisodeFdi,
                                  fdi_summary, sweep_curve)

__all__ = ["FAMILIES", "FDI_FIGURE", "curve_figure", "fdi_document", "fdi_markdown",
           "save_curve_figure"]

#: The figure's file name.
FDI_FIGURE = "fdi_delay_vs_false_alarms.png"
#: The rows of each detector: every event, then the actuator and the sensor faults alone.
FAMILIES = (None, ACTUATOR_FAMILY, SENSOR_FAMILY)


def fdi_document(records: Mapping[str, Sequence[Mapping[str, Any]]], labels: Mapping[str, str],
                 context: Mapping[str, Any],
                 groups: Sequence[str] | None = None) -> dict[str, Any]:
    """The FDI study as one JSON-ready document: per detector its summary
    (:func:`evaluate.scoring.fdi.fdi_summary`) and sweep curve
    (:func:`evaluate.scoring.fdi.sweep_curve`), from each episode's ``{"fdi", "sweep"}``
    record (:meth:`evaluate.running.diagnosis.Diagnosis.result`); the missed events of each
    fault kind (``[missed, events]``) and, with ``groups`` (one name per episode: a suite's
    families), the false alarms and fault-free seconds of each group."""
    detectors = {}
    for name, episodes in records.items():
        fdi = [EpisodeFdi.from_dict(e["fdi"]) for e in episodes]
        missed: dict[str, list[int]] = {}
        for event in (e for record in fdi for e in record.events):
            counts = missed.setdefault(f"{event.family}/{event.kind}", [0, 0])
            counts[0] += event.detection_delay is None
            counts[1] += 1
        by_group: dict[str, list[float]] = {}
        for group, record in zip(groups or (), fdi):
            entry = by_group.setdefault(group, [0, 0.0])
            entry[0] += record.false_alarms
            entry[1] += record.fault_free_time
        detectors[name] = {"label": labels.get(name, name),
                           "summary": {family or "all": fdi_summary(fdi, family=family)
                                       for family in FAMILIES},
                           "curve": sweep_curve([e["sweep"] for e in episodes]),
                           "events": sum(len(e.events) for e in fdi),
                           "missed_by_kind": missed,
                           "false_alarms_by_group": by_group,
                           "fault_free_time_s": sum(e.fault_free_time for e in fdi)}
    return {**context, "metrics": {k: {"unit": u, "definition": d}
                                   for k, (u, d) in FDI_METRICS.items()},
            "detectors": detectors}


def _cell(entry: Mapping[str, Any]) -> str:
    if entry["mean"] is None:
        return "--"
    text = f"{entry['mean']:.3g}"
    if entry["low"] is not None:
        text += f" [{entry['low']:.3g}, {entry['high']:.3g}]"
    return text


def fdi_markdown(document: Mapping[str, Any]) -> str:
    """The FDI table of :func:`fdi_document` in markdown: one row per detector, each metric's
    mean over episodes with its 95 % bootstrap interval."""
    header = (f"FDI table (scenario {document.get('scenario')}, controller "
              f"{document.get('controller')}, {document.get('episodes')} episodes). Mean over "
              "episodes [95 % bootstrap interval].\n\n")
    names = list(FDI_METRICS)
    lines = ["| Detector | faults | " + " | ".join(f"{n.replace('_', ' ')} ({FDI_METRICS[n][0]})"
                                                   for n in names) + " |",
             "| --- | --- | " + " | ".join("---:" for _ in names) + " |"]
    for entry in document["detectors"].values():
        for family, summary in entry["summary"].items():
            cells = [_cell(summary[n]) for n in names]
            lines.append(f"| {entry['label']} | {family} | " + " | ".join(cells) + " |")
    totals = next(iter(document["detectors"].values()))
    header += (f"{totals['events']} fault events; {totals['fault_free_time_s']:.0f} fault-free "
               "seconds. The false-alarm rate is the same in the three rows of a detector.\n\n")
    notes = "\n".join(f"- {n.replace('_', ' ')}: {d}." for n, (_, d) in FDI_METRICS.items())
    return header + "\n".join(lines) + "\n\n" + notes + "\n"


def curve_figure(document: Mapping[str, Any]) -> Figure:
    """Detection delay (s) against false-alarm rate (1/s) of every detector as its threshold
    is scaled from 0.25 to 4 times the shipped one (the shipped threshold marked)."""
    figure = Figure(figsize=(6.4, 4.4))
    FigureCanvasAgg(figure)
    ax = figure.add_subplot()
    for entry in document["detectors"].values():
        curve = entry["curve"]
        points = [(r, d) for r, d in zip(curve["false_alarm_rate"], curve["detection_delay"])
                  if not math.isnan(d)]  # scales with no detection have no delay
        if not points:
            continue
        line, = ax.plot(*zip(*points), marker=".", label=entry["label"])
        shipped = curve["scales"].index(min(curve["scales"], key=lambda s: abs(s - 1.0)))
        ax.plot(curve["false_alarm_rate"][shipped], curve["detection_delay"][shipped],
                marker="o", markersize=9, fillstyle="none", color=line.get_color())
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_xlabel("false alarms per fault-free second (1/s)")
    ax.set_ylabel("mean detection delay (s)")
    ax.set_title("Threshold sweep, 0.25-4 x shipped (circle: shipped)")
    ax.grid(True, alpha=0.3)
    ax.legend()
    figure.tight_layout()
    return figure


def save_curve_figure(document: Mapping[str, Any], path: Path) -> None:
    """Write :func:`curve_figure` as PNG."""
    curve_figure(document).savefig(path, dpi=DPI)
