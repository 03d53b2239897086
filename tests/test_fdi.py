"""Fault diagnosis: the ground-truth labels of the envs and records, and the FDI metrics against
hand-computed alarm sequences."""

from __future__ import annotations

import numpy as np
import pytest

from evaluate.running.episode import run_episode
from puma_env import scenarios
from puma_env.env import PumaFaultyEnv
from puma_env.fault_labels import LABEL_KEYS, kind_name, scenario_labels
from puma_env.faults import FAULT_KINDS
from puma_env.sensors import SENSOR_FAULT_KINDS
from puma_env.vector_env import PumaFaultyVectorEnv, arm_info
from tests.conftest import PD

DT = 1e-3
ONSET, END = 0.005, 0.012  # s: steps 5 to 11 are faulty
BASE = scenarios.nominal().replace(name="labels", duration=0.02)
ACTUATOR_EXTRA = {"bias": {"magnitude": 20.0}, "loss_of_effectiveness": {"loss": 0.5},
                  "lock_in_place": {}, "incipient": {"magnitude": 20.0, "ramp_time": 0.01}}
SENSOR_EXTRA = {"stuck": {}, "bias": {"offset": 0.01}, "drift": {"rate": 0.1},
                "dropout": {"probability": 0.5, "seed": 3}}


def _actuator(kind: str, joint: int = 2):
    return BASE.replace(faults=(FAULT_KINDS[kind](joint=joint, onset=ONSET, end=END,
                                                  **ACTUATOR_EXTRA[kind]),))


def _sensor(kind: str, signal: str, joint: int = 3):
    cls = SENSOR_FAULT_KINDS[kind]
    return BASE.replace(sensor_faults=(cls(joint=joint, onset=ONSET, end=END, signal=signal,
                                           **SENSOR_EXTRA[kind]),))


def _expected(times: np.ndarray, joint: int, code: int) -> tuple[np.ndarray, np.ndarray]:
    """Hand-computed labels: one joint faulty for ONSET <= t < END (steps of 1 ms)."""
    steps = np.rint(times / DT).astype(int)
    on = (steps >= round(ONSET / DT)) & (steps < round(END / DT))
    active = np.zeros((len(times), 3), dtype=bool)
    active[:, joint - 1] = on
    return active, np.where(active, code, 0)


def _run_single(scenario) -> list[dict]:
    env = PumaFaultyEnv(scenario)
    controller = PD()
    obs, info = env.reset(seed=0)
    infos = []
    for _ in range(scenario.num_steps):
        obs, _, _, _, info = env.step(controller.act(obs))
        infos.append(info)
    return infos


@pytest.mark.parametrize("kind", sorted(FAULT_KINDS))
def test_actuator_labels_mark_the_faulty_joint_over_the_steps_it_acts(kind):
    infos = _run_single(_actuator(kind))
    starts = np.array([info["step_start_time"] for info in infos])
    active, code = _expected(starts, 2, FAULT_KINDS[kind].code)
    np.testing.assert_array_equal([i["actuator_fault_active"] for i in infos], active)
    np.testing.assert_array_equal([i["actuator_fault_kind"] for i in infos], code)
    assert not np.any([i["sensor_fault_active"] for i in infos])
    assert kind_name(FAULT_KINDS[kind].code) == kind


@pytest.mark.parametrize("signal", ["q", "qd"])
@pytest.mark.parametrize("kind", sorted(SENSOR_FAULT_KINDS))
def test_sensor_labels_mark_the_faulty_joint_over_the_readings_it_corrupts(kind, signal):
    infos = _run_single(_sensor(kind, signal))
    times = np.array([info["time"] for info in infos])
    active, code = _expected(times, 3, SENSOR_FAULT_KINDS[kind].code)
    np.testing.assert_array_equal([i["sensor_fault_active"] for i in infos], active)
    np.testing.assert_array_equal([i["sensor_fault_kind"] for i in infos], code)
    assert not np.any([i["actuator_fault_active"] for i in infos])
    assert kind_name(SENSOR_FAULT_KINDS[kind].code, sensor=True) == kind


def test_the_vector_env_gives_each_arm_the_single_envs_labels():
    """Arms of different scenarios (every kind, composed faults on one joint), batched arrays
    of shape (N, 3), across a NEXT_STEP autoreset."""
    composed = BASE.replace(faults=(FAULT_KINDS["bias"](joint=1, onset=0.002, magnitude=5.0),
                                    FAULT_KINDS["lock_in_place"](joint=1, onset=ONSET, end=END)))
    chosen = ([_actuator(k, joint=1 + n % 3) for n, k in enumerate(sorted(FAULT_KINDS))]
              + [_sensor(k, s) for k in sorted(SENSOR_FAULT_KINDS) for s in ("q", "qd")]
              + [composed])
    n = len(chosen)
    envs = PumaFaultyVectorEnv(n, scenario=chosen)
    obs, info = envs.reset(seed=0)
    controllers = [PD() for _ in range(n)]
    singles = [PumaFaultyEnv(s) for s in chosen]
    single_obs = [env.reset(seed=0)[0] for env in singles]
    for step in range(BASE.num_steps + 3):  # past the end: the autoreset's step and after
        assert info["actuator_fault_kind"].shape == (n, 3)
        actions = np.array([c.act(o) for c, o in zip(controllers, obs)])
        obs, _, _, _, info = envs.step(actions)
        for i, env in enumerate(singles):
            if step == BASE.num_steps:  # the NEXT_STEP reset of every arm
                single_obs[i], expected = env.reset()
            else:
                single_obs[i], _, _, _, expected = env.step(actions[i])
            got = arm_info(info, i)
            for key in LABEL_KEYS:
                np.testing.assert_array_equal(got[key], expected[key], err_msg=f"{key} arm {i}")
    assert composed.faults[1].code == 3  # the lock, the last on joint 1, is its kind


def test_the_trajectory_record_derives_the_labels_the_env_gave():
    scenario = BASE.replace(faults=_actuator("bias").faults,
                            sensor_faults=_sensor("drift", "q").sensor_faults)
    env = PumaFaultyEnv(scenario)
    infos = _run_single(scenario)
    trajectory = run_episode(env, PD(), seed=0)
    labels = trajectory.fault_labels()
    for key in ("actuator_fault_active", "actuator_fault_kind"):
        np.testing.assert_array_equal(labels[key], [i[key] for i in infos])
    for key in ("sensor_fault_active", "sensor_fault_kind"):
        assert labels[key].shape == (scenario.num_steps + 1, 3)
        np.testing.assert_array_equal(labels[key][1:], [i[key] for i in infos])
    assert not labels["sensor_fault_active"][0].any()


def test_labels_refuse_bad_input_with_a_clear_message():
    with pytest.raises(ValueError, match="one shape"):
        scenario_labels(BASE, [0.0, 1.0], [0.0])
    with pytest.raises(TypeError, match="must be a Scenario"):
        scenario_labels({"faults": []}, 0.0, 0.0)
    with pytest.raises(ValueError, match="no actuator fault kind code"):
        kind_name(9)
