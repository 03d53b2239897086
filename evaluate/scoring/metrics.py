"""What an episode's metrics are: their names, units and descriptions, and their records.

:data:`METRICS` and :data:`FAULT_METRICS` are keyed by the field names of
:class:`EpisodeMetrics` and :class:`FaultMetrics`, so that tables and figures label their
columns from one place. Two paths fill the records with the same numbers:
:func:`evaluate.scoring.offline.compute_metrics` from a recorded trajectory, and
:class:`evaluate.scoring.online.RunningMetrics` step by step, without recording one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

__all__ = ["DEFAULT_SETTLE_THRESHOLD", "FAULT_METRICS", "METRICS", "EpisodeMetrics",
           "FaultMetrics", "MetricInfo"]

DEFAULT_SETTLE_THRESHOLD = 1e-2  # rad (about 0.57 deg), |e| below which a joint has recovered


class MetricInfo(NamedTuple):
    """How to present one metric: a short label, its SI unit and a one-line description."""

    label: str
    unit: str
    description: str


METRICS: dict[str, MetricInfo] = {
    "iae": MetricInfo("IAE", "rad s", "integral of absolute error, eq. (50)"),
    "ise": MetricInfo("ISE", "rad^2 s", "integral of squared error, eq. (51)"),
    "iate": MetricInfo("IATE", "rad s^2", "integral of time-weighted absolute error, eq. (52)"),
    "isv": MetricInfo("ISV", "N^2 m^2 s", "integral of squared control torque, eq. (53)"),
    "rms": MetricInfo("RMS", "rad", "root-mean-square error, sqrt(ISE / duration)"),
    "peak": MetricInfo("max|e|", "rad", "largest absolute error"),
    "chattering": MetricInfo("TV/s", "N m/s", "total variation of the torque per second"),
}
"""Per-joint episode metrics: field name of :class:`EpisodeMetrics` -> label, unit, text."""

FAULT_METRICS: dict[str, MetricInfo] = {
    "peak": MetricInfo("max|e| after fault", "rad", "largest absolute error after the onset"),
    "recovery_time": MetricInfo(
        "t_rec", "s", "time from the onset until |e| stays below the settle threshold"
    ),
}
"""Per-joint, per-onset fault metrics: field name of :class:`FaultMetrics` -> label, unit, text."""


@dataclass(frozen=True)
class FaultMetrics:
    """Response of each joint to one actuator-fault onset.

    Attributes
    ----------
    onset : float
        Fault onset time (s).
    peak : tuple of float
        Per joint, the largest ``|e|`` on the samples at or after the onset (rad).
    recovery_time : tuple of float
        Per joint, the time from the onset to the first sample from which ``|e|`` stays below
        the settle threshold until the end of the evaluated window (s); 0 if it never rose to
        the threshold. For a joint that has not recovered by the end of the window it is the
        time from the onset to that end, a lower bound, and ``recovered`` is False: the value is
        always finite, so tables never show ``inf`` or ``NaN``.
    recovered : tuple of bool
        Per joint, whether ``|e|`` is below the settle threshold at the end of the window.
    """

    onset: float
    peak: tuple[float, ...]
    recovery_time: tuple[float, ...]
    recovered: tuple[bool, ...]

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dictionary of the fields."""
        return {
            "onset": self.onset,
            "peak": list(self.peak),
            "recovery_time": list(self.recovery_time),
            "recovered": list(self.recovered),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "FaultMetrics":
        """Inverse of :meth:`to_dict`."""
        return cls(onset=float(data["onset"]), peak=tuple(map(float, data["peak"])),
                   recovery_time=tuple(map(float, data["recovery_time"])),
                   recovered=tuple(map(bool, data["recovered"])))


@dataclass(frozen=True)
class EpisodeMetrics:
    """Every metric of one episode; each per-joint field is a tuple of ``n`` floats.

    Attributes
    ----------
    iae, ise, iate, isv : tuple of float
        The paper's indices, eq. (50)-(53), per joint (units in :data:`METRICS`).
    rms : tuple of float
        Root-mean-square error per joint (rad).
    peak : tuple of float
        Largest ``|e|`` per joint (rad).
    chattering : tuple of float
        Chattering index of the torque per joint, see :func:`chattering_index` (N m/s).
    faults : tuple of FaultMetrics
        One entry per fault onset, in the order given.
    t_start, t_end : float
        First and last sample times of the evaluated window (s).
    settle_threshold : float
        Threshold on ``|e|`` used for the recovery times (rad).
    """

    iae: tuple[float, ...]
    ise: tuple[float, ...]
    iate: tuple[float, ...]
    isv: tuple[float, ...]
    rms: tuple[float, ...]
    peak: tuple[float, ...]
    chattering: tuple[float, ...]
    faults: tuple[FaultMetrics, ...]
    t_start: float
    t_end: float
    settle_threshold: float

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dictionary; metric keys are those of :data:`METRICS`."""
        out: dict[str, Any] = {name: list(getattr(self, name)) for name in METRICS}
        out["faults"] = [fault.to_dict() for fault in self.faults]
        out["t_start"] = self.t_start
        out["t_end"] = self.t_end
        out["settle_threshold"] = self.settle_threshold
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "EpisodeMetrics":
        """Inverse of :meth:`to_dict` (floats round-trip exactly through JSON)."""
        return cls(**{name: tuple(map(float, data[name])) for name in METRICS},
                   faults=tuple(FaultMetrics.from_dict(f) for f in data["faults"]),
                   t_start=float(data["t_start"]), t_end=float(data["t_end"]),
                   settle_threshold=float(data["settle_threshold"]))
