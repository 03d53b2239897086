"""The generalized-momentum residual with a two-sided CUSUM decision (Page 1954).

The residual r is :mod:`agents.detectors.momentum`'s. Page's cumulative sums, per joint,

    g+_k = max(0, g+_(k-1) + (r_k - nu) dt),     g-_k = max(0, g-_(k-1) + (-r_k - nu) dt),

accumulate the part of r beyond the drift nu (N m) and forget what stays within it; an alarm
is g+ > h or g- > h (N m s). A fault of size F > nu is detected after about h / (F - nu)
seconds (once r has risen), and the noise of r, short-lived, stays under h where a fixed
threshold on r itself would have to stand above its peaks (E. S. Page, "Continuous inspection
schemes", Biometrika 41(1/2), 1954). Where the alarm ends the sums fall back at the rate
|r| + nu at most.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.detectors.base import (CONSISTENCY_STATE, Detector, DetectorParams,
                                   consistency_law, joint_kind, momentum_terms)
from agents.detectors.momentum import OBSERVER_STATE, observer_law
from agents.detectors.registry import register
from puma_env.typing import Vector3

__all__ = ["CUSUM_STATE", "Cusum", "CusumParams", "cusum_law", "cusum_update"]

#: State entries of :func:`cusum_law` per joint (after the observer's).
CUSUM_STATE = 2


@dataclass(frozen=True)
class CusumParams(DetectorParams):
    """Parameters of :class:`Cusum`, per joint: the observer's gain K_O (1/s), the drift nu
    (N m) and the threshold h (N m s), chosen on the fault-free calibration set
    (``tools/calibrate_detectors.py``, docs/fdi.md "Thresholds"). Joint 3's h is large: a
    payload holds its |r| above nu for seconds, and the sum of that sets h."""

    observer_gain: Vector3 = (20.0, 20.0, 20.0)  # 1/s
    drift: Vector3 = (22.52, 48.94, 31.44)  # N m, 0.75 x the fault-free peak of |r|
    threshold: Vector3 = (0.009383, 0.02117, 14.91)  # N m s, 1.25 x the fault-free peak sum


def cusum_law(r, s, drift, threshold, dt):
    """One step of the two-sided CUSUM of one joint, elementwise; ``s[0:2]`` = (g+, g-).
    Returns the score max(g+, g-) / h (an alarm above 1)."""
    s[0] = np.maximum(0.0, s[0] + (r - drift) * dt)
    s[1] = np.maximum(0.0, s[1] + (-r - drift) * dt)
    return np.maximum(s[0], s[1]) / threshold


def cusum_update(q1, q2, q3, qd1, qd2, qd3, u, state, params, dt, out):
    """The update law of :class:`Cusum` (:attr:`agents.detectors.base.Detector.update_law`).

    Parameter rows: consistency, consistency_hold, observer_gain, drift, threshold, torque
    limit.
    """
    q, qd = (q1, q2, q3), (qd1, qd2, qd3)
    p1, p2, p3, b1, b2, b3 = momentum_terms(q1, q2, q3, qd1, qd2, qd3)
    p, beta = (p1, p2, p3), (b1, b2, b3)
    for j in range(3):
        s = state[j]
        r = observer_law(p[j], beta[j], u[j], s, params[2, j], params[5, j], dt)
        score = cusum_law(r, s[OBSERVER_STATE:], params[3, j], params[4, j], dt)
        alarm = 1.0 * (score > 1.0)
        sensor = consistency_law(q[j], qd[j], s[OBSERVER_STATE + CUSUM_STATE:], params[0, j],
                                 params[1, j], dt)
        out[0, j], out[1, j], out[2, j], out[3, j] = alarm, joint_kind(alarm, sensor), r, score


@register("cusum")
class Cusum(Detector):
    """Generalized-momentum residual with a two-sided CUSUM; the estimate is r (N m)."""

    name = "cusum"
    label = "Momentum + CUSUM"
    color = "tab:orange"
    params_class = CusumParams
    update_law = staticmethod(cusum_update)
    helpers = (observer_law, cusum_law)
    state_size = OBSERVER_STATE + CUSUM_STATE + CONSISTENCY_STATE
