"""The disturbance-observer controller: CTC where the model is exact, a bias cancelled where it
is not, compiled = numpy, and a search space for puma-tune."""

from __future__ import annotations

import numpy as np
import pytest

import agents
import puma_env
from agents.dob import DOB, DOBGains
from evaluate.running.episode import run_episode
from puma_env import PumaFaultyEnv
from puma_env.plant.faults import BiasFault
from puma_env.plant.jit import NUMBA_AVAILABLE

BIASED = puma_env.nominal().replace(name="biased", duration=1.5, faults=(
    BiasFault(joint=2, onset=0.2, magnitude=100.0),))


def _final_error(name: str, scenario) -> np.ndarray:
    trajectory = run_episode(PumaFaultyEnv(scenario), agents.make(name), seed=0)
    return np.abs(trajectory.tracking_error[-200:]).max(axis=0)


def test_dob_is_ctc_where_the_nominal_model_is_exact():
    scenario = puma_env.nominal().replace(duration=1.0)
    dob = run_episode(PumaFaultyEnv(scenario), DOB(), seed=0)
    ctc = run_episode(PumaFaultyEnv(scenario), agents.make("ctc"), seed=0)
    np.testing.assert_allclose(dob.torque_command, ctc.torque_command, rtol=0, atol=1e-2)
    np.testing.assert_allclose(dob.tracking_error, ctc.tracking_error, rtol=0, atol=1e-9)


def test_dob_cancels_a_constant_bias_that_ctc_keeps():
    """CTC keeps about M^-1 d / K_p of error under a 100 N m bias on joint 2; the observer's
    integral action brings DOB's back to the tracking error's noise floor."""
    ctc, dob = _final_error("ctc", BIASED), _final_error("dob", BIASED)
    assert ctc[1] > 0.01  # rad
    assert dob[1] < 1e-3 * ctc[1]


@pytest.mark.skipif(not NUMBA_AVAILABLE, reason="needs numba")
def test_dob_compiled_equals_numpy():
    obs = np.random.default_rng(2).uniform(-1.0, 1.0, (50, 4, 15))
    compiled, reference = DOB(num_arms=4), DOB(num_arms=4, backend="numpy")
    assert compiled.backend == "numba" and reference.backend == "numpy"
    for o in obs:
        np.testing.assert_allclose(compiled.act(o), reference.act(o), rtol=1e-12, atol=1e-9)


def test_dob_has_gains_and_a_search_space_for_puma_tune():
    assert agents.registry.gains_class_of("dob") is DOBGains
    assert set(DOBGains.search_parameters()) == {"kp", "kd", "observer_gain"}
    assert DOBGains.from_multipliers({"observer_gain": 2.0}).observer_gain == (100.0,) * 3
    assert "dob" not in agents.registry.in_group("classical")  # run when named
    restarted = DOB(num_arms=2)
    restarted.act(np.ones((2, 15)))
    restarted.reset_arms(np.array([True, False]))
    assert restarted.estimate[0].tolist() == [0.0, 0.0, 0.0]

