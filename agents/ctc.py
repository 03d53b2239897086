"""Computed torque control (CTC): feedback linearisation with the nominal model.

The paper's baseline "computed torque control [9, 10] ... performed by using feedback
linearization". The form is the textbook one (Spong, Hutchinson and Vidyasagar, *Robot
Modeling and Control*, 2006, sec. 8.3 "inverse dynamics"; Craig, *Introduction to Robotics*,
3rd ed., sec. 10.5 "partitioned control"): with e = q_d - q (eq. 8),

    u = M^(q) (q_d'' + K_d e' + K_p e) + C^(q, q') q' + G^(q),

where M^, C^, G^ are the nominal AKB model (no payload, no fault knowledge). If the model were
exact and there were no fault or disturbance, substituting u into eq. (1) gives, per joint,

    e'' + K_d e' + K_p e = 0,

so K_p = omega_n^2 and K_d = 2 omega_n make every joint a critically damped second-order
error system with natural frequency omega_n. Any mismatch d (fault, payload, disturbance)
enters as e'' + K_d e' + K_p e = -M^{-1} d: there is no integral action, so a constant
bias leaves a constant error of about M^{-1} d / K_p.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from agents.controller import Controller
from agents.gains import PositiveJointGains, Tunable
from agents.registry import register
from puma_env.typing import Vector3

__all__ = ["CTC", "CTCGains", "ctc_law"]


@dataclass(frozen=True)
class CTCGains(PositiveJointGains):
    """Gains of :class:`CTC`, per joint.

    The defaults place both error poles of every joint at s = -omega_n with omega_n = 20 rad/s:
    K_p = omega_n^2 = 400 1/s^2, K_d = 2 omega_n = 40 1/s. Reasons: 20 rad/s is about 16
    times the reference's fundamental (2 pi / t_f = 1.26 rad/s, t_f = 5 s), so the loop
    tracks the cycloid closely, and omega_n dt = 0.02 at the 1 ms period, far from the
    sampling limit; textbook CTC examples use omega_n of 10-30 rad/s.
    """

    kp: Vector3 = (400.0, 400.0, 400.0)  # 1/s^2, omega_n^2
    kd: Vector3 = (40.0, 40.0, 40.0)  # 1/s, 2 zeta omega_n with zeta = 1

    #: Joint by joint: the defaults are equal on every joint by choice, not by physics (the
    #: residual M^-1 d of a fault is largest on joint 3). K_p from omega_n = 2 to 630 rad/s,
    #: K_d up to K_d dt = 4, past the discrete loop's stability at 1 ms.
    search_space: ClassVar = {"kp": Tunable(0.01, 1000.0, per_joint=True),
                              "kd": Tunable(0.01, 100.0, per_joint=True)}


def ctc_law(e, ed, qdd_ref, state, gains, dt):
    """Commanded acceleration of one joint, q_d'' + K_d e' + K_p e (elementwise)."""
    kp, kd = gains[0], gains[1]
    return qdd_ref + kd * ed + kp * e


@register("ctc")
class CTC(Controller):
    """Computed torque control with the nominal model; see the module docstring.

    Examples
    --------
    >>> import numpy as np
    >>> ctc = CTC()
    >>> ctc.act(np.zeros(15)).shape
    (3,)
    """

    name = "ctc"
    label = "CTC"
    color = "tab:blue"
    gains_class = CTCGains
    law = staticmethod(ctc_law)
    model_based = True
