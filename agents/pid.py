"""Independent-joint PID control with conditional-integration anti-windup.

The paper's "PID controller [2, 3]" baseline: each joint is its own PID loop on its own
tracking error, with no model of the arm (no gravity compensation, no decoupling),

    u = K_p e + K_i z + K_d e',        z = int_0^t e dt,      e = q_d - q  (eq. 8),

as in the decentralised joint control of Spong, Hutchinson and Vidyasagar, *Robot Modeling
and Control*, 2006, sec. 6.3 (PID with the coupling and gravity treated as a disturbance
that the integral rejects).

Integral state. ``z`` is integrated with the controller's period dt by the forward
(rectangular) Euler rule: the command at step k uses z_k, then z_{k+1} = z_k + dt e_k.
:meth:`PID.reset` sets z = 0.

Anti-windup: conditional integration (clamping). Joint j's integral is frozen for a step
when its unclamped command is at or beyond the torque limit *and* its error would drive the
command further out (sign(e_j) = sign(u_j), since K_i > 0). Integration resumes as soon as the
command is back inside the limit or the error changes sign. The command itself is returned
unclipped; the env saturates it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from agents.controller import Controller
from agents.gains import PositiveJointGains, Tunable
from agents.registry import register
from puma_env.typing import FloatArray, Vector3

__all__ = ["PID", "PIDGains", "pid_law"]


@dataclass(frozen=True)
class PIDGains(PositiveJointGains):
    """Gains of :class:`PID`, per joint.

    Chosen by pole placement on each joint seen as a rigid inertia m_j: with
    m_j s^2 q = u the PID loop has characteristic polynomial
    m_j s^3 + K_d s^2 + K_p s + K_i, and a triple pole at s = -omega gives

        K_d = 3 m_j omega,   K_p = 3 m_j omega^2,   K_i = m_j omega^3.

    m_j is the nominal AKB inertia diagonal at the paper's q(0) = [-45, -130, 125] deg,
    M_jj = (3.19, 7.42, 1.16) kg m^2, rounded to m = (3.2, 7.4, 1.2); omega = 20 rad/s, the
    same bandwidth as the CTC default. Gravity scale: the largest static gravity torque on
    the path is about 24 N m (joint 2 at q(0)); before the integral takes it over it deflects
    joint 2 by at most 0.27 G / (m omega^2) = 2 mrad, and a gravity torque changing at
    ~20 N m/s during the motion leaves an error of about (dG/dt) / K_i = 0.3 mrad.
    """

    kp: Vector3 = (3840.0, 8880.0, 1440.0)  # N m/rad, 3 m omega^2
    ki: Vector3 = (25600.0, 59200.0, 9600.0)  # N m/(rad s), m omega^3
    kd: Vector3 = (192.0, 444.0, 72.0)  # N m s/rad, 3 m omega

    #: The joint ratios are the inertias m_j of the pole placement: kept. Four decades each
    #: way (K_i: six, since it scales as omega^3).
    search_space: ClassVar = {"kp": Tunable(0.01, 100.0), "ki": Tunable(0.001, 1000.0),
                              "kd": Tunable(0.01, 100.0)}


def pid_law(e, ed, qdd_ref, state, gains, dt):
    """Torque of one joint, K_p e + K_i z + K_d e', and the integral's step (elementwise).

    ``state[0]`` is z; it is frozen while the command winds up against the torque limit,
    ``gains[3]`` (the plant's, :meth:`PID.limit_table`).
    """
    kp, ki, kd, limit = gains[0], gains[1], gains[2], gains[3]
    z = state[0]
    u = kp * e + ki * z + kd * ed
    winding = (np.abs(u) >= limit) & (e * u > 0.0)  # conditional integration
    state[0] = z + dt * e * (1.0 - winding)  # forward Euler, frozen while winding
    return u


@register("pid")
class PID(Controller):
    """Independent-joint PID with conditional-integration anti-windup; model-free.

    ``state[..., 0]`` is the integral of the tracking error z (rad s), zero at reset.

    Examples
    --------
    >>> import numpy as np
    >>> pid = PID()
    >>> pid.act(np.zeros(15)).tolist()
    [0.0, 0.0, 0.0]
    """

    name = "pid"
    label = "PID"
    color = "tab:green"
    gains_class = PIDGains
    law = staticmethod(pid_law)
    state_size = 1

    def limit_table(self) -> FloatArray:
        """The anti-windup threshold: the plant's torque limit (N m)."""
        return np.array([self.limits.torque_limit])
