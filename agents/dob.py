"""Disturbance-observer control (DOB): computed torque plus the observer's torque estimate.

The industrial answer to a bias fault (Chen, Ballance, Gawthrop and O'Reilly, "A nonlinear
disturbance observer for robotic manipulators", IEEE Trans. Ind. Electron. 47(4), 2000): a
nominal law, and an observer of the lumped torque the nominal model does not know (actuator
faults, payload, disturbances) whose estimate is cancelled,

    u = u_n - d_hat,   u_n = M(q) (q_d'' + K_d e' + K_p e) + C(q, q') q' + G(q),

u_n the computed torque of :mod:`agents.ctc` on the nominal model and d_hat the
generalized-momentum residual of :mod:`agents.detectors.momentum` (De Luca and Mattone 2003),
which obeys d_hat' = K_O (d - d_hat): the same first-order observer as Chen et al.'s, written
on the momentum so that it needs no acceleration. With d constant, the error system is CTC's,
e'' + K_d e' + K_p e = -M^-1 (d - d_hat), and d - d_hat decays with time constant 1 / K_O:
an integral action on the torque, where CTC alone keeps a steady error.

Saturation and anti-windup. The observer integrates the *saturated* command (the torque the
env applies), so while the command is clipped the estimate follows the torque that really
acts and does not wind up; the compensation itself is clipped to the torque limit. The
estimate of step k is the observer's at the observation of step k - 1 (one step, 1 ms, behind:
the residual of an observation uses the torque that acted up to it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from agents.controller import Controller
from agents.ctc import ctc_law
from agents.detectors.momentum import Momentum, MomentumParams
from agents.gains import PositiveJointGains, Tunable
from agents.registry import register
from puma_env.typing import BoolArray, FloatArray, Vector3

__all__ = ["DOB", "DOBGains"]


@dataclass(frozen=True)
class DOBGains(PositiveJointGains):
    """Gains of :class:`DOB`, per joint.

    K_p, K_d: CTC's defaults (both error poles at -20 rad/s). K_O = 50 1/s puts the observer's
    pole at -50 rad/s, 2.5 times faster than the tracking loop, so the cancelled torque is
    current at the loop's bandwidth, and K_O dt = 0.05 keeps the discrete observer's lag
    small. On the fault-free nominal scenario the model is exact, the estimate stays at the
    observer's integration error (under 1e-6 N m) and DOB tracks as CTC does: the defaults were
    checked there only (docs/controllers.md).
    """

    kp: Vector3 = (400.0, 400.0, 400.0)  # 1/s^2
    kd: Vector3 = (40.0, 40.0, 40.0)  # 1/s
    observer_gain: Vector3 = (50.0, 50.0, 50.0)  # 1/s, K_O

    #: CTC's ranges for K_p, K_d (one multiplier each, the joints' ratio kept); K_O from 5 to
    #: 500 1/s (K_O dt = 0.5 at 1 ms, where the discrete observer starts to ring).
    search_space: ClassVar = {"kp": Tunable(0.01, 100.0), "kd": Tunable(0.01, 100.0),
                              "observer_gain": Tunable(0.1, 10.0)}


@register("dob")
class DOB(Controller):
    """Computed torque plus a generalized-momentum disturbance observer; see the module
    docstring. The law is CTC's (compiled like it); the observer is a
    :class:`agents.detectors.momentum.Momentum` detector the controller owns, one per arm.

    Examples
    --------
    >>> import numpy as np
    >>> dob = DOB()
    >>> dob.act(np.zeros(15)).shape
    (3,)
    """

    name = "dob"
    label = "DOB"
    color = "tab:cyan"
    group: ClassVar[str] = "active"
    gains_class = DOBGains
    law = staticmethod(ctc_law)
    model_based = True

    def _allocate(self, num_arms: int) -> None:
        super()._allocate(num_arms)
        params = MomentumParams(observer_gain=self.gains.observer_gain)
        self.observer = Momentum(params, self.limits, num_arms=num_arms)
        self.estimate = np.zeros((num_arms, 3))

    def _restart(self, mask: BoolArray) -> None:
        super()._restart(mask)
        self.observer.reset_arms(mask)
        self.estimate[mask] = 0.0

    def _act(self, obs: FloatArray) -> FloatArray:
        limit = np.asarray(self.limits.torque_limit)
        torque = super()._act(obs) - np.clip(self.estimate, -limit, limit)
        self.estimate = self.observer.update(obs, torque).estimate
        return torque
