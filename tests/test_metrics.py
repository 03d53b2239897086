"""Metrics against analytic signals whose integrals are known in closed form.

Grid: 10 001 points on [0, 10] s, h = 1e-3 s. Tolerances follow the trapezoidal rule's error
on that grid, |E| <= T h^2 max|f''| / 12 on each smooth piece:

* constant and linear integrands (|c|, |a t|, t |c|) are integrated exactly: rel 1e-12
  (rounding only);
* quadratic integrands (a^2 t^2, a t^2): |E| = T h^2 |f''| / 12 exactly, rel 5e-9 here;
* |A sin(w t)| with its zeros on the grid: |E| <= T h^2 A w^2 / 12;
* sin^2 and cos^2 over whole periods are trigonometric polynomials, for which the rule on a
  uniform periodic grid is exact: rel 1e-12.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluate.scoring.metrics import FAULT_METRICS, METRICS, EpisodeMetrics, FaultMetrics
from evaluate.scoring.offline import (chattering_index, compute_metrics, fault_response, iae, iate,
                                      ise, isv, peak_error, rms_error)

T_END = 10.0  # s
N = 10_001
H = T_END / (N - 1)  # s, grid step
T = np.linspace(0.0, T_END, N)
EXACT = 1e-12  # relative tolerance where the trapezoidal rule is exact
W = 2.0 * np.pi  # rad/s, ten whole periods on [0, 10]


def col(x: np.ndarray) -> np.ndarray:
    """A single-joint signal of shape (T, 1)."""
    return x[:, None]


# --- the paper's indices, eq. (50)-(53) ------------------------------------------------------


def test_constant_error():
    c = 0.3
    e = col(np.full(N, c))
    assert iae(T, e)[0] == pytest.approx(c * T_END, rel=EXACT)
    assert ise(T, e)[0] == pytest.approx(c**2 * T_END, rel=EXACT)
    assert iate(T, e)[0] == pytest.approx(c * T_END**2 / 2, rel=EXACT)
    assert rms_error(T, e)[0] == pytest.approx(c, rel=EXACT)


def test_ramp_error():
    a = 0.05
    e = col(a * T)
    # k t^2 integrates with error T h^2 (2 k) / 12 against k T^3 / 3: relative h^2 / (2 T^2)
    quadratic = 1.01 * H**2 / (2.0 * T_END**2)
    assert iae(T, e)[0] == pytest.approx(a * T_END**2 / 2, rel=EXACT)
    assert ise(T, e)[0] == pytest.approx(a**2 * T_END**3 / 3, rel=quadratic)
    assert iate(T, e)[0] == pytest.approx(a * T_END**3 / 3, rel=quadratic)


def test_sinusoid_error_over_whole_periods():
    amplitude = 0.2
    e = col(amplitude * np.sin(W * T))
    abs_bound = T_END * H**2 * amplitude * W**2 / 12.0
    assert abs(iae(T, e)[0] - 2.0 * amplitude * T_END / np.pi) <= abs_bound  # 2 A / w per hump
    assert ise(T, e)[0] == pytest.approx(amplitude**2 * T_END / 2, rel=EXACT)
    assert rms_error(T, e)[0] == pytest.approx(amplitude / np.sqrt(2.0), rel=EXACT)


def test_isv_of_cosine_torque():
    b = 40.0
    u = col(b * np.cos(W * T))
    assert isv(T, u)[0] == pytest.approx(b**2 * T_END / 2, rel=EXACT)


def test_negative_error_gives_same_absolute_indices():
    e = col(0.1 * np.sin(W * T) + 0.05)
    for metric in (iae, ise, iate, rms_error):
        np.testing.assert_allclose(metric(T, -e), metric(T, e), rtol=0, atol=0)
    np.testing.assert_array_equal(peak_error(-e), peak_error(e))


def test_joints_are_independent():
    e = np.column_stack([np.full(N, 0.3), 0.05 * T, 0.2 * np.sin(W * T)])
    u = np.column_stack([np.zeros(N), np.full(N, 2.0), 40.0 * np.cos(W * T)])
    m = compute_metrics(T, e, u)
    for j in range(3):
        alone = compute_metrics(T, e[:, [j]], u[:, [j]])
        for name in METRICS:
            alone_j = getattr(alone, name)[0]
            assert getattr(m, name)[j] == pytest.approx(alone_j, rel=EXACT), name
    np.testing.assert_allclose(m.iae, [3.0, 2.5, 4.0 / np.pi], rtol=1e-5)  # |sin|: rel 5e-6
    np.testing.assert_allclose(m.isv, [0.0, 40.0, 8000.0], rtol=EXACT)


def test_peak_error():
    e = np.column_stack([0.2 * np.sin(W * T), -0.7 * np.exp(-T)])
    np.testing.assert_allclose(peak_error(e), [0.2, 0.7], rtol=EXACT)


# --- fault response ----------------------------------------------------------------------------


def test_recovery_time_of_exponential_decay():
    onset, tau, threshold = 2.0, 0.5, 1e-2
    decay = np.where(T >= onset, np.exp(-(T - onset) / tau), 0.0)
    e = np.column_stack([decay, -0.5 * decay])
    fault = fault_response(T, e, onset, threshold)
    expected = tau * np.log(np.array([1.0, 0.5]) / threshold)  # |e| = threshold
    assert fault.onset == onset
    assert fault.recovered == (True, True)
    np.testing.assert_allclose(fault.peak, [1.0, 0.5], rtol=EXACT)
    lag = np.array(fault.recovery_time) - expected
    assert np.all((lag >= 0.0) & (lag <= H)), lag  # within one grid step after the crossing


def test_never_recovered_is_flagged_and_finite():
    onset = 3.0
    e = col(np.where(T >= onset, 0.05, 0.0))
    fault = fault_response(T, e, onset, 1e-2)
    assert fault.recovered == (False,)
    assert fault.recovery_time[0] == pytest.approx(T_END - onset, rel=EXACT)
    assert fault.peak[0] == pytest.approx(0.05, rel=EXACT)


def test_error_below_threshold_recovers_at_once():
    fault = fault_response(T, col(np.full(N, 1e-3)), 2.0, 1e-2)
    assert fault.recovered == (True,)
    assert fault.recovery_time == (0.0,)


def test_transient_before_onset_is_ignored():
    e = col(np.where(T < 1.0, 1.0, 0.0))
    fault = fault_response(T, e, 2.0, 1e-2)
    assert fault.peak == (0.0,)
    assert fault.recovery_time == (0.0,)


def test_compute_metrics_reports_one_fault_entry_per_onset():
    e = np.column_stack([np.where(T >= 2.0, np.exp(-(T - 2.0)), 0.0), np.zeros(N)])
    m = compute_metrics(T, e, np.zeros((N, 2)), fault_onsets=(2.0, 3.0), settle_threshold=0.1)
    assert [f.onset for f in m.faults] == [2.0, 3.0]
    assert m.faults[0].recovery_time[0] == pytest.approx(np.log(10.0), abs=H)
    assert m.faults[1].recovery_time[0] == pytest.approx(np.log(10.0) - 1.0, abs=H)
    assert m.faults[0].recovered == (True, True)


# --- chattering index --------------------------------------------------------------------------


def test_chattering_of_constant_is_zero():
    np.testing.assert_array_equal(chattering_index(T, col(np.full(N, 80.0))), [0.0])


def test_chattering_of_sinusoid():
    b = 40.0
    u = col(b * np.sin(W * T))  # extrema on the grid: the discrete variation is exact
    assert chattering_index(T, u)[0] == pytest.approx(2.0 * b * W / np.pi, rel=1e-9)


def test_chattering_of_square_wave():
    b, f = 3.0, 5.0  # N m, Hz: a switch every 100 samples
    u = col(b * (-1.0) ** (np.arange(N) // 100))
    assert chattering_index(T, u)[0] == pytest.approx(4.0 * b * f, rel=EXACT)


# --- window, record, validation ----------------------------------------------------------------


def test_window_restricts_the_integrals():
    e = col(np.full(N, 0.3))
    m = compute_metrics(T, e, np.zeros((N, 1)), t_start=2.0, t_end=6.0)
    assert (m.t_start, m.t_end) == (2.0, 6.0)
    assert m.iae[0] == pytest.approx(0.3 * 4.0, rel=1e-9)
    assert m.iate[0] == pytest.approx(0.3 * (6.0**2 - 2.0**2) / 2, rel=1e-9)


def test_to_dict_is_strict_json():
    e = col(np.where(T >= 2.0, 0.05, 0.0))
    m = compute_metrics(T, e, col(np.sin(T)), fault_onsets=(2.0,))
    d = json.loads(json.dumps(m.to_dict(), allow_nan=False))
    assert set(METRICS) <= set(d)
    assert set(FAULT_METRICS) <= set(d["faults"][0])
    assert d["faults"][0]["recovered"] == [False]
    assert isinstance(m, EpisodeMetrics) and isinstance(m.faults[0], FaultMetrics)


@pytest.mark.parametrize("name", ["e", "u"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_is_rejected(name, bad):
    arrays = {"e": np.zeros((N, 3)), "u": np.zeros((N, 3))}
    arrays[name][N // 2, 1] = bad
    with pytest.raises(ValueError, match=rf"^{name} contains non-finite"):
        compute_metrics(T, arrays["e"], arrays["u"])


def test_non_finite_time_is_rejected():
    t = T.copy()
    t[-1] = np.nan
    with pytest.raises(ValueError, match=r"^t contains non-finite"):
        iae(t, np.zeros((N, 3)))


def test_shape_mismatch_names_the_shapes():
    with pytest.raises(ValueError, match=r"e has shape \(10000, 3\).*t of shape \(10001,\)"):
        compute_metrics(T, np.zeros((N - 1, 3)), np.zeros((N, 3)))
    with pytest.raises(ValueError, match=r"e has shape \(10001, 3\) but u has shape \(10001, 2\)"):
        compute_metrics(T, np.zeros((N, 3)), np.zeros((N, 2)))
    with pytest.raises(ValueError, match=r"u has shape \(10001,\)"):
        isv(T, np.zeros(N))


def test_onset_outside_window_is_rejected():
    with pytest.raises(ValueError, match="outside the evaluated window"):
        compute_metrics(T, np.zeros((N, 3)), np.zeros((N, 3)), fault_onsets=(12.0,))
