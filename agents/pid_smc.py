"""PID-based sliding mode control (PID-SMC) with the nominal model and a tanh boundary layer.

The paper's "PID based SMC (PID-SMC) [25, 26]" baseline. The sliding variable is a PID of the
tracking error e = q_d - q (eq. 8), per joint,

    s = e' + K_p e + K_i z,         z = int_0^t e dt,

so that on s = 0 the integral z obeys z'' + K_p z' + K_i z = 0 and e = z' -> 0; a constant
offset of s (a persistent bounded disturbance) is absorbed by z and leaves no steady error.
Along the nominal model q'' = M^{-1} (u - C q' - G) (eq. 6 with A = 0),

    s' = q_d'' - q'' + K_p e' + K_i e
       = q_d'' + K_p e' + K_i e - M^{-1} (u - C q' - G).

Imposing the reaching law s' = -K_lin s - K_sw tanh(s / phi) (exponential plus smoothed
constant-rate reaching, tanh in place of sign to avoid chattering; Slotine and Li, *Applied
Nonlinear Control*, 1991, sec. 7.3 boundary layer) gives

    u = M^(q) [q_d'' + K_p e' + K_i e + K_lin s + K_sw tanh(s / phi)] + C^(q, q') q' + G^(q),

with M^, C^, G^ the nominal AKB model (no payload, no fault knowledge): the first part is the
equivalent control, the K terms are the reaching / robust control. A torque mismatch d enters
as s' = -K_lin s - K_sw tanh(s/phi) + M^{-1} d, which the switching term dominates while
|M^{-1} d| < K_sw. Writing the robust terms inside M^ (acceleration units) keeps the reaching
dynamics the same on every joint whatever its inertia.

Integral state: forward (rectangular) Euler with the controller's period, z_{k+1} = z_k +
dt e_k after the command of step k; :meth:`PIDSMC.reset` sets z = 0.

Anti-windup: conditional integration, as for :mod:`agents.pid`. Joint j's integral is frozen
for a step when its commanded acceleration a_j is at or beyond the plant's torque limit over
:data:`DESIGN_INERTIA` (where the torque M^ a + C^ q' + G^ saturates, with M^ a taken as its
diagonal M_jj a_j at q(0)) *and*
e_j has the sign of a_j: integrating would drive the command further out, since a grows with z
(by K_i (K_lin + K_sw / phi) at s = 0). Without it, z integrates the error of every second the
torque is saturated or the joint unactuated (a lock-in-place fault): after a 1.6 s lock of
joint 1 it held 0.64 rad s, so K_i z = 256 rad/s in s, and s = 0 then asked for e = -K_i z /
K_p = -6.4 rad: the arm swung through several radians at full torque and diverged (the sources
have no anti-windup; docs/controllers.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from agents.controller import Controller
from agents.gains import PositiveJointGains, Tunable
from agents.registry import register
from puma_env.typing import FloatArray, Vector3

__all__ = ["DESIGN_INERTIA", "PIDSMC", "PIDSMCGains", "pid_smc_law"]

#: The nominal AKB inertia diagonal at the paper's q(0) = [-45, -130, 125] deg,
#: M_jj = (3.19, 7.42, 1.16) kg m^2, rounded as for the PID gains (kg m^2).
DESIGN_INERTIA = (3.2, 7.4, 1.2)


@dataclass(frozen=True)
class PIDSMCGains(PositiveJointGains):
    """Gains of :class:`PIDSMC`, per joint.

    - ``kp`` = 2 omega, ``ki`` = omega^2 with omega = 20 rad/s: the sliding dynamics
      z'' + K_p z' + K_i z = 0 are critically damped at the bandwidth of the CTC and PID
      defaults.
    - ``k_lin`` = 20 1/s: exponential reaching with time constant 1/omega, so the reaching
      pole joins the two sliding poles at about -20.
    - ``k_sw`` = 10 rad/s^2, ``phi`` = 0.1 rad/s: the robust term covers a model mismatch of
      about 10 rad/s^2, i.e. the weight of the PUMA 560's rated 2.5 kg payload on the
      lightest joint (about 10 N m on joint 3, M_33 = 1.16 kg m^2). Inside the layer the
      term acts as a gain K_sw / phi = 100 1/s on s, 10 times below the 1 kHz loop rate.

    The anti-windup threshold is not a gain: it is derived from the plant's torque limit
    (:meth:`PIDSMC.limit_table`).
    """

    kp: Vector3 = (40.0, 40.0, 40.0)  # 1/s, 2 omega
    ki: Vector3 = (400.0, 400.0, 400.0)  # 1/s^2, omega^2
    k_lin: Vector3 = (20.0, 20.0, 20.0)  # 1/s, exponential reaching rate
    k_sw: Vector3 = (10.0, 10.0, 10.0)  # rad/s^2, switching gain
    phi: Vector3 = (0.1, 0.1, 0.1)  # rad/s, boundary-layer width of tanh(s / phi)

    #: One multiplier per gain (acceleration units through M^, equal on every joint). K_sw
    #: up to 1e4 rad/s^2 covers the largest randomized bias (250 N m) on joint 3.
    search_space: ClassVar = {"kp": Tunable(0.01, 100.0), "ki": Tunable(0.001, 1000.0),
                              "k_lin": Tunable(0.01, 100.0), "k_sw": Tunable(0.01, 1000.0),
                              "phi": Tunable(0.001, 100.0)}


def pid_smc_law(e, ed, qdd_ref, state, gains, dt):
    """Commanded acceleration of one joint and the integral's step (elementwise).

    ``state[0]`` is z; s = e' + K_p e + K_i z, and the acceleration
    a = q_d'' + K_p e' + K_i e + K_lin s + K_sw tanh(s / phi). z is frozen while a winds up
    beyond ``gains[5]``, the acceleration at which the command saturates.
    """
    kp, ki, k_lin, k_sw, phi = gains[0], gains[1], gains[2], gains[3], gains[4]
    accel_limit = gains[5]
    z = state[0]
    s = ed + kp * e + ki * z
    a = qdd_ref + kp * ed + ki * e + k_lin * s + k_sw * np.tanh(s / phi)
    winding = (np.abs(a) >= accel_limit) & (e * a > 0.0)  # conditional integration
    state[0] = z + dt * e * (1.0 - winding)  # forward Euler, frozen while winding
    return a


@register("pid_smc")
class PIDSMC(Controller):
    """PID sliding surface, nominal-model equivalent control, tanh reaching; see the module.

    ``state[..., 0]`` is the integral of the tracking error z (rad s), zero at reset.

    Examples
    --------
    >>> import numpy as np
    >>> PIDSMC().act(np.zeros(15)).shape
    (3,)
    """

    name = "pid_smc"
    label = "PID-SMC"
    color = "tab:orange"
    gains_class = PIDSMCGains
    law = staticmethod(pid_smc_law)
    model_based = True
    state_size = 1

    def limit_table(self) -> FloatArray:
        """The anti-windup threshold: the acceleration at which the command saturates, the
        plant's torque limit over :data:`DESIGN_INERTIA` (rad/s^2; (125, 54.1, 333) at 400 N m)."""
        return np.array([np.asarray(self.limits.torque_limit) / np.asarray(DESIGN_INERTIA)])
