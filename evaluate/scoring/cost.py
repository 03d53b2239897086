"""The cost of an episode, and the mean that aggregates costs: what tuning and the leaderboard rank.

A completed episode costs its summed IAE; a lost one (diverged or failed) that plus a penalty
for the time it lost (:func:`episode_cost`). Costs of many episodes are aggregated by their
geometric mean (``docs/tuning.md``: why).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from evaluate.scoring.metrics import EpisodeMetrics

__all__ = ["LOST_ERROR", "LOST_MARGIN", "Outcome", "episode_cost", "episode_effort",
           "geometric_mean"]


class Outcome(Protocol):
    """What a cost reads of an episode's result (:class:`evaluate.running.episode.EpisodeResult`)."""

    status: str  # "ok", "diverged" or "failed"
    metrics: EpisodeMetrics | None  # of the finite part of the run
    end_time: float  # s

#: A diverged or failed episode costs as if each joint erred by LOST_ERROR from its end to
#: the end of the episode, and LOST_MARGIN longer: the env's divergence bound on |q|.
LOST_ERROR = 4.0 * math.pi  # rad
LOST_MARGIN = 1.0  # s, so that even a divergence at the last step costs 3 LOST_ERROR x 1 s


def episode_cost(result: Outcome, duration: float) -> float:
    """The tuning cost of one episode (rad s): the summed IAE over joints of its finite part,
    plus, if it diverged or failed, ``3 LOST_ERROR (duration - end_time + LOST_MARGIN)``: as
    if each joint erred by :data:`LOST_ERROR` from then on, and :data:`LOST_MARGIN` longer."""
    iae = 0.0 if result.metrics is None else float(sum(result.metrics.iae))
    if result.status == "ok":
        return iae
    return iae + 3 * LOST_ERROR * (max(duration - result.end_time, 0.0) + LOST_MARGIN)


def geometric_mean(values: Sequence[float]) -> float:
    """exp(mean(log(values))) of positive values: every episode weighs by its ratio, so the
    few hardest episodes, orders of magnitude above the others, do not decide alone."""
    return float(np.exp(np.mean(np.log(values))))


def episode_effort(result: Outcome) -> float:
    """The summed torque total variation per second over joints (N m/s) of the finite part."""
    return 0.0 if result.metrics is None else float(sum(result.metrics.chattering))
