"""The learned agents: spec and features, the batched training env, training through
stable-baselines3, the numpy actor of SAC, TD3 and PPO, the policy that replays training under
the judge, model registration, and the shipped SAC model.

The tests that need stable-baselines3 and torch (the ``rl`` extra) are skipped when it is
missing; the spec, features and env tests, the import tests and the shipped model's run (numpy
actor) run without it. Models are tiny and untrained: what is tested is the chain around them.
"""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

import agents
from agents.learned.actor import NumpyActor, actor_path
from agents.learned.features import Features
from agents.learned.policy import DEFAULT_MODEL_PATH, LearnedPolicy, register_models
from agents.learned.spec import (FEATURE_CLIP, FEATURE_SCALES, INTEGRAL_LIMIT, AgentSpec,
                                 read_metadata, write_metadata)
from evaluate.running import episode
from puma_env import scenarios
from puma_env.env import PumaFaultyEnv
from puma_env.faults import BiasFault, LossOfEffectiveness
from puma_env.payload import PayloadSchedule
from puma_env.scenario import PlantLimits

RL_MISSING = "the rl extra is not installed (pip install -e '.[rl]')"


def short(duration):
    """The paper's scenario cut to ``duration`` s (>= 0.03), with its faults, a payload drop
    and the disturbance inside it."""
    return scenarios.paper().replace(
        name=f"short-{duration}", duration=duration,
        payload=PayloadSchedule((0.0, 0.02), (10.0, 2.0)),
        faults=(BiasFault(1, 0.01, None, 150.0), LossOfEffectiveness(2, 0.015, 0.025, 0.5),
                BiasFault(3, 0.02, None, 230.0)))


#: Episodes of 3, 4.5, 5 and 7 decisions of 10 ms: arms end at different agent steps, one in
#: the middle of a hold.
SCENARIOS = [short(0.03), short(0.045), short(0.05), short(0.07)]
RESIDUAL = AgentSpec("sac", "pid_smc", "tuned", control_dt=0.01, action_limit=None)
DIRECT = AgentSpec("ppo", None, None, control_dt=0.01, action_limit=None)


def old_spec(control_dt=0.01, base="ctc"):
    """A spec as the shipped model's metadata gives it (no algo, history or previous action)."""
    return AgentSpec.from_dict({"control_dt": control_dt, "base": base,
                                "action_limit": [200.0, 200.0, 200.0],
                                "feature_scales": dict(FEATURE_SCALES), "feature_clip": 10.0,
                                "integral_limit": 0.5})


@pytest.fixture(scope="module")
def rl():
    """stable_baselines3, or skip: the tests that train or load a model need the rl extra.

    Torch on one thread meanwhile: with its default threads the tiny updates of these tests
    took 20 times longer on two shared cores."""
    torch = pytest.importorskip("torch", reason=f"torch missing: {RL_MISSING}")
    sb3 = pytest.importorskip("stable_baselines3", reason=f"stable_baselines3 missing: "
                                                          f"{RL_MISSING}")
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield sb3
    torch.set_num_threads(threads)


# --- import -----------------------------------------------------------------------------------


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
            "    return sorted({'stable_baselines3', 'torch', 'puma_env.sb3'} & set(sys.modules))\n"
            "assert 'agents.learned.policy' in sys.modules and not loaded(), loaded()\n"
            "policy = agents.registry.make('sac')\n"
            "for _ in range(20): policy.act([0.01] * 15)\n"
            "assert policy.backend == 'numpy' and not loaded(), loaded()")
    subprocess.run([sys.executable, "-c", code], check=True)


# --- spec and features ------------------------------------------------------------------------


def test_features_of_the_old_spec_scale_clip_and_integrate_with_the_control_period():
    """The shipped model's 15 features, as they always were."""
    features = Features(old_spec(control_dt=0.01))
    obs = np.zeros((1, 15))
    obs[0, 6:9] = [0.01, -0.02, 1.0]  # reference angles; q = 0: errors of 0.01, -0.02, 1 rad
    first = features(obs)[0]
    assert first.dtype == np.float32 and first.shape == (15,) == features.space().shape
    np.testing.assert_allclose(first[0:3], [0.2, -0.4, 10.0], rtol=1e-6)  # e / 0.05, clipped
    np.testing.assert_allclose(first[6:9], [0.002, -0.004, 0.2], rtol=1e-5)  # 0.01 e / 0.05
    for _ in range(100):
        last = features(obs)[0]
    assert last[8] == pytest.approx(INTEGRAL_LIMIT / FEATURE_SCALES["error_integral"])
    features.reset()
    np.testing.assert_array_equal(features(obs)[0], first)


def test_features_hold_the_previous_action_and_the_past_errors_newest_first():
    spec = AgentSpec("sac", None, None, control_dt=0.01, action_limit=None, history=2)
    features = Features(spec, num_arms=2)
    assert features.size == 15 + 3 + 6 == features.space().shape[0]
    obs = np.zeros((2, 15))
    errors = []
    for step in range(3):
        obs[:, 6] = 0.001 * (step + 1)  # e_1 grows each decision
        errors.append(0.001 * (step + 1) / FEATURE_SCALES["error"])
        out = features(obs)
        features.record_action(None, [[0.5, -2.0, 0.0], [0.1, 0.2, 0.3]])
    np.testing.assert_allclose(out[:, 0], errors[2], rtol=1e-6)
    np.testing.assert_allclose(out[0, 15:18], [0.5, -1.0, 0.0])  # clipped to [-1, 1]
    np.testing.assert_allclose(out[:, 18], errors[1], rtol=1e-6)  # one decision back
    np.testing.assert_allclose(out[:, 21], errors[0], rtol=1e-6)  # two back
    features.restart(np.array([True, False]))
    again = features(obs)
    assert np.all(again[0, 15:] == 0.0) and again[1, 18] == pytest.approx(errors[2], rel=1e-6)
    only = features(obs, np.array([1]))  # one arm's features; the other's memory is untouched
    assert only.shape == (1, 24) and features(obs)[0, 18] == again[0, 0]


def test_spec_checks_its_fields_and_round_trips_through_a_dict():
    assert RESIDUAL.steps_per_decision(1e-3) == 10
    with pytest.raises(ValueError, match="not a multiple"):
        AgentSpec("sac", None, None, 0.0105, None).steps_per_decision(1e-3)
    for bad, match in [({"algo": "a2c"}, "algo"), ({"base": "lqr"}, "base"),
                       ({"base": "sac"}, "base"), ({"base": None, "base_gains": "tuned"},
                                                   "base_gains"),
                       ({"history": -1}, "history"), ({"action_limit": -1.0}, "action_limit"),
                       ({"feature_scales": {"error": 1.0}}, "feature_scales")]:
        with pytest.raises(ValueError, match=match):
            AgentSpec(**{**RESIDUAL.__dict__, **bad})
    for spec in (RESIDUAL, DIRECT, AgentSpec("td3", "ctc", None, 0.02, 100.0, history=0)):
        assert AgentSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    with pytest.raises(ValueError, match="unknown agent spec keys"):
        AgentSpec.from_dict({**RESIDUAL.to_dict(), "gamma": 0.9})


def test_the_shipped_models_metadata_reads_as_sac_on_ctc_with_its_own_features():
    spec = AgentSpec.from_model(DEFAULT_MODEL_PATH)
    assert spec == old_spec()
    assert (spec.algo, spec.base, spec.base_gains, spec.history, spec.previous_action) == (
        "sac", "ctc", None, 0, False)
    assert Features(spec).size == 15


def test_the_action_bound_defaults_to_the_torque_limit_or_its_residual_fraction():
    limits = PlantLimits(torque_limit=(400.0, 300.0, 200.0))
    np.testing.assert_array_equal(DIRECT.action_bound(limits), [400.0, 300.0, 200.0])
    np.testing.assert_array_equal(RESIDUAL.action_bound(limits), [200.0, 150.0, 100.0])
    np.testing.assert_array_equal(old_spec().action_bound(limits), [200.0, 200.0, 200.0])
    assert DIRECT.make_base(limits) is None
    base = RESIDUAL.make_base(limits, num_arms=3)
    assert base.num_arms == 3 and base.limits == limits
    assert base.gains == agents.registry.make("pid_smc", gains="tuned").gains
    unscale = RESIDUAL.unscale_action(limits)
    np.testing.assert_allclose(unscale([[1.0, -1.0, 0.5], [7.0, -7.0, 0.0]]),
                               [[200.0, -150.0, 50.0], [200.0, -150.0, 0.0]])


# --- the policy -----------------------------------------------------------------------------


def test_the_policy_has_the_sb3_predict_and_serves_a_batch():
    policy = agents.registry.make("sac")
    obs = PumaFaultyEnv(scenarios.nominal()).reset(seed=0)[0]
    action, state = policy.predict(obs[None, :], episode_start=np.array([True]))
    assert action.shape == (1, 3) and state is None
    np.testing.assert_array_equal(action[0], policy.predict(obs, episode_start=True)[0])
    with pytest.raises(ValueError, match="without an episode start on every env"):
        policy.predict(np.zeros((2, 15)))
    batch = np.stack([obs, obs])  # two envs, both starting: the policy now serves two arms
    actions, _ = policy.predict(batch, episode_start=np.array([True, True]))
    assert policy.num_arms == 2
    np.testing.assert_array_equal(actions, np.stack([action[0], action[0]]))
    assert policy.config()["spec"]["algo"] == "sac"


def test_a_missing_model_is_named_not_its_metadata(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"no learned model .*nowhere\.zip \(nor its "
                                                r"exported actor nowhere\.actor\.npz\)"):
        LearnedPolicy(model_path=tmp_path / "nowhere.zip")
    (tmp_path / "bare.zip").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match=r"no metadata .*bare\.json beside"):
        LearnedPolicy(model_path=tmp_path / "bare.zip")
    with pytest.raises(FileNotFoundError, match=r"no metadata .*bare\.json beside"):
        read_metadata(tmp_path / "bare.zip")


def test_a_spec_that_does_not_fit_the_actor_is_refused(tmp_path):
    shutil.copyfile(actor_path(DEFAULT_MODEL_PATH), tmp_path / "model.actor.npz")
    write_metadata(tmp_path / "model.zip", AgentSpec("sac", "ctc", None, 0.01, 200.0))
    with pytest.raises(ValueError, match="takes 15 features, its spec gives 24"):
        LearnedPolicy(model_path=tmp_path / "model.zip")


def test_models_whose_metadata_asks_for_it_are_registered(tmp_path, monkeypatch):
    monkeypatch.setattr(agents.registry, "_REGISTRY", dict(agents.registry._REGISTRY))
    shutil.copyfile(actor_path(DEFAULT_MODEL_PATH), tmp_path / "b.actor.npz")
    write_metadata(tmp_path / "b.zip", old_spec(),
                   register_as={"name": "sac-copy", "label": "SAC copy", "color": "tab:pink"})
    write_metadata(tmp_path / "a.zip", old_spec())  # no register_as: not registered
    assert register_models(tmp_path) == ["sac-copy"]
    assert agents.registry.presentation("sac-copy") == ("SAC copy", "tab:pink", "learned")
    policy = agents.registry.make("sac-copy", num_arms=2)
    assert isinstance(policy, LearnedPolicy) and policy.model_path == tmp_path / "b.zip"
    assert policy.config()["name"] == "sac-copy"
    obs = np.zeros((2, 15))
    np.testing.assert_array_equal(policy.act(obs), agents.registry.make("sac", num_arms=2).act(obs))
    with pytest.raises(ValueError, match="registered twice"):
        register_models(tmp_path)
    (tmp_path / "bad").mkdir()
    write_metadata(tmp_path / "bad" / "c.zip", old_spec(), register_as="no-dict")
    with pytest.raises(ValueError, match="register_as must be"):
        register_models(tmp_path / "bad")


# --- the shipped model ------------------------------------------------------------------------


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
                                                size=(1000, actor.input_size)).astype(np.float32)
    expected = model.predict(features, deterministic=True)[0]
    batch = actor.predict(features)[0]
    assert batch.dtype == np.float32 and batch.shape == (1000, 3)
    np.testing.assert_allclose(batch, expected, rtol=0, atol=1e-5)
    one_by_one = np.array([actor.predict(f)[0] for f in features[:100]])
    np.testing.assert_allclose(one_by_one, expected[:100], rtol=0, atol=1e-5)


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
