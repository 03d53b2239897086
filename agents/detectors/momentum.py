"""The generalized-momentum residual with a fixed threshold (De Luca and Mattone 2003, 2005).

With the generalized momentum p = M(q) q' of the arm, eq. (1) gives p' = tau - beta(q, q')
+ tau_f, beta = G(q) - C(q, q')^T q' (C the Christoffel matrix, so dM/dt = C + C^T), where
tau_f is every torque the model does not know: an actuator fault, the payload, a disturbance.
The residual

    r(t) = K_O [ p(t) - p(0) - int_0^t (tau - beta + r) ds ]

obeys r' = K_O (tau_f - r): per joint, a first-order low-pass of the unknown torque, time
constant 1 / K_O, decoupled, with no joint acceleration (De Luca and Mattone, ICRA 2003,
"Actuator failure detection and isolation using generalized momenta"; ICRA 2005, "Sensorless
robot collision detection and hybrid force/motion control"). An alarm is |r_j| > threshold_j.

Discrete form, at the controller's period dt: the integral by the trapezoidal rule on beta
(tau is held over the step; r by its last value), so that without an unknown torque r stays at
the integration error of the measured motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.detectors.base import (CONSISTENCY_STATE, Detector, DetectorParams,
                                   consistency_law, joint_kind, momentum_terms)
from agents.detectors.registry import register
from puma_env.typing import Vector3

__all__ = ["OBSERVER_STATE", "Momentum", "MomentumParams", "momentum_update", "observer_law"]

#: State entries of :func:`observer_law` per joint (first in the row).
OBSERVER_STATE = 6


@dataclass(frozen=True)
class MomentumParams(DetectorParams):
    """Parameters of :class:`Momentum`, per joint.

    ``observer_gain`` K_O = 20 1/s (time constant 50 ms): the residual's noise is K_O times
    the momentum's (M q' with the rate's noise), so a faster observer pays in threshold.
    ``threshold``: 1.25 times the largest |r| on 72 fault-free episodes with payloads,
    disturbances and noise, disjoint from ftc-v1 (``tools/calibrate_detectors.py``,
    docs/fdi.md "Thresholds"); the payload's torque, unknown to the model, sets most of it.
    """

    observer_gain: Vector3 = (20.0, 20.0, 20.0)  # 1/s
    threshold: Vector3 = (37.54, 81.57, 52.40)  # N m, 1.25 x the fault-free peak


def observer_law(p, beta, u, s, gain, limit, dt):
    """One step of the momentum residual of one joint (module docstring), elementwise.

    ``s[0:6]`` = (p(0), the integral, beta and r of the last update, the saturated torque that
    acts until the next update, started). Returns r (N m).
    """
    started = s[5]
    integral = started * (s[1] + dt * (s[4] - 0.5 * (s[2] + beta) + s[3]))  # trapezoid on beta
    p0 = started * s[0] + (1.0 - started) * p
    r = gain * (p - p0 - integral)
    s[0], s[1], s[2], s[3], s[5] = p0, integral, beta, r, 1.0
    s[4] = np.minimum(np.maximum(u, -limit), limit)  # saturated as the env saturates it
    return r


def momentum_update(q1, q2, q3, qd1, qd2, qd3, u, state, params, dt, out):
    """The update law of :class:`Momentum` (:attr:`agents.detectors.base.Detector.update_law`).

    Parameter rows: consistency, consistency_hold, observer_gain, threshold, torque limit.
    """
    q, qd = (q1, q2, q3), (qd1, qd2, qd3)
    p1, p2, p3, b1, b2, b3 = momentum_terms(q1, q2, q3, qd1, qd2, qd3)
    p, beta = (p1, p2, p3), (b1, b2, b3)
    for j in range(3):
        s = state[j]
        r = observer_law(p[j], beta[j], u[j], s, params[2, j], params[4, j], dt)
        score = np.abs(r) / params[3, j]
        alarm = 1.0 * (score > 1.0)
        sensor = consistency_law(q[j], qd[j], s[OBSERVER_STATE:], params[0, j], params[1, j],
                                 dt)
        out[0, j], out[1, j], out[2, j], out[3, j] = alarm, joint_kind(alarm, sensor), r, score


@register("momentum")
class Momentum(Detector):
    """Generalized-momentum residual, fixed threshold; the estimate is r (N m).

    Examples
    --------
    >>> import numpy as np
    >>> detector = Momentum(num_arms=4)
    >>> detector.update(np.zeros((4, 15)), np.zeros((4, 3))).estimate.shape
    (4, 3)
    """

    name = "momentum"
    label = "Momentum"
    color = "tab:blue"
    params_class = MomentumParams
    update_law = staticmethod(momentum_update)
    helpers = (observer_law,)
    state_size = OBSERVER_STATE + CONSISTENCY_STATE
