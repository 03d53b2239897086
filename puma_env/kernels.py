"""Compiled kernels: one control step of N faulty arms, fused, for the env and the vector env.

The physics is not written again here. The closed-form AKB dynamics are the elementwise kernels
of :mod:`puma_env.dynamics` (``akb_acceleration`` and the ``_akb_*``, ``_wrist_*`` helpers it
calls); this module compiles *those same functions* with numba, giving each a namespace in
which its callees are the compiled versions. What is added is the glue of one control step,
written as scalar loops so numba can fuse it into one pass over the arms:

1. saturation of the command, then the actuator faults of :mod:`puma_env.faults` (eq. 5 and its
   generalisations) evaluated from a table at the start of the step;
2. classical RK4 over ``dt`` with the torque held (zero-order hold), the payload m0(t)
   (``np.interp`` on the knots of :meth:`PayloadSchedule.as_arrays`) and the disturbance
   tau_d(t) (the sinusoids of :meth:`Disturbance.as_arrays`) evaluated at the stage times;
3. the divergence check, the cycloidal reference of eq. (48) at the new time, the reward and
   the observation, all written into one output row per arm (layout ``OUT_*`` below).

Every function runs without numba too (the decorators then do nothing): the same code in plain
Python, slow but exact. The env's ``backend="numpy"`` path does not use this module's step at
all; it integrates with :func:`puma_env.integrators.rk4_step` and the numpy dynamics, and the
tests hold the two to 1e-12.

Scenarios become arrays with a leading batch axis (:class:`ArmBatch`): a float parameter row
per arm, and padded tables of payload knots, disturbance components and faults with their
counts in the parameter row.
"""

from __future__ import annotations

import hashlib
import os
import types
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from puma_env import dynamics, reference
from puma_env import faults as fault_models
from puma_env.faults import FAULT_KINDS, LOCK_IN_PLACE
from puma_env.scenario import Scenario
from puma_env.typing import FloatArray

try:  # numba is a dependency, but optional at run time: without it the kernels run as plain Python
    import numba
except ImportError:  # pragma: no cover - exercised in a subprocess by tests/test_fast.py
    numba = None

#: Whether the kernels are compiled (numba importable and not disabled).
NUMBA_AVAILABLE = numba is not None and not numba.config.DISABLE_JIT


def _jit(**options: Any) -> Callable[[Callable], Callable]:
    """``numba.njit`` with on-disk caching, or the identity without numba."""
    if numba is None:
        return lambda func: func
    return numba.njit(cache=True, error_model="numpy", **options)


_DYNAMICS_KERNELS = ("_akb_mass", "_akb_velocity_coefficients", "_akb_velocity_torque",
                     "_akb_gravity", "_akb_rigid", "_wrist_terms", "_wrist_jacobian", "_wrist_jacobian_dot",
                     "_solve_symmetric3", "akb_acceleration", "akb_inverse_dynamics")


def jit_kernel(func: Callable) -> Callable:
    """Compile a batch kernel that releases the GIL (for :func:`run_in_blocks`), cached on
    disk; the function itself without numba."""
    return _jit(nogil=True)(func)


def _compile_dynamics() -> dict[str, Callable]:
    """The compiled kernels of :mod:`puma_env.dynamics`, from the very functions of that module.

    Each kernel is re-bound to a copy of the module's namespace in which its callees are the
    compiled kernels, then jitted; the formulas stay in :mod:`puma_env.dynamics` alone. Without
    numba, the numpy kernels themselves.
    """
    if numba is None:
        return {name: getattr(dynamics, name) for name in _DYNAMICS_KERNELS}
    namespace = dict(vars(dynamics))
    for name in _DYNAMICS_KERNELS:
        func = getattr(dynamics, name)
        clone = types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__,
                                   func.__closure__)
        clone.__qualname__ = func.__qualname__
        namespace[name] = _jit()(clone)
    return {name: namespace[name] for name in _DYNAMICS_KERNELS}


_DYNAMICS = _compile_dynamics()
#: ``akb_acceleration(q1, q2, q3, qd1, qd2, qd3, tau1, tau2, tau3, m0) -> (qdd1, qdd2, qdd3)``,
#: compiled when numba is available (scalars only), else the numpy kernel itself.
akb_acceleration = _DYNAMICS["akb_acceleration"]
#: ``akb_inverse_dynamics(q1, q2, q3, qd1, qd2, qd3, qdd1, qdd2, qdd3) -> (tau1, tau2, tau3)``,
#: the nominal computed-torque step of the model-based controllers, compiled likewise.
akb_inverse_dynamics = _DYNAMICS["akb_inverse_dynamics"]
#: ``reference.cycloid``, eq. (48), compiled for scalars.
cycloid = _jit()(reference.cycloid)
#: ``faults.fault_is_active`` and ``faults.faulty_torque``, eq. (5) and its kin, compiled.
fault_is_active = _jit()(fault_models.fault_is_active)
faulty_torque = _jit()(fault_models.faulty_torque)

# --- layouts ----------------------------------------------------------------------------------
# Parameter row of one arm (float64).
P_DT = 0  # control step (s)
P_NUM_STEPS = 1  # episode length (steps)
P_LIMIT = 2  # 2..4: torque limit per joint (N m)
P_Q0 = 5  # 5..7: q(0) = q_d(0) (rad)
P_TRAVEL = 8  # 8..10: D = q_d(t_f) - q_d(0) (rad), eq. (48)
P_T_FINAL = 11  # t_f (s)
P_WEIGHTS = 12  # 12..14: reward weights (position, velocity, torque)
P_NUM_KNOTS = 15  # payload knots in use
P_NUM_SINES = 16  # disturbance components in use
P_NUM_FAULTS = 17  # faults in use
P_SIZE = 18

# Fault table row: kind code, joint (0-based), onset (s), end (s, inf = none), two parameters.
FAULT_SIZE = 6

# Output row of one arm after a step (float64). Torques describe the step just taken; state,
# reference, error and payload are at the new time.
OUT_OBS = 0  # 0..14: observation (noise-free, clipped to the bounds)
OUT_REWARD = 15
OUT_TERMINATED = 16  # 1.0 if the run diverged
OUT_TRUNCATED = 17  # 1.0 if the scenario's duration is reached
OUT_TIME = 18  # time after the step (s)
OUT_STEP_START = 19  # time at the start of the step (s)
OUT_X = 20  # 20..25: true q, qd
OUT_ERROR = 26  # 26..28: q_d - q (rad)
OUT_PAYLOAD = 29  # m0 at OUT_TIME (kg)
OUT_COMMAND = 30  # 30..32: command as given (N m)
OUT_APPLIED = 33  # 33..35: after saturation
OUT_DELIVERED = 36  # 36..38: after the faults, u_f of eq. (5)
OUT_FAULT = 39  # 39..41: u_f - u
OUT_DISTURBANCE = 42  # 42..44: tau_d at OUT_STEP_START
OUT_SIZE = 45

#: Info key -> output column(s); the env's info dict is read from these.
INFO_COLUMNS: dict[str, int | slice] = {
    "time": OUT_TIME,
    "step_start_time": OUT_STEP_START,
    "q": slice(OUT_X, OUT_X + 3),
    "qd": slice(OUT_X + 3, OUT_X + 6),
    "tracking_error": slice(OUT_ERROR, OUT_ERROR + 3),
    "payload_mass": OUT_PAYLOAD,
    "torque_command": slice(OUT_COMMAND, OUT_COMMAND + 3),
    "torque_applied": slice(OUT_APPLIED, OUT_APPLIED + 3),
    "torque_delivered": slice(OUT_DELIVERED, OUT_DELIVERED + 3),
    "fault_torque": slice(OUT_FAULT, OUT_FAULT + 3),
    "disturbance": slice(OUT_DISTURBANCE, OUT_DISTURBANCE + 3),
}


# --- scalar kernels ---------------------------------------------------------------------------
# They index the batch tables by arm (``i``) instead of slicing them: no array is created per
# arm, so the loop over arms allocates nothing.


@_jit()
def payload_mass(t, knots, i, count):
    """m0(t) of arm ``i``: ``np.interp(t, times, masses)`` on rows ``knots[i, :count]``.

    ``knots`` has shape (N, K, 2), rows (time, mass) with times strictly increasing; the mass
    is constant outside them.
    """
    if t <= knots[i, 0, 0]:
        return knots[i, 0, 1]
    last = count - 1
    if t >= knots[i, last, 0]:
        return knots[i, last, 1]
    j = 0
    while knots[i, j + 1, 0] <= t:
        j += 1
    if t == knots[i, j, 0]:
        return knots[i, j, 1]
    slope = (knots[i, j + 1, 1] - knots[i, j, 1]) / (knots[i, j + 1, 0] - knots[i, j, 0])
    return slope * (t - knots[i, j, 0]) + knots[i, j, 1]


@_jit()
def disturbance_torque(t, sines, i, count):
    """tau_d(t) of arm ``i`` (N m), from rows (joint, amplitude, angular frequency, phase)."""
    d1 = d2 = d3 = 0.0
    for c in range(count):
        value = sines[i, c, 1] * np.sin(sines[i, c, 2] * t + sines[i, c, 3])
        joint = int(sines[i, c, 0])
        if joint == 0:
            d1 += value
        elif joint == 1:
            d2 += value
        else:
            d3 += value
    return d1, d2, d3


@_jit()
def rk4_arm(q1, q2, q3, v1, v2, v3, u1, u2, u3, t, dt, knots, sines, i, num_knots, num_sines):
    """One RK4 step of eq. (1)-(2) of arm ``i`` with the torque (u1, u2, u3) held.

    The same arithmetic as :func:`puma_env.integrators.rk4_step` on
    :func:`puma_env.plant.arm_derivative`: stages at t, t + dt/2 (twice) and t + dt, with the
    payload and the disturbance at each stage time. Returns the new state [q, q'] (6 floats).
    """
    h = 0.5 * dt
    return _rk4(q1, q2, q3, v1, v2, v3, u1, u2, u3, dt,
                disturbance_torque(t, sines, i, num_sines),
                disturbance_torque(t + h, sines, i, num_sines),
                disturbance_torque(t + dt, sines, i, num_sines),
                payload_mass(t, knots, i, num_knots), payload_mass(t + h, knots, i, num_knots),
                payload_mass(t + dt, knots, i, num_knots))


@_jit()
def _rk4(q1, q2, q3, v1, v2, v3, u1, u2, u3, dt, d_start, d_mid, d_end, m_start, m_mid, m_end):
    """RK4 with the disturbance and payload given at the start, midpoint and end of the step."""
    h = 0.5 * dt
    a1, a2, a3 = akb_acceleration(q1, q2, q3, v1, v2, v3, u1 + d_start[0], u2 + d_start[1],
                                  u3 + d_start[2], m_start)
    p1, p2, p3 = q1 + h * v1, q2 + h * v2, q3 + h * v3  # k2 at the midpoint
    w1, w2, w3 = v1 + h * a1, v2 + h * a2, v3 + h * a3
    b1, b2, b3 = akb_acceleration(p1, p2, p3, w1, w2, w3, u1 + d_mid[0], u2 + d_mid[1],
                                  u3 + d_mid[2], m_mid)
    r1, r2, r3 = q1 + h * w1, q2 + h * w2, q3 + h * w3  # k3 at the midpoint
    s1, s2, s3 = v1 + h * b1, v2 + h * b2, v3 + h * b3
    c1, c2, c3 = akb_acceleration(r1, r2, r3, s1, s2, s3, u1 + d_mid[0], u2 + d_mid[1],
                                  u3 + d_mid[2], m_mid)
    e1, e2, e3 = q1 + dt * s1, q2 + dt * s2, q3 + dt * s3  # k4 at the end
    f1, f2, f3 = v1 + dt * c1, v2 + dt * c2, v3 + dt * c3
    g1, g2, g3 = akb_acceleration(e1, e2, e3, f1, f2, f3, u1 + d_end[0], u2 + d_end[1],
                                  u3 + d_end[2], m_end)
    k = dt / 6.0
    return (q1 + k * (v1 + 2.0 * w1 + 2.0 * s1 + f1), q2 + k * (v2 + 2.0 * w2 + 2.0 * s2 + f2),
            q3 + k * (v3 + 2.0 * w3 + 2.0 * s3 + f3), v1 + k * (a1 + 2.0 * b1 + 2.0 * c1 + g1),
            v2 + k * (a2 + 2.0 * b2 + 2.0 * c2 + g2), v3 + k * (a3 + 2.0 * b3 + 2.0 * c3 + g3))


@_jit()
def _deliver(out, i, faults, count, t, held, locked):
    """Faults on the saturated command in ``out[i, OUT_DELIVERED:+3]``, in place (eq. 5).

    Mirrors :func:`puma_env.faults.actuator_torque`: faults on a joint compose in table order;
    a lock-in-place fault freezes the torque at its first active step, until its end.
    """
    locking = 0  # bit j set: joint j is held by a lock-in-place fault this step
    for f in range(count):
        onset = faults[i, f, 2]
        if not fault_is_active(t, onset, faults[i, f, 3]):
            continue
        code = int(faults[i, f, 0])
        j = int(faults[i, f, 1])
        u = out[i, OUT_DELIVERED + j]
        if code == LOCK_IN_PLACE:
            locking |= 1 << j
            if not locked[i, j]:
                held[i, j] = u
        out[i, OUT_DELIVERED + j] = faulty_torque(code, u, t, onset, faults[i, f, 4],
                                                  faults[i, f, 5], held[i, j])  # eq. (5)
    for j in range(3):
        locked[i, j] = (locking >> j) & 1 == 1


@_jit()
def _clip(value, bound):
    return min(max(value, -bound), bound)


@_jit()
def _observe(out, i, params, x, time, bounds):
    """Reference of eq. (48) at ``time``, the error and the clipped noise-free observation.

    Returns the squared norms ||e||^2 and ||e'||^2 of the errors for the reward.
    """
    error_cost = rate_cost = 0.0
    for j in range(3):
        q_d, qd_d, qdd_d = cycloid(params[i, P_Q0 + j], params[i, P_TRAVEL + j],
                                   params[i, P_T_FINAL], time)  # eq. (48)
        error, rate_error = q_d - x[i, j], qd_d - x[i, 3 + j]
        out[i, OUT_ERROR + j] = error
        error_cost += error * error
        rate_cost += rate_error * rate_error
        out[i, OUT_OBS + j] = _clip(x[i, j], bounds[j])
        out[i, OUT_OBS + 3 + j] = _clip(x[i, 3 + j], bounds[3 + j])
        out[i, OUT_OBS + 6 + j] = _clip(q_d, bounds[6 + j])
        out[i, OUT_OBS + 9 + j] = _clip(qd_d, bounds[9 + j])
        out[i, OUT_OBS + 12 + j] = _clip(qdd_d, bounds[12 + j])
    return error_cost, rate_cost


@_jit()
def _step_arm(i, params, knots, sines, faults, x, steps, held, locked, commands, out, bounds):
    """One control step of arm ``i``; its state (x, steps, held, locked) updated in place."""
    dt = params[i, P_DT]
    t = steps[i] * dt
    out[i, OUT_STEP_START] = t
    torque_cost = 0.0
    for j in range(3):
        limit = params[i, P_LIMIT + j]
        applied = min(max(commands[i, j], -limit), limit)
        out[i, OUT_COMMAND + j] = commands[i, j]
        out[i, OUT_APPLIED + j] = applied
        out[i, OUT_DELIVERED + j] = applied
        torque_cost += (applied / limit) ** 2
    _deliver(out, i, faults, int(params[i, P_NUM_FAULTS]), t, held, locked)
    num_knots, num_sines = int(params[i, P_NUM_KNOTS]), int(params[i, P_NUM_SINES])
    h = 0.5 * dt
    d_start = disturbance_torque(t, sines, i, num_sines)
    x_new = _rk4(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], out[i, OUT_DELIVERED],
                 out[i, OUT_DELIVERED + 1], out[i, OUT_DELIVERED + 2], dt, d_start,
                 disturbance_torque(t + h, sines, i, num_sines),
                 disturbance_torque(t + dt, sines, i, num_sines),
                 payload_mass(t, knots, i, num_knots), payload_mass(t + h, knots, i, num_knots),
                 payload_mass(t + dt, knots, i, num_knots))
    diverged = False
    for j in range(3):
        if not (abs(x_new[j]) <= bounds[j] and abs(x_new[3 + j]) <= bounds[3 + j]):
            diverged = True  # also catches NaN and inf
    if not diverged:
        for j in range(6):
            x[i, j] = x_new[j]
    steps[i] += 1
    time = steps[i] * dt
    for j in range(3):
        out[i, OUT_DISTURBANCE + j] = d_start[j]
        out[i, OUT_FAULT + j] = out[i, OUT_DELIVERED + j] - out[i, OUT_APPLIED + j]
    for j in range(6):
        out[i, OUT_X + j] = x[i, j]
    error_cost, rate_cost = _observe(out, i, params, x, time, bounds)
    out[i, OUT_REWARD] = -(params[i, P_WEIGHTS] * error_cost
                           + params[i, P_WEIGHTS + 1] * rate_cost
                           + params[i, P_WEIGHTS + 2] * torque_cost)
    out[i, OUT_TERMINATED] = 1.0 if diverged else 0.0
    out[i, OUT_TRUNCATED] = 1.0 if (steps[i] >= params[i, P_NUM_STEPS] and not diverged) else 0.0
    out[i, OUT_TIME] = time
    out[i, OUT_PAYLOAD] = payload_mass(time, knots, i, num_knots)


@_jit()
def _reset_arm(i, params, knots, sines, x, steps, held, locked, out, bounds):
    """Put arm ``i`` at rest at q(0), clear its actuators and write its reset output row."""
    for j in range(3):
        x[i, j] = params[i, P_Q0 + j]
        x[i, 3 + j] = 0.0
        held[i, j] = 0.0
        locked[i, j] = False
    steps[i] = 0
    for k in range(OUT_SIZE):
        out[i, k] = 0.0
    d1, d2, d3 = disturbance_torque(0.0, sines, i, int(params[i, P_NUM_SINES]))
    out[i, OUT_DISTURBANCE], out[i, OUT_DISTURBANCE + 1], out[i, OUT_DISTURBANCE + 2] = d1, d2, d3
    for j in range(6):
        out[i, OUT_X + j] = x[i, j]
    _observe(out, i, params, x, 0.0, bounds)
    for j in range(3):
        out[i, OUT_ERROR + j] = 0.0  # reported as zero at reset, as the numpy path does
    out[i, OUT_PAYLOAD] = payload_mass(0.0, knots, i, int(params[i, P_NUM_KNOTS]))


@_jit(nogil=True)
def step_rows(start, stop, params, knots, sines, faults, x, steps, held, locked, commands, active,
              out, bounds):
    """Step the arms ``start <= i < stop`` whose ``active`` flag is set.

    Compiled without the GIL, so threads can step disjoint ranges of arms at once
    (:meth:`ArmBatch.step`).
    """
    for i in range(start, stop):
        if active[i]:
            _step_arm(i, params, knots, sines, faults, x, steps, held, locked, commands, out,
                      bounds)


@_jit()
def _pinned_acceleration(j, t, qj, vj, torque, params, knots, sines):
    """q_j'' of arm 0 when joint ``j`` (0-based) is at (qj, vj) under ``torque`` plus the
    disturbance and the other joints follow the reference of eq. (48) exactly.

    The accelerations of eq. (1)-(2) are affine in the torques, so the torques of the other
    two joints that give them their reference accelerations solve a 2 x 2 system, read off
    three calls of ``akb_acceleration``.
    """
    q = np.empty(3)
    v = np.empty(3)
    a = np.empty(3)
    for k in range(3):
        q[k], v[k], a[k] = cycloid(params[0, P_Q0 + k], params[0, P_TRAVEL + k],
                                   params[0, P_T_FINAL], t)
    q[j], v[j] = qj, vj
    d = disturbance_torque(t, sines, 0, int(params[0, P_NUM_SINES]))
    m0 = payload_mass(t, knots, 0, int(params[0, P_NUM_KNOTS]))
    tau = np.zeros(3)
    tau[j] = torque + d[j]
    c = np.array(akb_acceleration(q[0], q[1], q[2], v[0], v[1], v[2], tau[0], tau[1], tau[2],
                                  m0))
    f, g = (j + 1) % 3, (j + 2) % 3  # the joints on their reference
    tau[f] += 1.0
    col_f = np.array(akb_acceleration(q[0], q[1], q[2], v[0], v[1], v[2], tau[0], tau[1],
                                      tau[2], m0)) - c
    tau[f] -= 1.0
    tau[g] += 1.0
    col_g = np.array(akb_acceleration(q[0], q[1], q[2], v[0], v[1], v[2], tau[0], tau[1],
                                      tau[2], m0)) - c
    det = col_f[f] * col_g[g] - col_g[f] * col_f[g]
    rf, rg = a[f] - c[f], a[g] - c[g]
    tau_f = (rf * col_g[g] - col_g[f] * rg) / det
    tau_g = (col_f[f] * rg - rf * col_f[g]) / det
    return c[j] + col_f[j] * tau_f + col_g[j] * tau_g


@_jit()
def shortfall_motion(j, first, stop, params, knots, sines, faults, commands, bounds):
    """Joint ``j`` (0-based) of arm 0 over steps ``first <= k < stop`` on which it cannot get
    the torque its reference needs, from the reference at step ``first``, the other joints on
    their reference; then braked with its full torque until it stops.

    Each step, the saturated ``commands[k]`` go through the faults (:func:`_deliver`, as in
    :func:`_step_arm`: a lock-in-place freezes joint j's torque at step ``first``) and joint
    j's delivered torque is held over the step (RK4 at dt). From step ``stop`` on, joint j is
    commanded its torque limit against its rate (the fastest stop), until the rate changes
    sign or the episode ends. A state beyond ``bounds`` (entries j and 3 + j) ends the run,
    as it ends an episode.

    Returns
    -------
    torque : float
        Joint j's delivered torque at step ``first`` (N m).
    deviation : float
        Largest |q_j - q_d,j| over the steps run (rad).
    runaway : int
        The step whose end state left the bounds, -1 if none did.
    """
    dt = params[0, P_DT]
    h = 0.5 * dt
    start, travel, t_final = params[0, P_Q0 + j], params[0, P_TRAVEL + j], params[0, P_T_FINAL]
    qj, vj, _ = cycloid(start, travel, t_final, first * dt)
    out = np.zeros((1, OUT_SIZE))
    held = np.zeros((1, 3))
    locked = np.zeros((1, 3), dtype=np.bool_)
    first_torque = deviation = released = 0.0
    for k in range(first, int(params[0, P_NUM_STEPS])):
        if k == stop:
            released = vj
        if k >= stop and vj * released <= 0.0:
            break  # stopped
        t = k * dt
        for m in range(3):
            limit = params[0, P_LIMIT + m]
            out[0, OUT_DELIVERED + m] = min(max(commands[k, m], -limit), limit)
        if k >= stop:
            out[0, OUT_DELIVERED + j] = -params[0, P_LIMIT + j] * np.sign(vj)
        _deliver(out, 0, faults, int(params[0, P_NUM_FAULTS]), t, held, locked)
        u = out[0, OUT_DELIVERED + j]
        if k == first:
            first_torque = u
        a1 = _pinned_acceleration(j, t, qj, vj, u, params, knots, sines)
        a2 = _pinned_acceleration(j, t + h, qj + h * vj, vj + h * a1, u, params, knots, sines)
        a3 = _pinned_acceleration(j, t + h, qj + h * (vj + h * a1), vj + h * a2, u, params,
                                  knots, sines)
        a4 = _pinned_acceleration(j, t + dt, qj + dt * (vj + h * a2), vj + dt * a3, u, params,
                                  knots, sines)
        qj, vj = (qj + dt / 6.0 * (vj + 2.0 * (vj + h * a1) + 2.0 * (vj + h * a2) + vj + dt * a3),
                  vj + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4))
        deviation = max(deviation, abs(qj - cycloid(start, travel, t_final, t + dt)[0]))
        if not (abs(qj) <= bounds[j] and abs(vj) <= bounds[3 + j]):
            return first_torque, deviation, k
    return first_torque, deviation, -1


@_jit()
def reset_rows(params, knots, sines, x, steps, held, locked, mask, out, bounds):
    """Reset the arms whose ``mask`` flag is set and write their reset output rows."""
    for i in range(params.shape[0]):
        if mask[i]:
            _reset_arm(i, params, knots, sines, x, steps, held, locked, out, bounds)


# --- scenarios as arrays ----------------------------------------------------------------------


class ArmBatch:
    """N arms, each with its scenario, as the arrays the compiled step reads and updates.

    Parameters
    ----------
    num_arms : int
    bounds : array_like, shape (15,)
        Upper bounds of the observation (its lower bounds are their negatives); entries 0-5 are
        also the divergence limits on |q| (rad) and |q'| (rad/s).
    reward_weights : (float, float, float)
        Position, velocity and torque weights of the reward.

    Attributes
    ----------
    x : ndarray, shape (N, 6)
        True state [q, q'] of each arm.
    steps : ndarray of int64, shape (N,)
        Steps taken in the current episode.
    held, locked : ndarray, shape (N, 3)
        Lock-in-place memory (:class:`puma_env.faults.ActuatorState` of each arm).
    """

    def __init__(self, num_arms: int, bounds: Any, reward_weights: Sequence[float]) -> None:
        n = int(num_arms)
        self.num_arms = n
        self.bounds = np.ascontiguousarray(bounds, dtype=np.float64)
        self.reward_weights = tuple(float(w) for w in reward_weights)
        self.params = np.zeros((n, P_SIZE))
        self.knots = np.zeros((n, 1, 2))
        self.sines = np.zeros((n, 1, 4))
        self.faults = np.zeros((n, 1, FAULT_SIZE))
        self.x = np.zeros((n, 6))
        self.steps = np.zeros(n, dtype=np.int64)
        self.held = np.zeros((n, 3))
        self.locked = np.zeros((n, 3), dtype=bool)
        self._all = np.ones(n, dtype=bool)

    def load(self, i: int, scenario: Scenario) -> None:
        """Give arm ``i`` the scenario's tables (its state is left to :meth:`reset`)."""
        times, masses = scenario.payload.as_arrays()
        joints, amplitudes, frequencies, phases = scenario.disturbance.as_arrays()
        faults = np.array([_fault_row(f) for f in scenario.faults]).reshape(-1, FAULT_SIZE)
        self.knots = _fit(self.knots, len(times))
        self.sines = _fit(self.sines, len(joints))
        self.faults = _fit(self.faults, len(faults))
        self.knots[i, :len(times)] = np.column_stack([times, masses])
        self.sines[i, :len(joints)] = np.column_stack([joints, amplitudes, frequencies, phases])
        self.faults[i, :len(faults)] = faults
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

    def reset(self, mask: NDArray[np.bool_], out: FloatArray) -> None:
        """Reset the masked arms to rest at q(0); their output rows get the reset values."""
        reset_rows(self.params, self.knots, self.sines, self.x, self.steps, self.held,
                   self.locked, mask, out, self.bounds)

    def step(self, commands: FloatArray, out: FloatArray,
             active: NDArray[np.bool_] | None = None, threads: int = 1) -> None:
        """Step the active arms (all by default) under ``commands`` (N, 3); rows into ``out``.

        With ``threads`` > 1 (and numba), blocks of arms are stepped on that many threads;
        the results do not depend on it.
        """
        args = (self.params, self.knots, self.sines, self.faults, self.x, self.steps, self.held,
                self.locked, commands, self._all if active is None else active, out,
                self.bounds)
        run_in_blocks(step_rows, self.num_arms, threads, *args)


#: From this many rows (arms) on, batched kernels are spread over the CPU's cores.
PARALLEL_MIN_ROWS = 256
#: Fewest rows in a block handed to a thread by :func:`run_in_blocks`, for kernels that
#: cost about a microsecond per row (the arm step); cheaper kernels ask for more.
MIN_BLOCK_ROWS = 128
_EXECUTORS: dict[int, ThreadPoolExecutor] = {}


def run_in_blocks(kernel: Callable, n: int, threads: int, *args: Any,
                  min_rows: int = MIN_BLOCK_ROWS) -> None:
    """Call ``kernel(start, stop, *args)`` over ``0 <= start < stop <= n`` in blocks.

    With ``threads`` > 1 and numba, blocks run on that many threads: ``kernel`` must be
    compiled with ``nogil=True`` and write only the rows of its own block, so the result does
    not depend on ``threads``. Otherwise one call covers every row. Blocks have at least
    ``min_rows`` rows: handing a block to a thread costs tens of microseconds, so a cheap
    kernel needs large blocks to gain from threads.
    """
    # Several blocks per thread: a thread slowed by other work on the machine takes fewer.
    blocks = min(4 * threads, -(-n // min_rows))
    if threads <= 1 or blocks <= 1 or not NUMBA_AVAILABLE:  # plain Python: only the GIL
        kernel(0, n, *args)
        return
    size = -(-n // blocks)
    starts = iter(range(0, n, size))  # shared: next() is atomic under the GIL, each block once

    def drain() -> None:
        for start in starts:
            kernel(start, min(start + size, n), *args)

    # The calling thread works too, beside threads - 1 helpers, instead of waiting for them.
    futures = [_executor(threads - 1).submit(drain) for _ in range(threads - 1)]
    drain()
    for future in futures:
        future.result()


def _executor(threads: int) -> ThreadPoolExecutor:
    """A pool of ``threads`` worker threads, made once and shared."""
    if threads not in _EXECUTORS:
        _EXECUTORS[threads] = ThreadPoolExecutor(threads, thread_name_prefix="puma-kernels")
    return _EXECUTORS[threads]


def _fault_row(fault: Any) -> tuple[float, ...]:
    if type(fault) not in FAULT_KINDS.values():
        raise ValueError(f"fault kind {fault.kind!r} ({type(fault).__name__}) has no compiled "
                         "model; use backend='numpy'")
    return fault.table_row()


def _fit(table: FloatArray, rows: int) -> FloatArray:
    """``table`` (N, R, C) grown to hold at least ``rows`` rows per arm."""
    if rows <= table.shape[1]:
        return table
    grown = np.zeros((table.shape[0], rows, table.shape[2]))
    grown[:, :table.shape[1]] = table
    return grown


# --- cache hygiene ----------------------------------------------------------------------------


def _flush_stale_caches() -> None:
    """Drop numba's cached machine code when the sources it was compiled from changed.

    numba keys a cached function on its own file only; the kernels here inline the dynamics of
    :mod:`puma_env.dynamics`, the reference of :mod:`puma_env.reference` and constants of
    :mod:`puma_env.faults`, so an edit there would otherwise leave stale physics in the cache.
    A digest of these files and this one is kept beside the cache; when it differs, every
    cached kernel of this module is recompiled.
    """
    try:
        digest = hashlib.sha256()
        for path in (dynamics.__file__, fault_models.__file__, reference.__file__, __file__):
            with open(path, "rb") as fh:
                digest.update(fh.read())
        dispatchers = [d for d in globals().values()
                       if hasattr(d, "_cache") and d.py_func.__code__.co_filename == __file__]
        cache_dir = dispatchers[0]._cache._cache_path
        stamp = os.path.join(cache_dir, "kernels.sources.sha256")
        current = digest.hexdigest()
        try:
            with open(stamp, encoding="ascii") as fh:
                if fh.read().strip() == current:
                    return
        except OSError:
            pass
        for dispatcher in dispatchers:
            dispatcher._cache.flush()
        with open(stamp, "w", encoding="ascii") as fh:
            fh.write(current)
    except Exception:  # noqa: BLE001 - a cache we cannot manage is merely not trusted
        return


if numba is not None:
    _flush_stale_caches()
