"""N arms, each with its scenario, as the arrays the step of :mod:`puma_env.kernels` runs on.

:class:`ArmBatch` turns scenarios into a parameter row and padded tables per arm, holds each
arm's state and memory, and steps or resets the arms with the compiled kernels: the one batch
type of the single env (N = 1), the vector env and the feasibility check.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from puma_env import sensors as sensor_models
from puma_env.faults import FAULT_KINDS
from puma_env.jit import run_in_blocks
from puma_env.kernels import begin_step, finish_step, reset_rows, step_rows
from puma_env.layout import (FAULT_SIZE, OUT_DELIVERED, OUT_STEP_START, P_DELAY, P_DT,
                             P_FILTER_GAIN, P_IDEAL_SENSORS, P_LAG, P_LIMIT, P_MAX_CHANGE, P_NOISE,
                             P_NOISE_KEY, P_NUM_FAULTS, P_NUM_KNOTS, P_NUM_SENSOR_FAULTS,
                             P_NUM_SINES, P_NUM_STEPS, P_Q0, P_RESOLUTION, P_SIZE, P_T_FINAL,
                             P_TRAVEL, P_WEIGHTS, S_SIZE)
from puma_env.scenario import Scenario
from puma_env.sensors import SENSOR_FAULT_KINDS
from puma_env.typing import BoolArray, FloatArray

__all__ = ["Advance", "ArmBatch", "noise_key"]

#: Integrates one arm over a step: ``advance(t, x, delivered_torque) -> new x`` (numpy path).
Advance = Callable[[float, FloatArray, FloatArray], FloatArray]


class ArmBatch:
    """N arms, each with its scenario, as the arrays the step of :mod:`puma_env.kernels` reads
    and updates.

    Parameters
    ----------
    num_arms : int
    bounds : array_like, shape (15,)
        Upper bounds of the observation (its lower bounds are their negatives).
    reward_weights : (float, float, float)
        Position, velocity and torque weights of the reward.

    Attributes
    ----------
    x : ndarray, shape (N, 6)
        True state [q, q'] of each arm.
    steps : ndarray of int64, shape (N,)
        Steps taken in the current episode.
    held, locked : ndarray, shape (N, 3)
        Lock-in-place memory of the actuator faults.
    torque : ndarray, shape (N, 3)
        The actuators' torque over the last step (their lag and rate-limit state, N m).
    memory : ndarray, shape (N, 21)
        Sensor memory (layout ``S_*``); ``delay`` the delay line of readings, (N, D + 1, 6).
    """

    #: The per-arm scenario tables, which :meth:`load` writes (and may grow).
    TABLES = ("params", "knots", "sines", "faults", "sensor_faults", "delay")

    def __init__(self, num_arms: int, bounds: Any, reward_weights: Sequence[float]) -> None:
        n = int(num_arms)
        self.num_arms = n
        self.bounds = np.ascontiguousarray(bounds, dtype=np.float64)
        self.reward_weights = tuple(float(w) for w in reward_weights)
        self.params = np.zeros((n, P_SIZE))
        self.knots = np.zeros((n, 1, 2))
        self.sines = np.zeros((n, 1, 4))
        self.faults = np.zeros((n, 1, FAULT_SIZE))
        self.sensor_faults = np.zeros((n, 1, FAULT_SIZE))
        self.x = np.zeros((n, 6))
        self.steps = np.zeros(n, dtype=np.int64)
        self.held = np.zeros((n, 3))
        self.locked = np.zeros((n, 3), dtype=bool)
        self.torque = np.zeros((n, 3))
        self.memory = np.zeros((n, S_SIZE))
        self.delay = np.zeros((n, 1, 6))
        self._all = np.ones(n, dtype=bool)

    def load(self, i: int, scenario: Scenario, noise_key: int = 0) -> None:
        """Give arm ``i`` the scenario's tables (its state is left to :meth:`reset`).

        ``noise_key`` keys the episode's sensor noise draws. Checks every fault's kind before
        writing anything (``ValueError`` for a kind the tables do not know).
        """
        faults = _rows(scenario.faults, FAULT_KINDS, "faults")
        sensor_faults = _rows(scenario.sensor_faults, SENSOR_FAULT_KINDS, "sensor_faults")
        times, masses = scenario.payload.as_arrays()
        joints, amplitudes, frequencies, phases = scenario.disturbance.as_arrays()
        delay = scenario.measurement_delay_steps
        self.knots = _fit(self.knots, len(times))
        self.sines = _fit(self.sines, len(joints))
        self.faults = _fit(self.faults, len(faults))
        self.sensor_faults = _fit(self.sensor_faults, len(sensor_faults))
        self.delay = _fit(self.delay, delay + 1)
        self.knots[i, :len(times)] = np.column_stack([times, masses])
        self.sines[i, :len(joints)] = np.column_stack([joints, amplitudes, frequencies, phases])
        self.faults[i, :len(faults)] = faults
        self.sensor_faults[i, :len(sensor_faults)] = sensor_faults
        p = self.params[i]
        p[P_DT] = scenario.dt
        p[P_NUM_STEPS] = scenario.num_steps
        p[P_LIMIT:P_LIMIT + 3] = scenario.torque_limit
        start = np.asarray(scenario.q0, dtype=np.float64)
        p[P_Q0:P_Q0 + 3] = start
        p[P_TRAVEL:P_TRAVEL + 3] = np.asarray(scenario.q_final, dtype=np.float64) - start
        p[P_T_FINAL] = scenario.t_final
        p[P_WEIGHTS:P_WEIGHTS + 3] = self.reward_weights
        p[P_NUM_KNOTS], p[P_NUM_SINES], p[P_NUM_FAULTS] = len(times), len(joints), len(faults)
        p[P_LAG:P_LAG + 3], p[P_MAX_CHANGE:P_MAX_CHANGE + 3] = scenario.actuator.gains(scenario.dt)
        p[P_RESOLUTION:P_RESOLUTION + 3] = scenario.encoder_resolution
        cutoff = scenario.velocity_filter_hz
        p[P_FILTER_GAIN] = 0.0 if cutoff is None else sensor_models.filter_gain(cutoff,
                                                                                scenario.dt)
        p[P_DELAY] = delay
        p[P_NUM_SENSOR_FAULTS] = len(sensor_faults)
        p[P_NOISE], p[P_NOISE + 1] = scenario.sensor_noise.q_std, scenario.sensor_noise.qd_std
        p[P_NOISE_KEY] = noise_key
        p[P_IDEAL_SENSORS] = float(not (sensor_faults.size or delay or cutoff is not None
                                        or scenario.sensor_noise.enabled
                                        or any(scenario.encoder_resolution)))

    def copy_arm(self, source: int) -> None:
        """Give every arm the tables of arm ``source``."""
        for name in self.TABLES:
            table = getattr(self, name)
            table[:] = table[source]

    def reset(self, mask: BoolArray, out: FloatArray) -> None:
        """Reset the masked arms to rest at q(0); their output rows get the reset values."""
        reset_rows(self.params, self.knots, self.sines, self.sensor_faults, self.x, self.steps,
                   self.held, self.locked, self.torque, self.memory, self.delay, mask, out,
                   self.bounds)

    def step(self, commands: FloatArray, out: FloatArray, active: BoolArray | None = None,
             threads: int = 1) -> None:
        """Step the active arms (all by default) under ``commands`` (N, 3); rows into ``out``.

        With ``threads`` > 1 (and numba), blocks of arms are stepped on that many threads;
        the results do not depend on it.
        """
        run_in_blocks(step_rows, self.num_arms, threads, self.params, self.knots, self.sines,
                      self.faults, self.sensor_faults, self.x, self.steps, self.held,
                      self.locked, self.torque, self.memory, self.delay, commands,
                      self._all if active is None else active, out, self.bounds)

    def step_arm(self, i: int, commands: FloatArray, out: FloatArray, advance: Advance) -> None:
        """Step arm ``i`` with the integration done by ``advance`` (any model or integrator);
        everything else as :meth:`step` does it."""
        torque_cost = begin_step(i, self.params, self.sines, self.faults, self.steps, self.held,
                                 self.locked, self.torque, commands, out)
        x_new = np.asarray(advance(float(out[i, OUT_STEP_START]), self.x[i].copy(),
                                   out[i, OUT_DELIVERED:OUT_DELIVERED + 3].copy()),
                           dtype=np.float64)
        finish_step(i, self.params, self.knots, self.sensor_faults, self.x, x_new, self.steps,
                    self.memory, self.delay, torque_cost, out, self.bounds)


def noise_key(scenario: Scenario, rng: Any) -> int:
    """The key of an episode's sensor noise, drawn from the env's ``rng`` at its reset; 0, and
    nothing drawn, for a scenario without noise."""
    if not scenario.sensor_noise.enabled:
        return 0
    return int(rng.integers(0, sensor_models.MAX_SEED + 1))


def _rows(faults: Sequence[Any], kinds: dict[str, type], path: str) -> FloatArray:
    """The table rows of ``faults``, each of one of ``kinds`` (a FieldError otherwise)."""
    for k, fault in enumerate(faults):
        if type(fault) not in kinds.values():
            raise ValueError(f"{path}[{k}]: kind {getattr(fault, 'kind', '?')!r} "
                             f"({type(fault).__name__}) is none of {sorted(kinds)}; a new kind "
                             "is a code in the law of its module (docs/faults.md)")
    return np.array([f.table_row() for f in faults], dtype=np.float64).reshape(-1, FAULT_SIZE)


def _fit(table: FloatArray, rows: int) -> FloatArray:
    """``table`` (N, R, C) grown to hold at least ``rows`` rows per arm."""
    if rows <= table.shape[1]:
        return table
    grown = np.zeros((table.shape[0], rows, table.shape[2]))
    grown[:, :table.shape[1]] = table
    return grown

