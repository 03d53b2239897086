"""Where a tuner may move a controller's gains: the multipliers its gains class declares.

A controller declares its search space beside its gains (:attr:`agents.gains.Gains.search_space`:
a multiplier range per gain, log or linear, joint ratios kept or freed); every multiplier at 1
is its default gains (:func:`default_point`). A study's best point near a bound of a log range
widens that range (:func:`widened`), and a selected point near a bound is reported
(:func:`edge_warnings`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from agents.gains import Tunable
from agents.registry import gains_class_of

__all__ = ["EDGE_FRACTION", "WIDEN_FACTOR", "default_point", "distributions", "edge_warnings",
           "edges", "search_space", "suggest", "widened"]

#: A multiplier within this fraction of its range (on the log scale for a log range) of a
#: bound is reported as sitting on the edge, and its range is widened (:func:`widened`).
EDGE_FRACTION = 0.02
#: A log range whose optimum sits near a bound is extended this many times beyond it.
WIDEN_FACTOR = 10.0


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


def suggest(trial: Any, space: Mapping[str, Tunable]) -> dict[str, float]:
    """The multipliers of an Optuna trial, one ``suggest_float`` per parameter of ``space``."""
    return {name: trial.suggest_float(name, t.low, t.high, log=t.log)
            for name, t in space.items()}


def distributions(space: Mapping[str, Tunable]) -> dict[str, Any]:
    """The Optuna distributions of ``space`` (for trials copied into a widened study)."""
    from optuna.distributions import FloatDistribution

    return {name: FloatDistribution(t.low, t.high, log=t.log) for name, t in space.items()}


def default_point(controller: str) -> dict[str, float]:
    """Every multiplier at 1: the default gains (trial 0 of every study)."""
    return {name: 1.0 for name in search_space(controller)}


def edges(space: Mapping[str, Tunable], multipliers: Mapping[str, float]
          ) -> list[tuple[str, str]]:
    """The ``(parameter, "lower" | "upper")`` of every multiplier within
    :data:`EDGE_FRACTION` of a bound of its range (on the log scale for a log range)."""
    near = []
    for name, t in space.items():
        scale = np.log if t.log else (lambda x: x)
        position = (scale(multipliers[name]) - scale(t.low)) / (scale(t.high) - scale(t.low))
        if position <= EDGE_FRACTION:
            near.append((name, "lower"))
        elif position >= 1.0 - EDGE_FRACTION:
            near.append((name, "upper"))
    return near


def edge_warnings(controller: str, space: Mapping[str, Tunable],
                  multipliers: Mapping[str, float]) -> list[str]:
    """:func:`edges` of a selected point, as sentences."""
    return [f"{controller}.{name} at the {side} edge of its range: multiplier "
            f"{multipliers[name]:.4g} in [{space[name].low:g}, {space[name].high:g}]"
            for name, side in edges(space, multipliers)]


def widened(space: Mapping[str, Tunable], multipliers: Mapping[str, float]
            ) -> dict[str, Tunable] | None:
    """The space with every log range whose bound ``multipliers`` sit near (:func:`edges`)
    extended :data:`WIDEN_FACTOR` times beyond that bound; None if none is.

    Linear ranges are shape parameters bounded by the law's validity (NFTSMC's l_2 must stay
    in (1, 2)), so they are not widened: an edge there is reported, not followed.
    """
    grown = dict(space)
    for name, side in edges(space, multipliers):
        t = space[name]
        if not t.log:
            continue
        grown[name] = (replace(t, low=t.low / WIDEN_FACTOR) if side == "lower"
                       else replace(t, high=t.high * WIDEN_FACTOR))
    return grown if grown != dict(space) else None
