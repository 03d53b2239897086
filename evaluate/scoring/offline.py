"""Performance indices of a tracking trajectory: the paper's IAE, ISE, IATE, ISV and the rest.

Section 5 of the paper scores each controller, joint by joint (Table 1), by

    IAE  = int_0^tf |e_j(t)| dt,                                    # eq. (50)
    ISE  = int_0^tf e_j(t)^2 dt,                                    # eq. (51)
    IATE = int_0^tf t |e_j(t)| dt,                                  # eq. (52)
    ISV  = int_0^tf u_j(t)^2 dt.                                    # eq. (53)

The paper prints ``e_1`` and ``u_1`` in eq. (50)-(53) but tabulates every joint, so the indices
are evidently per joint: here each is evaluated on each column of ``e`` (or ``u``) separately.
Beside them this module gives the RMS and peak error, a chattering index of the control signal
and, per actuator-fault onset, the peak error after the onset and the recovery time.

Everything here is a pure function of arrays sampled on the simulation grid:

* ``t`` of shape ``(T,)``, strictly increasing (s);
* ``e`` of shape ``(T, n)``, the tracking error ``q_d - q`` (rad);
* ``u`` of shape ``(T, n)``, the commanded torque (N m).

Integrals use the trapezoidal rule on that grid, so they are exact for piecewise-linear
signals and otherwise carry the rule's ``O(dt^2)`` error. Non-finite input raises
:class:`ValueError`: for a diverged run, pass only the finite part of the trajectory.

Metric names, labels, units and descriptions live in :data:`METRICS` and
:data:`FAULT_METRICS`, beside the records :class:`EpisodeMetrics` and :class:`FaultMetrics`, in
:mod:`evaluate.scoring.metrics` (shared with the online path, :mod:`evaluate.scoring.online`); they are
importable from here too.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from evaluate.scoring.metrics import DEFAULT_SETTLE_THRESHOLD, EpisodeMetrics, FaultMetrics
from puma_env.typing import FloatArray

__all__ = ["chattering_index", "compute_metrics", "fault_response", "iae", "iate", "ise", "isv",
           "peak_error", "rms_error"]

try:
    _trapezoid = np.trapezoid
except AttributeError:  # numpy < 2.0
    _trapezoid = np.trapz


# --- validation ------------------------------------------------------------------------------


def _check_time(t: ArrayLike) -> FloatArray:
    """``t`` as a finite, strictly increasing float array of shape ``(T,)`` with ``T >= 2``."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2:
        raise ValueError(f"t must have shape (T,) with T >= 2, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("t contains non-finite values")
    if not np.all(np.diff(t) > 0.0):
        raise ValueError("t must be strictly increasing")
    return t


def _check_signal(t: FloatArray, x: ArrayLike, name: str) -> FloatArray:
    """``x`` as a finite float array of shape ``(T, n)`` matching ``t`` of shape ``(T,)``."""
    x = np.asarray(x, dtype=float)
    if x.ndim != 2 or x.shape[0] != t.shape[0]:
        raise ValueError(
            f"{name} has shape {x.shape}, expected ({t.shape[0]}, n) to match t of shape "
            f"{t.shape}"
        )
    if not np.all(np.isfinite(x)):
        raise ValueError(
            f"{name} contains non-finite values; pass only the finite part of a diverged run"
        )
    return x


# --- the paper's indices, eq. (50)-(53) ------------------------------------------------------


def iae(t: ArrayLike, e: ArrayLike) -> FloatArray:
    """Integral of absolute error per joint, eq. (50).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    e : array_like, shape (T, n)
        Tracking error (rad).

    Returns
    -------
    ndarray, shape (n,)
        ``int |e_j| dt`` by the trapezoidal rule (rad s).

    Examples
    --------
    >>> t = np.linspace(0.0, 2.0, 3)
    >>> iae(t, np.full((3, 1), -0.5))
    array([1.])
    """
    t = _check_time(t)
    e = _check_signal(t, e, "e")
    return _trapezoid(np.abs(e), t, axis=0)  # eq. (50)


def ise(t: ArrayLike, e: ArrayLike) -> FloatArray:
    """Integral of squared error per joint, eq. (51).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    e : array_like, shape (T, n)
        Tracking error (rad).

    Returns
    -------
    ndarray, shape (n,)
        ``int e_j^2 dt`` by the trapezoidal rule (rad^2 s).
    """
    t = _check_time(t)
    e = _check_signal(t, e, "e")
    return _trapezoid(e**2, t, axis=0)  # eq. (51)


def iate(t: ArrayLike, e: ArrayLike) -> FloatArray:
    """Integral of time-weighted absolute error per joint, eq. (52).

    The weight is the absolute time ``t``, as in the paper, not the time since the start of the
    evaluated window.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    e : array_like, shape (T, n)
        Tracking error (rad).

    Returns
    -------
    ndarray, shape (n,)
        ``int t |e_j| dt`` by the trapezoidal rule (rad s^2).
    """
    t = _check_time(t)
    e = _check_signal(t, e, "e")
    return _trapezoid(t[:, None] * np.abs(e), t, axis=0)  # eq. (52)


def isv(t: ArrayLike, u: ArrayLike) -> FloatArray:
    """Integral of squared control torque per joint, eq. (53).

    The paper prints ``u_1`` in eq. (53) but tabulates all three joints; this is the index of
    each joint's own torque ``u_j``, the commanded torque (before any actuator fault).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    u : array_like, shape (T, n)
        Commanded joint torque (N m).

    Returns
    -------
    ndarray, shape (n,)
        ``int u_j^2 dt`` by the trapezoidal rule (N^2 m^2 s).
    """
    t = _check_time(t)
    u = _check_signal(t, u, "u")
    return _trapezoid(u**2, t, axis=0)  # eq. (53)


# --- further metrics -------------------------------------------------------------------------


def rms_error(t: ArrayLike, e: ArrayLike) -> FloatArray:
    """Time-weighted root-mean-square error per joint, ``sqrt(ISE / (t[-1] - t[0]))``.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    e : array_like, shape (T, n)
        Tracking error (rad).

    Returns
    -------
    ndarray, shape (n,)
        RMS error (rad); on a uniform grid it equals the sample RMS up to end corrections.
    """
    t = _check_time(t)
    return np.sqrt(ise(t, e) / (t[-1] - t[0]))


def peak_error(e: ArrayLike) -> FloatArray:
    """Largest absolute error per joint.

    Parameters
    ----------
    e : array_like, shape (T, n)
        Tracking error (rad), finite.

    Returns
    -------
    ndarray, shape (n,)
        ``max_k |e_j(t_k)|`` (rad).
    """
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or e.shape[0] < 1:
        raise ValueError(f"e has shape {e.shape}, expected (T, n) with T >= 1")
    if not np.all(np.isfinite(e)):
        raise ValueError("e contains non-finite values")
    return np.max(np.abs(e), axis=0)


def chattering_index(t: ArrayLike, u: ArrayLike) -> FloatArray:
    """Chattering index: total variation of the torque per unit time, per joint.

    ``TV_j = sum_k |u_j(t_{k+1}) - u_j(t_k)| / (t[-1] - t[0])``.

    Total variation is the standard measure of how much a signal moves up and down; divided by
    the duration it is the mean of ``|du/dt|``. A slow torque contributes little however large
    it is (a sinusoid of amplitude B and angular frequency w contributes ``2 B w / pi``), while
    switching of the kind sliding-mode control produces adds twice its amplitude at every sign
    change, so the index is dominated by chattering when there is any.

    The index depends on the grid: for a smooth torque it converges, as ``dt -> 0``, to
    ``mean |du/dt|``, but switching at the sample rate changes sign up to once per step, so its
    contribution grows like ``1 / dt``. Compare controllers only at the same control period.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    u : array_like, shape (T, n)
        Commanded joint torque (N m).

    Returns
    -------
    ndarray, shape (n,)
        Total variation per second (N m/s).
    """
    t = _check_time(t)
    u = _check_signal(t, u, "u")
    return np.sum(np.abs(np.diff(u, axis=0)), axis=0) / (t[-1] - t[0])


def fault_response(
    t: ArrayLike,
    e: ArrayLike,
    onset: float,
    settle_threshold: float = DEFAULT_SETTLE_THRESHOLD,
) -> FaultMetrics:
    """Peak error and recovery time of each joint after one fault onset.

    A joint has recovered at the first sample ``t_r >= onset`` from which ``|e_j| <
    settle_threshold`` holds at every sample up to the end of ``t``; the recovery time is
    ``t_r - onset``, resolved to one grid step (``t_r`` lies at most one step after the true
    crossing). A later fault inside the window counts against the recovery from this one.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    e : array_like, shape (T, n)
        Tracking error (rad).
    onset : float
        Fault onset time (s), with ``t[0] <= onset < t[-1]``.
    settle_threshold : float, optional
        Threshold on ``|e|`` (rad), positive.

    Returns
    -------
    FaultMetrics
        See its attributes for the convention when a joint never recovers.
    """
    t = _check_time(t)
    e = _check_signal(t, e, "e")
    if not settle_threshold > 0.0:
        raise ValueError(f"settle_threshold must be positive, got {settle_threshold}")
    if not t[0] <= onset < t[-1]:
        raise ValueError(
            f"fault onset {onset} s is outside the evaluated window [{t[0]}, {t[-1]}) s"
        )
    after = t >= onset
    t_after = t[after]
    abs_after = np.abs(e[after])
    above = abs_after >= settle_threshold  # (m, n)
    m = above.shape[0]
    last_above = m - 1 - np.argmax(above[::-1], axis=0)  # valid where the joint was ever above
    settle = t_after[np.minimum(last_above + 1, m - 1)]  # the last sample if never recovered
    recovery_time = np.where(above.any(axis=0), settle - onset, 0.0)
    recovered = ~above[-1]
    return FaultMetrics(
        onset=float(onset),
        peak=tuple(float(x) for x in abs_after.max(axis=0)),
        recovery_time=tuple(float(x) for x in recovery_time),
        recovered=tuple(bool(x) for x in recovered),
    )


def compute_metrics(
    t: ArrayLike,
    e: ArrayLike,
    u: ArrayLike,
    fault_onsets: Sequence[float] = (),
    *,
    settle_threshold: float = DEFAULT_SETTLE_THRESHOLD,
    t_start: float = 0.0,
    t_end: float | None = None,
) -> EpisodeMetrics:
    """All metrics of one episode on the samples with ``t_start <= t <= t_end``.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times (s), strictly increasing.
    e : array_like, shape (T, n)
        Tracking error ``q_d - q`` (rad), finite.
    u : array_like, shape (T, n)
        Commanded joint torque (N m), finite.
    fault_onsets : sequence of float, optional
        Actuator-fault onset times (s), each inside the evaluated window; one
        :class:`FaultMetrics` per entry, in order.
    settle_threshold : float, optional
        Threshold on ``|e|`` for the recovery times (rad), default 1e-2.
    t_start, t_end : float, optional
        Evaluated window (s); ``t_end`` defaults to ``t[-1]``. The integrals run from the first
        to the last sample inside it; at least two samples must lie inside.

    Returns
    -------
    EpisodeMetrics

    Raises
    ------
    ValueError
        On non-finite input (naming the array), on mismatched shapes (naming them), on a
        window holding fewer than two samples, or on a fault onset outside the window.

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> m = compute_metrics(t, np.full((11, 3), 0.1), np.zeros((11, 3)))
    >>> [round(x, 12) for x in m.iae]
    [0.1, 0.1, 0.1]
    """
    t = _check_time(t)
    e = _check_signal(t, e, "e")
    u = _check_signal(t, u, "u")
    if e.shape != u.shape:
        raise ValueError(f"e has shape {e.shape} but u has shape {u.shape}")
    t_stop = t[-1] if t_end is None else t_end
    window = (t >= t_start) & (t <= t_stop)
    if np.count_nonzero(window) < 2:
        raise ValueError(f"fewer than two samples of t lie in [{t_start}, {t_stop}] s")
    t, e, u = t[window], e[window], u[window]

    def as_tuple(x: FloatArray) -> tuple[float, ...]:
        return tuple(float(v) for v in x)

    return EpisodeMetrics(
        iae=as_tuple(iae(t, e)),
        ise=as_tuple(ise(t, e)),
        iate=as_tuple(iate(t, e)),
        isv=as_tuple(isv(t, u)),
        rms=as_tuple(rms_error(t, e)),
        peak=as_tuple(peak_error(e)),
        chattering=as_tuple(chattering_index(t, u)),
        faults=tuple(fault_response(t, e, onset, settle_threshold) for onset in fault_onsets),
        t_start=float(t[0]),
        t_end=float(t[-1]),
        settle_threshold=float(settle_threshold),
    )
