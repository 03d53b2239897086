"""Where a tuner may move a controller's gains: the multipliers its gains class declares.

A controller declares its search space beside its gains (:attr:`agents.gains.Gains.search_space`:
a multiplier range per gain, log or linear, joint ratios kept or freed); every multiplier at 1
is its default gains (:func:`default_point`), and a selected point near a bound of its range is
reported (:func:`edge_warnings`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.gains import Tunable
from agents.registry import gains_class_of

__all__ = ["EDGE_FRACTION", "default_point", "edge_warnings", "search_space", "suggest"]

#: A multiplier within this fraction of its range (on the log scale for a log range) of a
#: bound is reported as sitting on the edge.
EDGE_FRACTION = 0.02


def search_space(controller: str) -> dict[str, Tunable]:
    """The multipliers a registered controller may tune (``Gains.search_parameters``).

    Raises
    ------
    ValueError
        If the controller has no gains class or declares no search space.
    """
    parameters = gains_class_of(controller).search_parameters()
    if not parameters:
        raise ValueError(f"{controller!r} declares no search space (Gains.search_space)")
    return parameters


def suggest(trial: Any, controller: str) -> dict[str, float]:
    """The multipliers of an Optuna trial, one ``suggest_float`` per search parameter."""
    return {name: trial.suggest_float(name, t.low, t.high, log=t.log)
            for name, t in search_space(controller).items()}


def default_point(controller: str) -> dict[str, float]:
    """Every multiplier at 1: the default gains (trial 0 of every study)."""
    return {name: 1.0 for name in search_space(controller)}


def edge_warnings(controller: str, multipliers: Mapping[str, float]) -> list[str]:
    """The multipliers within :data:`EDGE_FRACTION` of a bound of their range, as sentences."""
    warnings = []
    for name, t in search_space(controller).items():
        value = multipliers[name]
        scale = np.log if t.log else (lambda x: x)
        position = (scale(value) - scale(t.low)) / (scale(t.high) - scale(t.low))
        for side, near in (("lower", position <= EDGE_FRACTION),
                           ("upper", position >= 1.0 - EDGE_FRACTION)):
            if near:
                warnings.append(f"{controller}.{name} at the {side} edge of its range: "
                                f"multiplier {value:.4g} in [{t.low:g}, {t.high:g}]")
    return warnings
