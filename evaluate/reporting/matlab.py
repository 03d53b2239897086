"""MATLAB files: a trajectory record and the results table as ``.mat`` (``scipy.io.savemat``).

:func:`save_trajectory` writes one :class:`evaluate.running.trajectory.Trajectory`, :func:`save_table`
the rows of the results table; ``puma-eval --out DIR`` writes both
(``trajectories/<controller>.mat`` and ``table.mat``). The files are MATLAB 5 format, which
MATLAB (``load``), Octave and ``scipy.io.loadmat`` read. Both carry their units (a
``units`` struct in a trajectory, a ``unit`` field per metric in the table), so the
variables explain themselves; docs/evaluation.md lists them and gives a MATLAB example.

Conventions: per-joint series are ``rows x 3`` matrices, scalar series column vectors; a
missing number is ``NaN`` (MATLAB's own missing value), a missing text ``''``, a missing seed
``[]``; lists of names are cell arrays; flags are logical.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.io

from evaluate.reporting.cells import label
from evaluate.reporting.summary import ControllerSummary
from evaluate.reporting.tables import PAPER_METRICS
from evaluate.running.trajectory import STATE_SERIES, STEP_SERIES, Trajectory
from evaluate.scoring.metrics import METRICS

__all__ = ["save_table", "save_trajectory", "table_variables", "trajectory_variables"]


def _cell(texts: Sequence[str]) -> np.ndarray:
    """A column cell array of strings (a plain list would become a padded char matrix)."""
    cell = np.empty((len(texts), 1), dtype=object)
    cell[:, 0] = list(texts)
    return cell


def _number(value: float | None) -> float:
    return np.nan if value is None else float(value)


def trajectory_variables(trajectory: Trajectory) -> dict[str, Any]:
    """The variables of :func:`save_trajectory`, as ``scipy.io.savemat`` takes them.

    Every array of the record under its field name (state arrays ``T+1`` rows, step arrays
    ``T``, see :mod:`evaluate.running.episode`), ``units`` (field name -> unit), and the metadata:
    ``controller``, ``status``, ``end_time`` (s), ``diverged``, ``divergence_time`` (s, NaN if
    it did not diverge), ``error`` (``''`` if none), ``seed`` (``[]`` if none),
    ``fault_onsets`` (s), and ``scenario_json`` and ``controller_config_json``, JSON text
    (MATLAB: ``jsondecode``).
    """
    series = {**STATE_SERIES, **STEP_SERIES}
    return {
        **{name: np.asarray(getattr(trajectory, name), dtype=float) for name in series},
        "units": dict(series),
        "controller": trajectory.controller,
        "status": trajectory.status,
        "end_time": trajectory.end_time,
        "diverged": np.bool_(trajectory.diverged),
        "divergence_time": _number(trajectory.divergence_time),
        "error": trajectory.error or "",
        "seed": np.zeros((0, 0)) if trajectory.seed is None else float(trajectory.seed),
        "fault_onsets": np.array(trajectory.fault_onsets, dtype=float),
        "scenario_json": json.dumps(trajectory.scenario),
        "controller_config_json": json.dumps(trajectory.controller_config),
    }


def save_trajectory(trajectory: Trajectory, path: str | os.PathLike[str]) -> None:
    """Write a trajectory record as a compressed ``.mat`` file (:func:`trajectory_variables`).

    Examples
    --------
    In MATLAB, the tracking errors and the applied torque (one row fewer: row k acts from
    ``time(k)`` to ``time(k+1)``)::

        tr = load('trajectories/aft2ftsmc.mat');
        plot(tr.time, tr.tracking_error);
        stairs(tr.time(1:end-1), tr.torque_applied);
    """
    scipy.io.savemat(path, trajectory_variables(trajectory), do_compression=True,
                     oned_as="column")


def table_variables(summaries: Sequence[ControllerSummary],
                    metrics: Sequence[str] = PAPER_METRICS,
                    context: dict[str, Any] | None = None) -> dict[str, Any]:
    """The variables of :func:`save_table`, as ``scipy.io.savemat`` takes them.

    One row per controller, in the table's order: ``controllers`` (registered names) and
    ``labels`` (display names), cell arrays; ``status`` (cell array), ``n_episodes``,
    ``n_ok``, ``n_diverged``, ``n_failed``; and ``metrics``, a struct with one field per
    metric key (``metrics.iae``, ...), each a struct of ``label``, ``unit``,
    ``description`` and ``controllers x joints`` matrices ``mean``, ``std`` (NaN where there
    is no value), ``rank``, ``episode_rank``, ``best`` and ``partial`` (logical), as in the
    table's JSON. The context (``scenario``, ``seed``, ``episodes``) is added as it is given.
    """
    def matrix(metric: str, attribute: str) -> np.ndarray:
        return np.array([[getattr(c, attribute) for c in s.cells[metric]] for s in summaries])

    def values(metric: str, attribute: str) -> np.ndarray:
        return np.array([[_number(getattr(c, attribute)) for c in s.cells[metric]]
                         for s in summaries], dtype=float)

    return {
        **(context or {}),
        "controllers": _cell([s.controller for s in summaries]),
        "labels": _cell([label(s.controller) for s in summaries]),
        "status": _cell([s.status for s in summaries]),
        **{count: np.array([getattr(s, count) for s in summaries], dtype=float)
           for count in ("n_episodes", "n_ok", "n_diverged", "n_failed")},
        "metrics": {m: {**METRICS[m]._asdict(), "mean": values(m, "mean"),
                        "std": values(m, "std"), "rank": matrix(m, "rank").astype(float),
                        "episode_rank": matrix(m, "episode_rank").astype(float),
                        "best": matrix(m, "best").astype(bool),
                        "partial": matrix(m, "partial").astype(bool)}
                    for m in metrics},
    }


def save_table(summaries: Sequence[ControllerSummary], path: str | os.PathLike[str],
               metrics: Sequence[str] = PAPER_METRICS,
               context: dict[str, Any] | None = None) -> None:
    """Write the results table as a ``.mat`` file (:func:`table_variables`).

    Examples
    --------
    In MATLAB, the IAE of every controller, one group of bars per joint::

        T = load('table.mat');
        bar(T.metrics.iae.mean');
        legend(T.labels); ylabel(['IAE (' T.metrics.iae.unit ')']);
    """
    scipy.io.savemat(path, table_variables(summaries, metrics, context), do_compression=True,
                     oned_as="column")
