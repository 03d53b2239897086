"""The learned agents: spec and features, the shipped SAC model, and the numpy actor against
the torch one.

The tests that need stable-baselines3 and torch (the ``rl`` extra) are skipped when it is
missing; the import tests and the shipped model's run (numpy actor) run without it.
"""

import json
import shutil
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.learned.actor import NumpyActor, actor_path, export_actor
from agents.learned.spec import (FEATURE_CLIP, FEATURE_SCALES, FEATURE_SIZE, INTEGRAL_LIMIT,
                               AgentSpec, Features, get_config, resolve_spec)
from agents.learned.policy import DEFAULT_MODEL_PATH, read_metadata
from evaluate.running import episode
from puma_env import scenarios
from puma_env.env import PumaFaultyEnv

RL_MISSING = "the rl extra is not installed (pip install -e '.[rl]')"
SHORT = 0.5  # s, episode length of the smoke runs: 50 decisions of 10 ms


@pytest.fixture(scope="module")
def rl():
    """stable_baselines3, or skip: the tests that train or load a model need the rl extra."""
    pytest.importorskip("torch", reason=f"torch missing: {RL_MISSING}")
    return pytest.importorskip("stable_baselines3", reason=f"stable_baselines3 missing: "
                                                           f"{RL_MISSING}")


def spec(control_dt=0.01, base="ctc"):
    return AgentSpec(control_dt=control_dt, base=base, action_limit=(200.0, 200.0, 200.0),
                     feature_scales=dict(FEATURE_SCALES))


def test_import_needs_neither_stable_baselines3_nor_torch():
    code = ("import sys; sys.modules['stable_baselines3'] = None; sys.modules['torch'] = None\n"
            "import agents, agents.learned, agents.registry\n"
            "assert 'sac' in agents.registry.available()\n"
            "policy = agents.registry.make('sac')  # the shipped model's exported actor\n"
            "assert policy.backend == 'numpy' and policy.act([0.0] * 15).shape == (3,)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_import_agents_and_the_shipped_model_load_the_policy_only():
    """``import agents`` loads agents.learned.policy, never stable-baselines3 or torch; running
    the shipped model's exported actor loads neither either."""
    code = ("import sys, agents\n"
            "def loaded():\n"
            "    return sorted({'stable_baselines3', 'torch'} & set(sys.modules))\n"
            "assert 'agents.learned.policy' in sys.modules and not loaded(), loaded()\n"
            "policy = agents.registry.make('sac')\n"
            "for _ in range(20): policy.act([0.01] * 15)\n"
            "assert policy.backend == 'numpy' and not loaded(), loaded()")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_features_scale_clip_and_integrate_with_the_control_period():
    features = Features(spec(control_dt=0.01))
    obs = np.zeros(15)
    obs[6:9] = [0.01, -0.02, 1.0]  # reference angles; q = 0: errors of 0.01, -0.02, 1 rad
    first = features(obs)
    assert first.dtype == np.float32 and first.shape == (15,)
    np.testing.assert_allclose(first[0:3], [0.2, -0.4, 10.0], rtol=1e-6)  # e / 0.05, clipped
    np.testing.assert_allclose(first[6:9], [0.002, -0.004, 0.2], rtol=1e-5)  # 0.01 e / 0.05
    for _ in range(100):
        last = features(obs)
    assert last[8] == pytest.approx(INTEGRAL_LIMIT / FEATURE_SCALES["error_integral"])
    features.reset()
    np.testing.assert_array_equal(features(obs), first)


def test_spec_checks_the_control_period_and_round_trips_through_a_dict():
    assert spec(control_dt=0.01).steps_per_decision(1e-3) == 10
    with pytest.raises(ValueError, match="not a multiple"):
        spec(control_dt=0.0105).steps_per_decision(1e-3)
    with pytest.raises(ValueError, match="base"):
        spec(base="lqr")
    assert AgentSpec.from_dict(json.loads(json.dumps(spec().to_dict()))) == spec()


def test_direct_mode_bounds_the_agent_by_the_torque_limit():
    config = get_config("direct")
    direct = resolve_spec(config["env"], (400.0, 400.0, 400.0))
    assert direct.base is None and direct.action_limit == (400.0, 400.0, 400.0)
    assert direct.make_base(1e-3) is None


def test_the_shipped_model_loads_and_runs_without_nan():
    assert DEFAULT_MODEL_PATH.is_file(), "the shipped model agents/models/sac_puma.zip"
    assert DEFAULT_MODEL_PATH.stat().st_size < 5e6
    exported = actor_path(DEFAULT_MODEL_PATH)
    assert exported.is_file() and exported.stat().st_size < 2e5, exported
    policy = agents.registry.make("sac")
    assert policy.backend == "numpy"  # the export is of the shipped zip
    env = PumaFaultyEnv(scenarios.paper().replace(duration=3.5))
    obs, _ = env.reset(seed=0)
    done = False
    while not done:
        torque = policy.act(obs)
        assert np.all(np.isfinite(torque))
        obs, _, terminated, truncated, info = env.step(torque)
        done = terminated or truncated
    assert truncated and not info["diverged"]


def test_numpy_actor_matches_the_torch_actor_of_the_shipped_model(rl):
    model = rl.SAC.load(DEFAULT_MODEL_PATH, device="cpu")
    actor = NumpyActor(actor_path(DEFAULT_MODEL_PATH))
    features = np.random.default_rng(2).uniform(-FEATURE_CLIP, FEATURE_CLIP,
                                                size=(1000, FEATURE_SIZE)).astype(np.float32)
    expected = model.predict(features, deterministic=True)[0]
    batch = actor.predict(features)[0]
    assert batch.dtype == np.float32 and batch.shape == (1000, 3)
    np.testing.assert_allclose(batch, expected, rtol=0, atol=1e-5)
    one_by_one = np.array([actor.predict(f)[0] for f in features[:100]])
    np.testing.assert_allclose(one_by_one, expected[:100], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="deterministic"):
        actor.predict(features[0], deterministic=False)


def _flat_metrics(metrics):
    out = metrics.to_dict()
    faults = out.pop("faults")
    values = [v for value in out.values() for v in np.ravel(value)]
    for fault in faults:
        values += [v for value in fault.values() for v in np.ravel(value)]
    return np.array(values, dtype=float)


def test_numpy_and_torch_actors_score_the_paper_scenario_alike(rl):
    """The full paper episode of the shipped model: torques within 2e-4 N m (about 1e-6 of the
    200 N m correction, float32 rounding; 8.5e-5 N m measured), metrics within 1e-6."""
    runs = {}
    for backend in ("numpy", "torch"):
        policy = agents.registry.make("sac", backend=backend)
        assert policy.backend == backend
        trajectory = episode.run_episode(PumaFaultyEnv(scenarios.paper()), policy,
                                         seed=0)
        assert trajectory.status == "ok"
        runs[backend] = trajectory
    numpy_run, torch_run = runs["numpy"], runs["torch"]
    np.testing.assert_allclose(numpy_run.torque_command, torch_run.torque_command, rtol=0,
                               atol=2e-4)
    np.testing.assert_allclose(_flat_metrics(episode.episode_metrics(numpy_run)),
                               _flat_metrics(episode.episode_metrics(torch_run)), rtol=1e-6)


def test_a_missing_model_is_named_not_its_metadata(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no SAC model .*nowhere\.zip \(nor its "
                                                r"exported actor nowhere\.actor\.npz\)"):
        read_metadata(tmp_path / "nowhere.zip")
    (tmp_path / "bare.zip").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match=r"no metadata .*bare\.json beside"):
        read_metadata(tmp_path / "bare.zip")


