"""The Scenario: everything that defines one episode of PumaFaulty, as a frozen dataclass."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from puma_env import validation
from puma_env.plant.actuator import ActuatorDynamics
from puma_env.plant.disturbances import Disturbance
from puma_env.plant.faults import FAULT_KINDS, TIME_TOLERANCE, ActuatorFault, fault_from_dict
from puma_env.plant.parameter_sets import PlantSpec
from puma_env.plant.payload import PayloadSchedule
from puma_env.plant.reference import CycloidalReference
from puma_env.plant.sensors import (MAX_DELAY_STEPS, SENSOR_FAULT_KINDS, SensorFault, SensorNoise,
                              sensor_fault_from_dict)
from puma_env.typing import Vector3
from puma_env.validation import MAX_TIME, MAX_TORQUE

# Bounds of the scenario's own fields; docs/paper-scenario.md gives the reasons.
#: Range of the control step dt (s).
DT_RANGE = (1e-5, 0.1)
#: Most control steps in one episode (duration / dt).
MAX_STEPS = 10_000_000
#: Joint ranges of the PUMA560, joints 1-3 (deg), in the Unimation convention of the AKB model:
#: joints 2 and 3 as in docs/paper-scenario.md, joint 1 the arm's +-160 deg.
JOINT_RANGES_DEG = ((-160.0, 160.0), (-225.0, 45.0), (-45.0, 225.0))
#: The actuators' saturation unless a scenario says otherwise (N m); our choice, the reasons in
#: docs/paper-scenario.md.
DEFAULT_TORQUE_LIMIT = (400.0, 400.0, 400.0)
#: The env's control period unless a scenario says otherwise (s).
DEFAULT_DT = 1e-3
#: Coarsest encoder resolution (rad per count): about 6 deg.
MAX_ENCODER_RESOLUTION = 0.1
#: Finest encoder resolution but the ideal 0 (rad per count): 1e9 counts a radian, far beyond
#: any encoder; at 5e-324 the quantization's q / resolution overflowed to inf.
MIN_ENCODER_RESOLUTION = 1e-9
#: N m: the weakest drive a scenario may give a joint (a limit of 1e-300 would be no drive).
MIN_TORQUE_LIMIT = 1e-3
#: Hz: the lowest cutoff of the rate filter, a time constant of 16 s (1e-300 Hz would hold the
#: first reading for ever).
MIN_VELOCITY_FILTER_HZ = 0.01
#: How far (in steps) duration / dt may lie from a whole number: floating-point rounding only.
STEP_TOLERANCE = 1e-6

__all__ = ["DEFAULT_DT", "DEFAULT_TORQUE_LIMIT", "DT_RANGE", "JOINT_RANGES_DEG",
           "MAX_ENCODER_RESOLUTION", "MAX_STEPS", "MIN_ENCODER_RESOLUTION", "MIN_TORQUE_LIMIT",
           "MIN_VELOCITY_FILTER_HZ", "STEP_TOLERANCE",
           "PlantLimits", "Scenario"]


@dataclass(frozen=True)
class PlantLimits:
    """What a controller's design may know of the plant: its period and its torque limit.

    The judge and the env hand these to every controller (:func:`agents.registry.make`,
    :attr:`puma_env.envs.env.PumaFaultyEnv.limits`), and a law derives its own limits from them (an
    anti-windup threshold, an action bound); nothing else of the scenario reaches a controller.

    Attributes
    ----------
    dt : float
        Control period (s), the env's step.
    torque_limit : tuple of 3 floats
        The saturation of each joint's command (N m).
    """

    dt: float = DEFAULT_DT
    torque_limit: Vector3 = DEFAULT_TORQUE_LIMIT

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", validation.real("dt", self.dt, *DT_RANGE, unit="s"))
        object.__setattr__(self, "torque_limit", validation.vector3(
            "torque_limit", self.torque_limit, 0.0, MAX_TORQUE, open_low=True, unit="N m"))

    def to_dict(self) -> dict[str, Any]:
        """``{"dt": ..., "torque_limit": [...]}``, for a policy's recorded config."""
        return {"dt": self.dt, "torque_limit": list(self.torque_limit)}


def _joint_angles(path: str, value: Any) -> Vector3:
    """Three joint angles (rad), each inside its joint's range."""
    angles = validation.vector3(path, value, unit="rad")
    for j, (angle, (low, high)) in enumerate(zip(angles, JOINT_RANGES_DEG)):
        validation.real(f"{path}[{j}]", angle, math.radians(low), math.radians(high),
                        unit="rad", reason=f"the range of joint {j + 1}, {low:g} to {high:g} deg")
    return angles


@dataclass(frozen=True)
class Scenario:
    """One episode's conditions: motion, faults, payload, disturbance, timing and limits.

    The reference is the cycloidal motion of eq. (48) from ``q0`` to ``q_final`` in
    ``t_final`` seconds, held afterwards; the arm starts at rest at ``q0``. All quantities in SI
    units (rad, s, N m, kg). An invalid value raises a ``ValueError`` (a
    :class:`puma_env.validation.FieldError`) naming the field by its path; the bounds and their
    reasons are in ``docs/paper-scenario.md``.

    Parameters
    ----------
    name : str
        A label for tables and logs.
    q0 : tuple of 3 float
        Initial joint angles of the arm and of the reference (rad), inside the joint ranges
        (:data:`JOINT_RANGES_DEG`); one number stands for all three.
    q_final : tuple of 3 float
        Final joint angles of the reference (rad), inside the joint ranges.
    t_final : float
        Duration of the reference motion t_f (s), in [dt, 1e6]. It may exceed ``duration``:
        the episode then ends during the motion, as a cut episode does
        (:meth:`truncated`), and is refused only past the longest time a scenario may name.
    duration : float
        Episode length (s), from ``dt`` to 1e7 steps; it may exceed ``t_final`` (the reference
        then holds).
    dt : float
        Simulation and control step (s), in [1e-5, 0.1].
    torque_limit : tuple of 3 float
        Actuator saturation per joint (N m), in (0, 1e5]; one number stands for all three.
    faults : tuple of ActuatorFault
        Actuator faults, onsets inside the episode.
    payload : PayloadSchedule
        Payload mass at the wrist centre over time (kg).
    disturbance : Disturbance
        External joint torques tau_d(t).
    sensor_noise : SensorNoise
        White Gaussian noise on the measured q and qd (off by default).
    sensor_faults : tuple of SensorFault
        Faults of the joint sensors (:mod:`puma_env.plant.sensors`), onsets inside the episode.
    encoder_resolution : tuple of 3 float
        Angle per encoder count (rad), in [0, 0.1]; 0 for an ideal encoder (the default).
        :data:`puma_env.plant.sensors.PUMA560_ENCODER_RESOLUTION` is the PUMA 560's.
    velocity_filter_hz : float or None
        None: the rates come from a rate sensor (the default). A cutoff (Hz, up to the Nyquist
        frequency 1 / (2 dt)): from the measured angle, differenced and low-pass filtered.
    measurement_delay_steps : int
        The controller gets the measurement this many steps late, 0 to 1000 (default 0).
    actuator : ActuatorDynamics
        Lag and torque rate limit of the drives (:mod:`puma_env.plant.actuator`; off by default).
    plant : PlantSpec
        Which arm the plant is: its parameter set and friction
        (:mod:`puma_env.plant.parameter_sets`; AKB 1986 without friction by default).

    Examples
    --------
    >>> from puma_env.episodes import scenarios
    >>> s = scenarios.paper()
    >>> Scenario.from_dict(s.to_dict()) == s
    True
    """

    name: str = "custom"
    q0: Vector3 = (0.0, 0.0, 0.0)
    q_final: Vector3 = (0.0, 0.0, 0.0)
    t_final: float = 5.0
    duration: float = 10.0
    dt: float = DEFAULT_DT
    torque_limit: Vector3 = DEFAULT_TORQUE_LIMIT
    faults: tuple[ActuatorFault, ...] = ()
    payload: PayloadSchedule = field(default_factory=PayloadSchedule)
    disturbance: Disturbance = field(default_factory=Disturbance)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    sensor_faults: tuple[SensorFault, ...] = ()
    encoder_resolution: Vector3 = (0.0, 0.0, 0.0)
    velocity_filter_hz: float | None = None
    measurement_delay_steps: int = 0
    actuator: ActuatorDynamics = field(default_factory=ActuatorDynamics)
    plant: PlantSpec = field(default_factory=PlantSpec)

    def __post_init__(self) -> None:
        name = validation.text("name", self.name)
        q0 = _joint_angles("q0", self.q0)
        q_final = _joint_angles("q_final", self.q_final)
        dt = validation.real("dt", self.dt, *DT_RANGE, unit="s")
        t_final = validation.real("t_final", self.t_final, dt, MAX_TIME, unit="s",
                                  reason="at least one step")
        duration = validation.real("duration", self.duration, dt, MAX_STEPS * dt, unit="s",
                                   reason=f"from one step to {MAX_STEPS:,} steps of dt")
        torque_limit = validation.vector3("torque_limit", self.torque_limit, MIN_TORQUE_LIMIT,
                                          MAX_TORQUE, unit="N m")
        steps = duration / dt
        if abs(steps - round(steps)) > STEP_TOLERANCE:
            raise validation.FieldError(
                "duration", f"must be a whole number of control steps of dt = {dt:g} s, got "
                            f"{duration!r} ({steps:.6g} steps)")
        last_step = (round(steps) - 1) * dt
        faults = _events("faults", self.faults, ActuatorFault, FAULT_KINDS, dt, last_step)
        sensor_faults = _events("sensor_faults", self.sensor_faults, SensorFault,
                                SENSOR_FAULT_KINDS, dt, last_step)
        resolution = validation.vector3("encoder_resolution", self.encoder_resolution, 0.0,
                                        MAX_ENCODER_RESOLUTION, unit="rad")
        for j, count in enumerate(resolution):
            if 0.0 < count < MIN_ENCODER_RESOLUTION:
                raise validation.FieldError(
                    f"encoder_resolution[{j}]", f"must be 0 (an ideal encoder) or at least "
                                                f"{MIN_ENCODER_RESOLUTION:g} rad, got {count!r} "
                                                "(q / resolution overflows to inf)")
        cutoff = None if self.velocity_filter_hz is None else validation.real(
            "velocity_filter_hz", self.velocity_filter_hz, MIN_VELOCITY_FILTER_HZ, 0.5 / dt,
            unit="Hz", reason="up to the Nyquist frequency 1 / (2 dt)")
        delay = validation.integer("measurement_delay_steps", self.measurement_delay_steps, 0,
                                   MAX_DELAY_STEPS)
        if delay >= round(steps):
            raise validation.FieldError(
                "measurement_delay_steps", f"must be fewer than the episode's {round(steps)} "
                                           f"control steps (no reading would be of the "
                                           f"episode), got {delay}")
        for part, cls in (("payload", PayloadSchedule), ("disturbance", Disturbance),
                          ("sensor_noise", SensorNoise), ("actuator", ActuatorDynamics),
                          ("plant", PlantSpec)):
            if not isinstance(getattr(self, part), cls):
                raise validation.FieldError(part, f"must be a {cls.__name__}, got "
                                                  f"{validation.show(getattr(self, part))}")
        for k, fault in enumerate(faults):
            if fault.kind == "wear" and not np.any(
                    self.plant.model().friction.table()[:3, fault.joint - 1]):
                raise validation.FieldError(
                    f"faults[{k}]", f"must act on a joint with friction: a wear fault scales "
                                    f"its joint's friction, and joint {fault.joint} of the "
                                    f"plant {self.plant.parameter_set} (friction_scale "
                                    f"{self.plant.friction_scale:g}) has none, so it would "
                                    "change nothing; use a plant with friction, such as "
                                    "PlantSpec('corke1994')")
        if self.payload.times[0] > last_step:
            raise validation.FieldError(
                "payload.times[0]", f"must be at or before the episode's last step "
                                    f"({last_step:g} s): with every knot after the end the "
                                    f"schedule never acts, got {self.payload.times[0]!r} s")
        validation.assign(self, name=name, q0=q0, q_final=q_final, t_final=t_final,
                          duration=duration, dt=dt, torque_limit=torque_limit, faults=faults,
                          sensor_faults=sensor_faults, encoder_resolution=resolution,
                          velocity_filter_hz=cutoff, measurement_delay_steps=delay)

    @property
    def num_steps(self) -> int:
        """Number of control steps in an episode."""
        return int(round(self.duration / self.dt))

    @property
    def limits(self) -> PlantLimits:
        """The period and torque limit a controller of this scenario is built with."""
        return PlantLimits(dt=self.dt, torque_limit=self.torque_limit)

    @property
    def reference(self) -> CycloidalReference:
        """The cycloidal reference of eq. (48) for this scenario."""
        return CycloidalReference(self.q0, self.q_final, self.t_final)

    @property
    def fault_onsets(self) -> tuple[float, ...]:
        """Distinct fault onset times, sorted (s)."""
        return tuple(sorted({f.onset for f in self.faults}))

    def replace(self, **changes: Any) -> "Scenario":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def truncated(self, duration: float) -> "Scenario":
        """The scenario cut to ``duration`` seconds, without the faults (actuator and sensor)
        that would start later.

        What quick tests and smoke runs need (``puma-eval --duration``); the faults are dropped
        because a fault's onset must lie inside the episode.

        Examples
        --------
        >>> from puma_env.episodes import scenarios
        >>> short = scenarios.paper().truncated(2.5)
        >>> short.duration, [f.joint for f in short.faults]
        (2.5, [1, 2])
        """
        last_step = (round(float(duration) / self.dt) - 1) * self.dt + TIME_TOLERANCE
        return self.replace(
            duration=float(duration),
            faults=tuple(f for f in self.faults if f.onset <= last_step),
            sensor_faults=tuple(f for f in self.sensor_faults if f.onset <= last_step))

    # --- serialisation ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; :meth:`from_dict` inverts it exactly. The plant is written only
        when it is not PumaFaulty-v0's (so the scenarios of v0 and their digests read as they
        always have)."""
        plant = {} if self.plant == PlantSpec() else {"plant": self.plant.to_dict()}
        return {
            "name": self.name,
            "q0": list(self.q0),
            "q_final": list(self.q_final),
            "t_final": self.t_final,
            "duration": self.duration,
            "dt": self.dt,
            "torque_limit": list(self.torque_limit),
            "faults": [f.to_dict() for f in self.faults],
            "payload": self.payload.to_dict(),
            "disturbance": self.disturbance.to_dict(),
            "sensor_noise": self.sensor_noise.to_dict(),
            "sensor_faults": [f.to_dict() for f in self.sensor_faults],
            "encoder_resolution": list(self.encoder_resolution),
            "velocity_filter_hz": self.velocity_filter_hz,
            "measurement_delay_steps": self.measurement_delay_steps,
            "actuator": self.actuator.to_dict(),
            **plant,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "Scenario":
        """Build a scenario from a dict such as :meth:`to_dict` writes.

        Missing keys take the defaults.

        Raises
        ------
        puma_env.validation.FieldError
            A ValueError naming the bad field by its path (``faults[2].joint``,
            ``payload.masses[1]``, ``disturbance[0].amplitude``, ``dt``); an unknown key at
            any level is named with the valid fields; and a disturbance faster than the
            Nyquist frequency of the scenario's step (:func:`_check_sampling`).
        """
        kwargs = validation.arguments(cls, data, "a scenario")
        for name, load in (("faults", fault_from_dict), ("sensor_faults", sensor_fault_from_dict)):
            if name in kwargs:
                events = []
                for k, item in enumerate(validation.items(name, kwargs[name])):
                    with validation.within(f"{name}[{k}]"):
                        events.append(load(item))
                kwargs[name] = tuple(events)
        for name, load in (("payload", PayloadSchedule.from_dict),
                           ("disturbance", Disturbance.from_dict),
                           ("sensor_noise", SensorNoise.from_dict),
                           ("actuator", ActuatorDynamics.from_dict),
                           ("plant", PlantSpec.from_dict)):
            if name in kwargs:
                with validation.within(name):
                    kwargs[name] = load(kwargs[name])
        scenario = cls(**kwargs)
        _check_sampling(scenario)
        return scenario

    def to_json(self, path: str | os.PathLike[str]) -> None:
        """Write the scenario to a JSON file."""
        with open(path, "w", encoding="utf-8") as fh:
            json.dump(self.to_dict(), fh, indent=2)

    @classmethod
    def from_json(cls, path: str | os.PathLike[str]) -> "Scenario":
        """Load a scenario from a JSON file written by :meth:`to_json` (or by hand)."""
        with open(path, encoding="utf-8") as fh:
            return cls.from_dict(validation.json_document(fh.read(), os.fspath(path)))


def _events(path: str, value: Any, base: type, kinds: Mapping[str, type], dt: float,
            last_step: float) -> tuple[Any, ...]:
    """Faults of one of ``kinds`` (subclasses of ``base``), each acting on at least one control
    step: its onset at or before the episode's last step (at ``last_step`` s), and a step
    (a multiple of ``dt``) inside its window when it ends.

    A new kind is a code in its module's law (docs/faults.md), not a subclass: the step runs
    faults from their table rows in every backend.
    """
    events = tuple(validation.items(path, value))
    for k, event in enumerate(events):
        if type(event) not in kinds.values():
            raise validation.FieldError(
                f"{path}[{k}]", f"must be one of the {base.__name__} kinds {sorted(kinds)}, got "
                                f"{validation.show(event)}; a new kind is a code in the law of "
                                "its module (docs/faults.md)")
        if event.onset > last_step + TIME_TOLERANCE:
            raise validation.FieldError(
                f"{path}[{k}].onset", f"must lie inside the episode (at or before its last "
                                      f"control step, at {last_step:g} s), got {event.onset!r}")
        first = math.ceil((event.onset - TIME_TOLERANCE) / dt) * dt
        if event.end is not None and first >= event.end - TIME_TOLERANCE:
            raise validation.FieldError(
                f"{path}[{k}].end", f"must leave a control step in the fault's window (the "
                                    f"first step from the onset is at {first:g} s), got "
                                    f"{event.end!r} after the onset {event.onset!r}")
    return events


def _check_sampling(scenario: Scenario) -> None:
    """Refuse a disturbance above the Nyquist frequency of the scenario's step, pi / dt: the
    steps would sample it as a slower sinusoid, another disturbance than the one written.

    A check of scenarios read from a dict or a file (what a user writes), not of every
    Scenario: the env's ``dt`` argument applied to a sampler's scenarios (the randomized
    sampler's 100 Hz component at ``dt = 0.02`` s, ``tests/test_sb3.py``) is a use the
    package supports.
    """
    for k, component in enumerate(scenario.disturbance.components):
        if abs(component.angular_frequency) > math.pi / scenario.dt:
            raise validation.FieldError(
                f"disturbance[{k}].angular_frequency",
                f"must lie within the Nyquist frequency of dt, pi / dt = "
                f"{math.pi / scenario.dt:g} rad/s, got {component.angular_frequency!r} (a "
                "faster sinusoid is sampled as a slower one)")
