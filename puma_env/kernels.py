"""One control step of N faulty arms, fused: the step every backend and env runs.

The laws are not written here. The closed-form AKB dynamics are the elementwise functions of
:mod:`puma_env.dynamics`, the actuator laws those of :mod:`puma_env.actuator` and
:mod:`puma_env.faults` (eq. 5), the measurement chain that of :mod:`puma_env.sensors`, the
reference eq. (48) of :mod:`puma_env.reference`; :mod:`puma_env.jit` compiles those same
functions. What this module adds is the glue of one control step of arm ``i``, written as
scalar loops so numba fuses it into one pass over the arms:

1. :func:`begin_step`: saturation of the command, the actuator's lag and rate limit, then the
   actuator faults, evaluated at the start of the step;
2. the integration over ``dt`` with the torque held: RK4 (:func:`rk4_arm`) with the payload
   m0(t) and the disturbance tau_d(t) at the stage times, in the compiled step; the env's
   numpy path integrates here with any model and integrator instead;
3. :func:`finish_step`: the divergence check, the measurement (:func:`measure`), the
   reference at the new time, the reward and the observation, written into one output row per
   arm.

So the env's two backends differ only in step 2, and the compiled and numpy paths share every
other line. The kernels read scenarios as arrays with a leading batch axis
(:class:`puma_env.batch.ArmBatch`): a float parameter row per arm, padded tables of payload
knots, disturbance components, actuator and sensor faults with their counts in the parameter
row, and the per-arm memory of actuators, sensors and the delay line; the row layouts
(``P_*``, ``S_*``, ``OUT_*``) are in :mod:`puma_env.layout`.
"""

from __future__ import annotations

import numpy as np

from puma_env import actuator as actuator_models
from puma_env import dynamics, reference
from puma_env import faults as fault_models
from puma_env import sensors as sensor_models
from puma_env.faults import LOCK_IN_PLACE
from puma_env.jit import compile_functions, jit
from puma_env.layout import (OUT_ACTUATOR, OUT_APPLIED, OUT_COMMAND, OUT_DELIVERED,
                             OUT_DISTURBANCE, OUT_ERROR, OUT_FAULT, OUT_OBS, OUT_PAYLOAD,
                             OUT_READING, OUT_REWARD, OUT_SIZE, OUT_STEP_START, OUT_TERMINATED,
                             OUT_TIME, OUT_TRUNCATED, OUT_X, P_DELAY, P_DT, P_FILTER_GAIN,
                             P_IDEAL_SENSORS, P_LAG, P_LIMIT, P_MAX_CHANGE, P_NOISE, P_NOISE_KEY,
                             P_NUM_FAULTS, P_NUM_KNOTS, P_NUM_SENSOR_FAULTS, P_NUM_SINES,
                             P_NUM_STEPS, P_Q0, P_RESOLUTION, P_T_FINAL, P_TRAVEL, P_WEIGHTS,
                             S_HELD, S_LAST, S_RATE, S_SIZE, S_STUCK)
from puma_env.observation import MAX_JOINT_ANGLE, MAX_JOINT_RATE
from puma_env.sensors import STUCK

__all__ = ["DIVERGENCE_LIMITS", "akb_acceleration", "akb_inverse_dynamics", "begin_step",
           "cycloid", "deliver", "disturbance_torque", "finish_step", "measure", "payload_mass",
           "reset_rows", "rk4_arm", "step_rows"]

_DYNAMICS = compile_functions(dynamics, (
    "_akb_mass", "_akb_velocity_coefficients", "_akb_velocity_torque", "_akb_gravity",
    "_akb_rigid", "_wrist_terms", "_wrist_jacobian", "_wrist_jacobian_dot", "_solve_symmetric3",
    "akb_acceleration", "akb_inverse_dynamics"))
#: ``akb_acceleration(q1, q2, q3, qd1, qd2, qd3, tau1, tau2, tau3, m0) -> (qdd1, qdd2, qdd3)``.
akb_acceleration = _DYNAMICS["akb_acceleration"]
#: ``akb_inverse_dynamics(q1, q2, q3, qd1, qd2, qd3, qdd1, qdd2, qdd3) -> (tau1, tau2, tau3)``,
#: the nominal computed-torque step of the model-based controllers.
akb_inverse_dynamics = _DYNAMICS["akb_inverse_dynamics"]
#: ``reference.cycloid``, eq. (48).
cycloid = jit(reference.cycloid)
fault_is_active = jit(fault_models.fault_is_active)
faulty_torque = jit(fault_models.faulty_torque)  # eq. (5) and its kin
actuator_output = jit(actuator_models.actuator_output)
_SENSORS = compile_functions(sensor_models, ("quantize", "uniform_draw", "normal_pair",
                                             "sensor_reading", "filtered_rate"))
quantize, normal_pair, sensor_reading, filtered_rate = (_SENSORS[name] for name in (
    "quantize", "normal_pair", "sensor_reading", "filtered_rate"))

#: Divergence limits on |q| (rad) and |q'| (rad/s): beyond them a run has diverged.
DIVERGENCE_LIMITS = np.array([MAX_JOINT_ANGLE] * 3 + [MAX_JOINT_RATE] * 3)

# --- scalar kernels ---------------------------------------------------------------------------
# They index the batch tables by arm (``i``) instead of slicing them: no array is created per
# arm, so the loop over arms allocates nothing.


@jit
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


@jit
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


@jit
def rk4_arm(q1, q2, q3, v1, v2, v3, u1, u2, u3, t, dt, knots, sines, i, num_knots, num_sines):
    """One RK4 step of eq. (1)-(2) of arm ``i`` with the torque (u1, u2, u3) held.

    The same arithmetic as :func:`puma_env.integrators.rk4_step` on
    :func:`puma_env.plant.arm_derivative`: stages at t, t + dt/2 (twice) and t + dt, with the
    payload and the disturbance at each stage time. Returns the new state [q, q'] (6 floats).
    """
    return _rk4(q1, q2, q3, v1, v2, v3, u1, u2, u3, t, dt, knots, sines, i, num_knots,
                num_sines, disturbance_torque(t, sines, i, num_sines))


@jit(inline="always")
def _rk4(q1, q2, q3, v1, v2, v3, u1, u2, u3, t, dt, knots, sines, i, num_knots, num_sines,
         d_start):
    """:func:`rk4_arm` given the disturbance at the step's start, ``d_start``."""
    h = 0.5 * dt
    d_mid = disturbance_torque(t + h, sines, i, num_sines)
    d_end = disturbance_torque(t + dt, sines, i, num_sines)
    m_start = payload_mass(t, knots, i, num_knots)
    m_mid = payload_mass(t + h, knots, i, num_knots)
    m_end = payload_mass(t + dt, knots, i, num_knots)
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


@jit(inline="always")
def deliver(out, i, faults, count, t, held, locked):
    """The actuator faults on the torques in ``out[i, OUT_DELIVERED:+3]``, in place (eq. 5).

    Faults on a joint compose in table order; a lock-in-place fault freezes the torque at its
    first active step (``held``, ``locked``: the arm's lock memory), until its end.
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


@jit(inline="always")
def begin_step(i, params, sines, faults, steps, held, locked, torque, commands, out):
    """First part of a step of arm ``i``: the torque its joints get over the step.

    Saturation, the actuator's lag and rate limit (``torque``: its torque over the last step,
    updated), then the actuator faults. Writes the torque columns and the disturbance at the
    step's start of ``out[i]`` and returns the torque cost ||u / u_max||^2 of the saturated
    command for the reward.
    """
    t = steps[i] * params[i, P_DT]
    out[i, OUT_STEP_START] = t
    d1, d2, d3 = disturbance_torque(t, sines, i, int(params[i, P_NUM_SINES]))
    out[i, OUT_DISTURBANCE], out[i, OUT_DISTURBANCE + 1], out[i, OUT_DISTURBANCE + 2] = d1, d2, d3
    torque_cost = 0.0
    for j in range(3):
        limit = params[i, P_LIMIT + j]
        applied = min(max(commands[i, j], -limit), limit)
        torque[i, j] = actuator_output(applied, torque[i, j], params[i, P_LAG + j],
                                       params[i, P_MAX_CHANGE + j])
        out[i, OUT_COMMAND + j] = commands[i, j]
        out[i, OUT_APPLIED + j] = applied
        out[i, OUT_ACTUATOR + j] = torque[i, j]
        out[i, OUT_DELIVERED + j] = torque[i, j]
        torque_cost += (applied / limit) ** 2
    deliver(out, i, faults, int(params[i, P_NUM_FAULTS]), t, held, locked)
    for j in range(3):
        out[i, OUT_FAULT + j] = out[i, OUT_DELIVERED + j] - out[i, OUT_ACTUATOR + j]
    return torque_cost


@jit(inline="always")
def measure(out, i, params, sensor_faults, x, step, time, memory, delay, starting):
    """The measurement chain of :mod:`puma_env.sensors` for arm ``i`` at ``step`` (``time``).

    Encoder quantization, angle faults, the rate (sensor or filtered difference), rate faults
    into ``out[i, OUT_READING:+6]``; then the delay line, whose output plus the Gaussian noise
    goes to the measured entries of the observation ``out[i, OUT_OBS:+6]`` (not yet clipped).
    ``starting``: the reset's measurement, which fills the delay line and starts the rate
    filter at rest.
    """
    if params[i, P_IDEAL_SENSORS] != 0.0:  # the same result as the chain below, sooner
        for s in range(6):
            out[i, OUT_READING + s] = x[i, s]
            out[i, OUT_OBS + s] = x[i, s]
        return
    dt = params[i, P_DT]
    beta = params[i, P_FILTER_GAIN]
    count = int(params[i, P_NUM_SENSOR_FAULTS])
    for s in range(6):
        j = s % 3
        if s < 3:
            y = quantize(x[i, j], params[i, P_RESOLUTION + j])
        elif beta > 0.0:  # the rate from the angle just measured and the last one
            rate = 0.0 if starting else filtered_rate(
                out[i, OUT_READING + j], memory[i, S_LAST + j], memory[i, S_RATE + j], beta, dt)
            memory[i, S_RATE + j] = rate
            y = rate
        else:
            y = x[i, j + 3]
        stuck = False
        for f in range(count):
            if int(sensor_faults[i, f, 1]) != s:
                continue
            onset = sensor_faults[i, f, 2]
            if not fault_is_active(time, onset, sensor_faults[i, f, 3]):
                continue
            code = int(sensor_faults[i, f, 0])
            if code == STUCK:
                stuck = True
                if memory[i, S_STUCK + s] == 0.0:
                    memory[i, S_HELD + s] = y
            last = y if starting else memory[i, S_LAST + s]
            y = sensor_reading(code, y, time, onset, sensor_faults[i, f, 4],
                               int(sensor_faults[i, f, 5]), f, step, memory[i, S_HELD + s], last)
        memory[i, S_STUCK + s] = 1.0 if stuck else 0.0
        out[i, OUT_READING + s] = y
    slots = int(params[i, P_DELAY]) + 1
    noisy = params[i, P_NOISE] > 0.0 or params[i, P_NOISE + 1] > 0.0
    key = int(params[i, P_NOISE_KEY])
    for s in range(6):
        memory[i, S_LAST + s] = out[i, OUT_READING + s]
        if starting:
            for k in range(slots):
                delay[i, k, s] = out[i, OUT_READING + s]
        else:
            delay[i, step % slots, s] = out[i, OUT_READING + s]
        out[i, OUT_OBS + s] = delay[i, (step + 1) % slots, s]
    if noisy:  # signals 0-2 are angles, 3-5 rates
        for pair in range(3):
            z1, z2 = normal_pair(key, pair, step)
            out[i, OUT_OBS + 2 * pair] += params[i, P_NOISE + (2 * pair) // 3] * z1
            out[i, OUT_OBS + 2 * pair + 1] += params[i, P_NOISE + (2 * pair + 1) // 3] * z2


@jit
def _clip(value, bound):
    return min(max(value, -bound), bound)


@jit(inline="always")
def _observe(out, i, params, x, time, bounds):
    """Reference of eq. (48) at ``time``, the error, and the observation clipped to ``bounds``.

    Returns the squared norms ||e||^2 and ||e'||^2 of the true errors for the reward.
    """
    error_cost = rate_cost = 0.0
    for j in range(3):
        q_d, qd_d, qdd_d = cycloid(params[i, P_Q0 + j], params[i, P_TRAVEL + j],
                                   params[i, P_T_FINAL], time)  # eq. (48)
        error, rate_error = q_d - x[i, j], qd_d - x[i, 3 + j]
        out[i, OUT_ERROR + j] = error
        error_cost += error * error
        rate_cost += rate_error * rate_error
        out[i, OUT_OBS + j] = _clip(out[i, OUT_OBS + j], bounds[j])
        out[i, OUT_OBS + 3 + j] = _clip(out[i, OUT_OBS + 3 + j], bounds[3 + j])
        out[i, OUT_OBS + 6 + j] = _clip(q_d, bounds[6 + j])
        out[i, OUT_OBS + 9 + j] = _clip(qd_d, bounds[9 + j])
        out[i, OUT_OBS + 12 + j] = _clip(qdd_d, bounds[12 + j])
    return error_cost, rate_cost


@jit(inline="always")
def finish_step(i, params, knots, sensor_faults, x, x_new, steps, memory, delay, torque_cost,
                out, bounds):
    """Last part of a step of arm ``i``, from the integrated state ``x_new`` (6 values).

    A state beyond :data:`DIVERGENCE_LIMITS` (or not finite) ends the run as diverged and is
    not kept; then the measurement, the observation and the reward at the new time.
    """
    dt = params[i, P_DT]
    diverged = False
    for j in range(6):
        if not abs(x_new[j]) <= DIVERGENCE_LIMITS[j]:
            diverged = True  # also catches NaN and inf
    if not diverged:
        for j in range(6):
            x[i, j] = x_new[j]
    steps[i] += 1
    time = steps[i] * dt
    for j in range(6):
        out[i, OUT_X + j] = x[i, j]
    measure(out, i, params, sensor_faults, x, steps[i], time, memory, delay, False)
    error_cost, rate_cost = _observe(out, i, params, x, time, bounds)
    out[i, OUT_REWARD] = -(params[i, P_WEIGHTS] * error_cost
                           + params[i, P_WEIGHTS + 1] * rate_cost
                           + params[i, P_WEIGHTS + 2] * torque_cost)
    out[i, OUT_TERMINATED] = 1.0 if diverged else 0.0
    out[i, OUT_TRUNCATED] = 1.0 if (steps[i] >= params[i, P_NUM_STEPS] and not diverged) else 0.0
    out[i, OUT_TIME] = time
    out[i, OUT_PAYLOAD] = payload_mass(time, knots, i, int(params[i, P_NUM_KNOTS]))


@jit
def _step_arm(i, params, knots, sines, faults, sensor_faults, x, steps, held, locked, torque,
              memory, delay, commands, out, bounds):
    """One control step of arm ``i`` with RK4 on the AKB model; its state updated in place."""
    torque_cost = begin_step(i, params, sines, faults, steps, held, locked, torque, commands,
                             out)
    x_new = _rk4(x[i, 0], x[i, 1], x[i, 2], x[i, 3], x[i, 4], x[i, 5], out[i, OUT_DELIVERED],
                 out[i, OUT_DELIVERED + 1], out[i, OUT_DELIVERED + 2], out[i, OUT_STEP_START],
                 params[i, P_DT], knots, sines, i, int(params[i, P_NUM_KNOTS]),
                 int(params[i, P_NUM_SINES]), (out[i, OUT_DISTURBANCE],
                                               out[i, OUT_DISTURBANCE + 1],
                                               out[i, OUT_DISTURBANCE + 2]))
    finish_step(i, params, knots, sensor_faults, x, x_new, steps, memory, delay, torque_cost,
                out, bounds)


@jit
def _reset_arm(i, params, knots, sines, sensor_faults, x, steps, held, locked, torque, memory,
               delay, out, bounds):
    """Put arm ``i`` at rest at q(0), clear its memory and write its reset output row."""
    for j in range(3):
        x[i, j] = params[i, P_Q0 + j]
        x[i, 3 + j] = 0.0
        held[i, j] = 0.0
        locked[i, j] = False
        torque[i, j] = 0.0
    for k in range(S_SIZE):
        memory[i, k] = 0.0
    steps[i] = 0
    for k in range(OUT_SIZE):
        out[i, k] = 0.0
    d1, d2, d3 = disturbance_torque(0.0, sines, i, int(params[i, P_NUM_SINES]))
    out[i, OUT_DISTURBANCE], out[i, OUT_DISTURBANCE + 1], out[i, OUT_DISTURBANCE + 2] = d1, d2, d3
    for j in range(6):
        out[i, OUT_X + j] = x[i, j]
    measure(out, i, params, sensor_faults, x, 0, 0.0, memory, delay, True)
    _observe(out, i, params, x, 0.0, bounds)
    for j in range(3):
        out[i, OUT_ERROR + j] = 0.0  # reported as zero at reset
    out[i, OUT_PAYLOAD] = payload_mass(0.0, knots, i, int(params[i, P_NUM_KNOTS]))


@jit(nogil=True)
def step_rows(start, stop, params, knots, sines, faults, sensor_faults, x, steps, held, locked,
              torque, memory, delay, commands, active, out, bounds):
    """Step the arms ``start <= i < stop`` whose ``active`` flag is set.

    Compiled without the GIL, so threads can step disjoint ranges of arms at once
    (:meth:`puma_env.batch.ArmBatch.step`).
    """
    for i in range(start, stop):
        if active[i]:
            _step_arm(i, params, knots, sines, faults, sensor_faults, x, steps, held, locked,
                      torque, memory, delay, commands, out, bounds)


@jit
def reset_rows(params, knots, sines, sensor_faults, x, steps, held, locked, torque, memory, delay,
               mask, out, bounds):
    """Reset the arms whose ``mask`` flag is set and write their reset output rows."""
    for i in range(params.shape[0]):
        if mask[i]:
            _reset_arm(i, params, knots, sines, sensor_faults, x, steps, held, locked, torque,
                       memory, delay, out, bounds)
