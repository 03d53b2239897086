"""The SAC baseline: wrappers, smoke training, resume, save/load, harness scoring, shipped model,
and the numpy actor against the torch one.

The tests that need stable-baselines3 and torch (the ``rl`` extra) are skipped when it is
missing; the wrapper tests, the import tests and the shipped model's run (numpy actor) run
without it.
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
from agents.sac import train
from agents.sac.actor import NumpyActor, actor_path, export_actor
from agents.sac.config import (FEATURE_CLIP, FEATURE_SCALES, FEATURE_SIZE, INTEGRAL_LIMIT,
                               AgentSpec, Features, get_config, resolve_spec)
from agents.sac.plots import plot_learning_curve
from agents.sac.policy import DEFAULT_MODEL_PATH, read_metadata
from agents.sac.wrappers import ActionRepeat, ScenarioMix, make_agent_env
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


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory):
    """A JSON file of the nominal scenario cut to SHORT seconds, usable as a scenario name."""
    path = tmp_path_factory.mktemp("scenario") / "short.json"
    scenarios.nominal().replace(duration=SHORT).to_json(path)
    return str(path)


def smoke_config(scenario):
    config = get_config("residual")
    config["env"]["scenarios"] = {scenario: 1.0}
    config["eval_scenarios"] = [scenario]
    config["validation"]["count"] = 1
    config["sac"].update(learning_starts=200, batch_size=64, buffer_size=5_000,
                         policy_kwargs={"net_arch": [32, 32]})
    return config


@pytest.fixture(scope="module")
def trained(rl, short_scenario, tmp_path_factory):
    """A smoke training run of 2000 decisions (20 000 simulation steps): (run dir, model)."""
    out = tmp_path_factory.mktemp("sac_run")
    model = train.train(smoke_config(short_scenario), out, timesteps=2_000, seed=0,
                      eval_freq=1_000, checkpoint_freq=1_000, progress=False)
    return out, model


def spec(control_dt=0.01, base="ctc"):
    return AgentSpec(control_dt=control_dt, base=base, action_limit=(200.0, 200.0, 200.0),
                     feature_scales=dict(FEATURE_SCALES))


def test_import_needs_neither_stable_baselines3_nor_torch():
    code = ("import sys; sys.modules['stable_baselines3'] = None; sys.modules['torch'] = None\n"
            "import agents, agents.sac, agents.registry\n"
            "assert 'sac' in agents.registry.available()\n"
            "policy = agents.registry.make('sac')  # the shipped model's exported actor\n"
            "assert policy.backend == 'numpy' and policy.act([0.0] * 15).shape == (3,)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_import_agents_and_the_shipped_model_load_the_policy_only():
    """``import agents`` loads agents.sac.policy, never the training code, the wrappers,
    stable-baselines3 or torch; running the shipped model's exported actor loads none of them
    either."""
    code = ("import sys, agents\n"
            "def loaded():\n"
            "    return sorted({'stable_baselines3', 'torch', 'agents.sac.train',\n"
            "                   'agents.sac.wrappers', 'agents.sac.plots'} & set(sys.modules))\n"
            "assert 'agents.sac.policy' in sys.modules and not loaded(), loaded()\n"
            "policy = agents.registry.make('sac')\n"
            "for _ in range(20): policy.act([0.01] * 15)\n"
            "assert policy.backend == 'numpy' and not loaded(), loaded()")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_action_repeat_holds_the_action_sums_rewards_and_stops_at_the_end():
    scenario = scenarios.nominal().replace(duration=0.015)
    torque = np.array([30.0, -20.0, 10.0])
    reference = PumaFaultyEnv(scenario)
    reference.reset(seed=0)
    rewards = [reference.step(torque)[1] for _ in range(15)]
    env = ActionRepeat(PumaFaultyEnv(scenario), 10)
    env.reset(seed=0)
    _, first, terminated, truncated, _ = env.step(torque)
    assert first == pytest.approx(sum(rewards[:10]), rel=1e-12)
    assert not (terminated or truncated)
    _, second, terminated, truncated, info = env.step(torque)
    assert second == pytest.approx(sum(rewards[10:]), rel=1e-12)
    assert truncated and info["time"] == pytest.approx(0.015)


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


def test_scenario_mix_draws_by_weight():
    mix = ScenarioMix({"nominal": 1.0, "paper": 3.0})
    rng = np.random.default_rng(0)
    names = [mix(rng).name for _ in range(400)]
    assert 0.65 < names.count("paper") / 400 < 0.85
    with pytest.raises(ValueError):
        ScenarioMix({"nominal": -1.0})


def test_agent_env_spaces(rl, short_scenario):
    env = make_agent_env(spec(), {short_scenario: 1.0})
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert env.observation_space.shape == (15,) and env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


@pytest.mark.slow  # the training fixture
def test_training_smoke_run_writes_model_metadata_evaluations_and_figure(trained):
    out, model = trained
    for name in ("sac_puma.zip", "sac_puma.json", "final_model.zip", "best_model.zip",
                 "sac_puma.actor.npz", "final_model.actor.npz", "best_model.actor.npz",
                 "validation/scenario_0.json", "validation/evaluations.npz",
                 "scored/short/evaluations.npz", "train.monitor.csv", "learning_curve.png",
                 "checkpoints/sac_1000_steps.zip",
                 "checkpoints/sac_replay_buffer_1000_steps.pkl"):
        assert (out / name).is_file(), name
    metadata = json.loads((out / "sac_puma.json").read_text())
    assert metadata["timesteps"] == model.num_timesteps == 2_000
    assert metadata["selected_timesteps"] in (1_000, 2_000)
    assert metadata["simulation_steps"] == 20_000
    assert metadata["spec"]["base"] == "ctc" and metadata["seed"] == 0
    assert np.load(out / "validation" / "evaluations.npz")["results"].shape == (2, 1)
    assert (out / "sac_puma.zip").read_bytes() == (out / "best_model.zip").read_bytes()
    assert ((out / "sac_puma.actor.npz").read_bytes()
            == (out / "best_model.actor.npz").read_bytes())


@pytest.mark.slow  # the training fixture
def test_resume_continues_from_a_checkpoint_and_its_replay_buffer(trained, short_scenario,
                                                                   tmp_path):
    out, _ = trained
    model = train.train(smoke_config(short_scenario), tmp_path, timesteps=1_300, seed=0,
                      resume=out / "checkpoints" / "sac_1000_steps.zip", eval_freq=10**9,
                      checkpoint_freq=10**9, progress=False)
    assert model.num_timesteps == 1_300
    # The checkpoint's buffer (saved just before its 1000th transition) plus 300 new ones.
    assert model.replay_buffer.size() == 999 + 300


@pytest.mark.slow  # the training fixture
def test_save_load_round_trip_reproduces_the_actions(rl, trained, tmp_path):
    """The zip reloaded: the same actions bit for bit; its exported actor: to float32 rounding."""
    out, model = trained
    loaded = rl.SAC.load(out / "final_model.zip", device="cpu")
    obs = np.random.default_rng(1).uniform(-3.0, 3.0, size=(64, 15)).astype(np.float32)
    expected = model.predict(obs, deterministic=True)[0]
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], expected)
    exported = NumpyActor(out / "final_model.actor.npz")
    np.testing.assert_allclose(exported.predict(obs)[0], expected, rtol=0, atol=1e-5)
    # puma-train-sac --export-actor writes the same file from the zip alone
    shutil.copyfile(out / "final_model.zip", tmp_path / "copy.zip")
    train.main(["--export-actor", str(tmp_path / "copy.zip")])
    with np.load(out / "final_model.actor.npz") as a, np.load(tmp_path / "copy.actor.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.slow  # the training fixture
def test_a_stale_or_missing_export_falls_back_to_torch_or_raises(rl, trained, tmp_path):
    out, _ = trained
    for suffix in (".zip", ".json"):
        shutil.copyfile(out / f"sac_puma{suffix}", tmp_path / f"model{suffix}")
    model_path = tmp_path / "model.zip"
    with pytest.raises(FileNotFoundError, match="export-actor"):
        agents.registry.make("sac", model_path=model_path, backend="numpy")
    assert agents.registry.make("sac", model_path=model_path).backend == "torch"
    with np.load(out / "sac_puma.actor.npz") as data:  # an export of some other zip
        arrays = {key: data[key] for key in data.files}
    arrays["source_sha256"] = np.array("0" * 64)
    np.savez(actor_path(model_path), **arrays)
    with pytest.warns(UserWarning, match="re-export"):
        assert agents.registry.make("sac", model_path=model_path).backend == "torch"
    with pytest.raises(ValueError, match="SHA-256"):
        agents.registry.make("sac", model_path=model_path, backend="numpy")
    export_actor(model_path)
    assert agents.registry.make("sac", model_path=model_path).backend == "numpy"


@pytest.mark.slow  # the training fixture
@pytest.mark.parametrize("backend", ["torch", "numpy"])
def test_policy_replays_exactly_what_training_saw(rl, trained, backend):
    """SACPolicy on the raw env gives the run of the model in its training stack: bit for bit
    with the torch actor, to float32 rounding with the numpy one."""
    out, _ = trained
    metadata = json.loads((out / "sac_puma.json").read_text())
    agent_spec = AgentSpec.from_dict(metadata["spec"])
    paper = scenarios.paper()
    scenario = paper.replace(duration=2.5, faults=paper.faults[:2])  # the two faults at 2 s
    model = rl.SAC.load(out / "sac_puma.zip", device="cpu")
    stack = make_agent_env(agent_spec, {"nominal": 1.0})
    obs, _ = stack.reset(seed=0, options={"scenario": scenario})
    wrapped_q = []
    done = False
    while not done:
        obs, _, terminated, truncated, info = stack.step(model.predict(obs, deterministic=True)[0])
        wrapped_q.append(info["q"])
        done = terminated or truncated

    policy = agents.registry.make("sac", model_path=out / "sac_puma.zip", backend=backend)
    assert policy.backend == backend
    env = PumaFaultyEnv(scenario)
    for _ in range(2):  # a second episode checks that reset() restores the policy's state
        policy.reset()
        obs, _ = env.reset(seed=0)
        raw_q, done = [], False
        while not done:
            obs, _, terminated, truncated, info = env.step(policy.act(obs))
            raw_q.append(info["q"])
            done = terminated or truncated
        replayed = np.array(raw_q[policy.k - 1::policy.k])
        if backend == "torch":
            np.testing.assert_array_equal(replayed, np.array(wrapped_q))
        else:
            np.testing.assert_allclose(replayed, np.array(wrapped_q), rtol=0, atol=1e-7)


@pytest.mark.slow  # the training fixture
def test_policy_predict_has_the_sb3_signature(rl, trained):
    out, _ = trained
    policy = agents.registry.make("sac", model_path=out / "sac_puma.zip")
    obs = PumaFaultyEnv(scenarios.nominal()).reset(seed=0)[0]
    action, state = policy.predict(obs[None, :], episode_start=np.array([True]))
    assert action.shape == (1, 3) and state is None
    np.testing.assert_array_equal(action[0], policy.predict(obs, episode_start=True)[0])
    with pytest.raises(ValueError, match="without an episode start on every env"):
        policy.predict(np.zeros((2, 15)))
    batch = np.stack([obs, obs])  # two envs, both starting: the policy now serves two arms
    actions, _ = policy.predict(batch, episode_start=np.array([True, True]))
    assert policy.num_arms == 2
    np.testing.assert_allclose(actions, np.stack([action[0], action[0]]), rtol=0, atol=1e-6)


@pytest.mark.slow  # the training fixture
def test_scoring_through_the_harness(rl, trained):
    out, _ = trained
    policy = agents.registry.make("sac", model_path=out / "sac_puma.zip")
    env = PumaFaultyEnv(scenarios.paper().truncated(2.5))
    trajectory = episode.run_episode(env, policy, seed=0)
    assert trajectory.status == "ok" and trajectory.controller == "sac"
    metrics = episode.episode_metrics(trajectory)
    assert np.all(np.isfinite(metrics.iae))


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


@pytest.mark.parametrize("args", [[], ["--export-actor", "model.zip"]])
def test_train_sac_without_the_rl_extra_says_which_extra_to_install(monkeypatch, capsys, args):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if not installed
    with pytest.raises(SystemExit) as exc:
        train.main(args)
    error = capsys.readouterr().err
    assert exc.value.code == 2
    assert "need stable_baselines3, from the rl extra: pip install 'puma-faulty[rl]'" in error
    assert "Traceback" not in error


@pytest.mark.parametrize("episodes", [0, 2])
def test_learning_curve_of_a_tiny_run_warns_of_nothing(tmp_path, episodes):
    """A budget too small for one training episode leaves the Monitor file a bare header."""
    (tmp_path / "sac_puma.json").write_text(json.dumps({
        "base_returns": None, "eval_scenarios": [], "selected_timesteps": None, "seed": 0,
        "spec": {"base": "ctc", "control_dt": 0.01}, "sim_dt": 0.001}))
    rows = [f"{-10.0 * (i + 1)},{100 * (i + 1)},{0.5 * i}" for i in range(episodes)]
    (tmp_path / "train.monitor.csv").write_text(
        "\n".join(['#{"t_start": 0.0, "env_id": null}', "r,l,t", *rows]) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_learning_curve(tmp_path, tmp_path / "curve.png")
    assert (tmp_path / "curve.png").stat().st_size > 0
