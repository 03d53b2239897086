"""Actuator faults (eq. 5 and its common generalisations) and sensor noise.

An actuator fault changes the torque a joint's actuator delivers, ``u_f = u + U_0`` in the
paper's eq. (5). The paper uses one kind, an abrupt additive bias; the others here are the usual
ones of the fault-tolerant-control literature:

============================  ==============================================  ==============
kind                          delivered torque while active                   parameters
============================  ==============================================  ==============
``bias``                      ``u_f = u + U_0``  (eq. 5)                      ``magnitude``
``loss_of_effectiveness``     ``u_f = (1 - k) u``                             ``loss`` k
``lock_in_place``             ``u_f = u(t_onset)`` (held at the onset value)  --
``incipient``                 ``u_f = u + U_0 min(1, (t - t_onset) / T_r)``   ``magnitude``,
                                                                              ``ramp_time``
============================  ==============================================  ==============

Joints are numbered 1-3 as in the paper. A fault acts from ``onset`` (inclusive) to ``end``
(exclusive; ``None`` = to the end of the episode). Faults act on the commanded torque held over
a control step, so they are evaluated at the start of the step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from puma_env import validation
from puma_env.observation import MAX_JOINT_ANGLE, MAX_JOINT_RATE
from puma_env.validation import MAX_TIME, MAX_TORQUE
from puma_env.typing import FloatArray

#: Tolerance (s) on onset and end times, so an onset at 2 s is active at step 2000 of 1 ms
#: despite floating-point rounding of the step time.
TIME_TOLERANCE = 1e-9


# Kind codes of a fault's table row (:meth:`ActuatorFault.table_row`), for compiled kernels.
BIAS, LOSS_OF_EFFECTIVENESS, LOCK_IN_PLACE, INCIPIENT = 1, 2, 3, 4


def fault_is_active(t, onset, end):
    """Whether a fault with this onset and end (s; ``inf`` for none) acts at time ``t`` (s).

    Elementwise kernel (``t`` a float or an array): the fault classes call it,
    :mod:`puma_env.kernels` compiles it and :mod:`puma_env.feasibility` runs it on arrays.
    """
    return (t >= onset - TIME_TOLERANCE) & (t < end - TIME_TOLERANCE)


def faulty_torque(code, u, t, onset, value, ramp_time, held):
    """Torque a faulty actuator delivers for the command ``u`` (N m), by kind code.

    ``value`` is the bias U_0 (N m) or the loss k; ``held`` the torque a lock-in-place fault
    froze at its onset. Elementwise kernel (``u`` and ``t`` floats or arrays, ``code`` one
    kind): the fault classes call it, :mod:`puma_env.kernels` compiles it and
    :mod:`puma_env.feasibility` runs it on arrays.
    """
    if code == BIAS:
        return u + value  # eq. (5)
    if code == LOSS_OF_EFFECTIVENESS:
        return (1.0 - value) * u
    if code == LOCK_IN_PLACE:
        return held
    return u + value * np.minimum(1.0, np.maximum(0.0, t - onset) / ramp_time)  # INCIPIENT


#: Shortest incipient ramp (s): a tenth of the finest control step; (t - onset) / ramp_time
#: must stay finite (5e-324 s overflows it).
MIN_RAMP_TIME = 1e-6


@dataclass(frozen=True)
class ActuatorFault:
    """Base of the actuator fault kinds: a joint (1-3), an onset and an optional end (s)."""

    joint: int
    onset: float
    end: float | None = None
    kind: ClassVar[str] = ""
    code: ClassVar[int] = 0

    def __post_init__(self) -> None:
        onset = validation.real("onset", self.onset, 0.0, MAX_TIME, unit="s")
        end = None if self.end is None else validation.real(
            "end", self.end, onset, MAX_TIME, open_low=True, unit="s", reason="after the onset")
        validation.assign(self, joint=validation.joint("joint", self.joint), onset=onset, end=end)

    @property
    def parameters(self) -> tuple[float, float]:
        """The (value, ramp_time) of :func:`faulty_torque` for this fault."""
        return 0.0, 1.0

    def table_row(self) -> tuple[float, ...]:
        """The fault as numbers: (code, joint - 1, onset, end or inf, value, ramp_time)."""
        end = math.inf if self.end is None else self.end
        return (self.code, self.joint - 1, self.onset, end, *self.parameters)

    def is_active(self, t: float) -> bool:
        """Whether the fault acts at time ``t`` (s)."""
        return fault_is_active(t, self.onset, math.inf if self.end is None else self.end)

    def deliver(self, u: float, t: float, held: float) -> float:
        """Torque the faulty actuator delivers for a command ``u`` (N m) at time ``t``.

        ``held`` is the torque a lock-in-place fault froze at its onset (N m).
        """
        return faulty_torque(self.code, u, t, self.onset, *self.parameters, held)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **asdict(self)}


@dataclass(frozen=True)
class BiasFault(ActuatorFault):
    """Abrupt additive bias ``u_f = u + U_0``, eq. (5): the paper's fault."""

    magnitude: float = 0.0
    kind: ClassVar[str] = "bias"
    code: ClassVar[int] = BIAS

    def __post_init__(self) -> None:
        super().__post_init__()
        validation.assign(self, magnitude=_bias("magnitude", self.magnitude))

    @property
    def parameters(self) -> tuple[float, float]:
        return self.magnitude, 1.0


@dataclass(frozen=True)
class LossOfEffectiveness(ActuatorFault):
    """Partial loss of actuator effectiveness ``u_f = (1 - k) u`` with ``0 <= k <= 1``."""

    loss: float = 0.0
    kind: ClassVar[str] = "loss_of_effectiveness"
    code: ClassVar[int] = LOSS_OF_EFFECTIVENESS

    def __post_init__(self) -> None:
        super().__post_init__()
        validation.assign(self, loss=validation.real("loss", self.loss, 0.0, 1.0))

    @property
    def parameters(self) -> tuple[float, float]:
        return self.loss, 1.0


@dataclass(frozen=True)
class LockInPlace(ActuatorFault):
    """The actuator freezes at the torque it was commanded at the onset."""

    kind: ClassVar[str] = "lock_in_place"
    code: ClassVar[int] = LOCK_IN_PLACE


@dataclass(frozen=True)
class IncipientBias(ActuatorFault):
    """A bias that ramps linearly from zero to ``magnitude`` over ``ramp_time`` seconds."""

    magnitude: float = 0.0
    ramp_time: float = 1.0
    kind: ClassVar[str] = "incipient"
    code: ClassVar[int] = INCIPIENT

    def __post_init__(self) -> None:
        super().__post_init__()
        validation.assign(self, magnitude=_bias("magnitude", self.magnitude),
                          ramp_time=validation.real("ramp_time", self.ramp_time, MIN_RAMP_TIME,
                                                    MAX_TIME, unit="s",
                                                    reason="a shorter ramp is an abrupt bias"))

    @property
    def parameters(self) -> tuple[float, float]:
        return self.magnitude, self.ramp_time


FAULT_KINDS: dict[str, type[ActuatorFault]] = {
    cls.kind: cls for cls in (BiasFault, LossOfEffectiveness, LockInPlace, IncipientBias)
}


def fault_from_dict(data: Mapping[str, Any]) -> ActuatorFault:
    """Build a fault from its dict form, ``{"kind": "bias", "joint": 1, "onset": 2.0, ...}``.

    ``kind`` defaults to ``"bias"``; the other keys are the fields of that kind's class.

    Raises
    ------
    puma_env.validation.FieldError
        A ValueError naming the bad field (``kind``, ``joint``, ...); an unknown key is named
        with the valid fields of the kind.
    """
    kind = data.get("kind", "bias") if isinstance(data, Mapping) else "bias"
    if not (isinstance(kind, str) and kind in FAULT_KINDS):
        raise validation.FieldError("kind", f"must be one of {sorted(FAULT_KINDS)}, "
                                            f"got {validation.show(kind)}")
    cls = FAULT_KINDS[kind]
    return cls(**validation.arguments(cls, data, f"a {kind} fault", reserved=("kind",)))


@dataclass
class ActuatorState:
    """What the actuators remember across steps: torques frozen by lock-in-place faults."""

    held: FloatArray = field(default_factory=lambda: np.zeros(3))
    locked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(3, dtype=bool))


def actuator_torque(faults: tuple[ActuatorFault, ...], t: float, u: FloatArray,
                    state: ActuatorState) -> FloatArray:
    """Torque delivered by the (possibly faulty) actuators for the command ``u``.

    Faults on the same joint compose in the order given. ``state`` is updated in place: a
    lock-in-place fault freezes the command at its first active step and releases it at its end.

    Parameters
    ----------
    faults : tuple of ActuatorFault
    t : float
        Time at the start of the control step (s).
    u : ndarray, shape (3,)
        Commanded torque after saturation (N m).
    state : ActuatorState

    Returns
    -------
    ndarray, shape (3,)
        Delivered torque u_f (N m); the fault component is ``u_f - u`` (U_0 of eq. 5).
    """
    delivered = np.array(u, dtype=np.float64)
    locking = np.zeros(3, dtype=bool)
    for fault in faults:
        j = fault.joint - 1
        if not fault.is_active(t):
            continue
        if isinstance(fault, LockInPlace):
            locking[j] = True
            if not state.locked[j]:
                state.held[j] = delivered[j]
        delivered[j] = fault.deliver(delivered[j], t, state.held[j])
    state.locked[:] = locking
    return delivered


@dataclass(frozen=True)
class SensorNoise:
    """Additive white Gaussian noise on the measured joint angles and rates (off by default).

    Parameters
    ----------
    q_std : float
        Standard deviation on each measured angle (rad).
    qd_std : float
        Standard deviation on each measured rate (rad/s).
    """

    q_std: float = 0.0
    qd_std: float = 0.0

    def __post_init__(self) -> None:
        validation.assign(
            self, q_std=validation.real("q_std", self.q_std, 0.0, MAX_JOINT_ANGLE, unit="rad",
                                        reason="the observation's range"),
            qd_std=validation.real("qd_std", self.qd_std, 0.0, MAX_JOINT_RATE, unit="rad/s",
                                   reason="the observation's range"))

    @property
    def enabled(self) -> bool:
        return self.q_std > 0.0 or self.qd_std > 0.0

    def measure(self, q: FloatArray, qd: FloatArray,
                rng: np.random.Generator) -> tuple[FloatArray, FloatArray]:
        """Noisy measurements of ``q`` and ``qd``, drawn from ``rng``."""
        if not self.enabled:
            return q.copy(), qd.copy()
        return (q + self.q_std * rng.standard_normal(q.shape),
                qd + self.qd_std * rng.standard_normal(qd.shape))

    def to_dict(self) -> dict[str, float]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "SensorNoise":
        """The noise of a dict ``{"q_std": ..., "qd_std": ...}``; missing keys default."""
        return validation.build(cls, data, "the sensor noise")


def _bias(path: str, value: Any) -> float:
    """A bias magnitude U_0 (N m)."""
    return validation.real(path, value, -MAX_TORQUE, MAX_TORQUE, unit="N m")
