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
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorWrapper

import agents
import puma_env
from agents.learned.actor import NumpyActor, actor_path, algorithm_class, export_actor
from agents.learned.features import Features
from agents.learned.policy import DEFAULT_MODEL_PATH, LearnedPolicy, register_models
from agents.learned.spec import (ALGORITHMS, FEATURE_CLIP, FEATURE_SCALES, INTEGRAL_LIMIT,
                                 TD3_ACTION_NOISE_STD, AgentSpec, default_hyperparams,
                                 read_metadata, write_metadata)
from agents.learned.vec_env import AgentVecEnv, make_training_env
from evaluate.running import episode, lockstep
from puma_env import PumaFaultyEnv, PumaFaultyVectorEnv
from puma_env.episodes.scenario import PlantLimits
from puma_env.plant.faults import BiasFault, LossOfEffectiveness
from puma_env.plant.payload import PayloadSchedule

ROOT = Path(__file__).resolve().parent.parent

RL_MISSING = "the rl extra is not installed (pip install -e '.[rl]')"


def short(duration):
    """The paper's scenario cut to ``duration`` s (>= 0.03), with its faults, a payload drop
    and the disturbance inside it."""
    return puma_env.paper().replace(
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


def tiny_kwargs(algo):
    """Small networks and buffers of the defaults of ``algo``, for tests."""
    kwargs = default_hyperparams(algo)
    if algo == "ppo":  # PyTorch's own init, not SB3's 0.01 gain: actions far from zero
        kwargs.update(n_steps=32, batch_size=32, n_epochs=2)
        kwargs["policy_kwargs"].update(net_arch={"pi": [16, 16], "vf": [16, 16]},
                                       ortho_init=False)
    else:
        kwargs.update(learning_starts=50, batch_size=32, buffer_size=2_000)
        kwargs["policy_kwargs"]["net_arch"] = [16, 16]
    return kwargs


@pytest.fixture(scope="module")
def tiny_model(rl, tmp_path_factory):
    """``make(spec) -> model path``: an untrained model of the spec, saved with its exported
    actor and its metadata (one per spec in this module)."""
    made = {}

    def make(spec):
        key = json.dumps(spec.to_dict(), sort_keys=True)
        if key not in made:
            envs = make_training_env(spec, n_envs=1, scenario=SCENARIOS[0])
            model = algorithm_class(spec.algo)(env=envs, seed=0, device="cpu",
                                               **tiny_kwargs(spec.algo))
            path = tmp_path_factory.mktemp(spec.algo) / "model.zip"
            model.save(path)
            export_actor(path, model)
            write_metadata(path, spec, note="untrained, for tests")
            made[key] = path
        return made[key]

    return make


# --- import -----------------------------------------------------------------------------------


def test_import_needs_neither_stable_baselines3_nor_torch():
    code = ("import sys; sys.modules['stable_baselines3'] = None; sys.modules['torch'] = None\n"
            "import agents, agents.learned, agents.registry\n"
            "assert 'sac' in agents.registry.available()\n"
            "policy = agents.make('sac')  # the shipped model's exported actor\n"
            "assert policy.backend == 'numpy' and policy.act([0.0] * 15).shape == (3,)")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_import_agents_and_the_shipped_model_load_the_policy_only():
    """``import agents`` loads agents.learned.policy, never the training env,
    stable-baselines3 or torch; running the shipped model's exported actor loads none of them
    either."""
    code = ("import sys, agents\n"
            "def loaded():\n"
            "    return sorted({'stable_baselines3', 'torch', 'agents.learned.vec_env',\n"
            "                   'puma_env.envs.sb3'} & set(sys.modules))\n"
            "assert 'agents.learned.policy' in sys.modules and not loaded(), loaded()\n"
            "policy = agents.make('sac')\n"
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
    assert base.gains == agents.make("pid_smc", gains="tuned").gains
    unscale = RESIDUAL.unscale_action(limits)
    np.testing.assert_allclose(unscale([[1.0, -1.0, 0.5], [7.0, -7.0, 0.0]]),
                               [[200.0, -150.0, 50.0], [200.0, -150.0, 0.0]])


def test_default_hyperparams_are_keyword_arguments_of_each_algorithm(rl):
    envs = make_training_env(RESIDUAL, n_envs=2, scenario=SCENARIOS[0])
    for algo in ALGORITHMS:
        model = algorithm_class(algo)(env=envs, device="cpu", **default_hyperparams(algo))
        assert model.gamma == default_hyperparams(algo)["gamma"]
    assert 0.0 < TD3_ACTION_NOISE_STD < 1.0
    hyper = default_hyperparams("sac")
    hyper["policy_kwargs"]["net_arch"].append(1)
    assert default_hyperparams("sac")["policy_kwargs"]["net_arch"] == [128, 128]


# --- the training env -------------------------------------------------------------------------


def agent_env(spec, scenario, **kwargs):
    native = PumaFaultyVectorEnv(len(scenario), scenario=scenario,
                                 autoreset_mode=AutoresetMode.DISABLED)
    return AgentVecEnv(native, spec, **kwargs)


def test_a_step_holds_the_action_sums_the_rewards_and_freezes_the_ended_arms():
    """Direct torque: the native env stepped by hand with the unscaled action k times is the
    agent env's step; an arm whose episode ends in the middle of the hold stays there."""
    spec = AgentSpec("sac", None, None, control_dt=0.01, action_limit=100.0, history=1)
    pair = [short(0.045), short(0.05)]
    envs = agent_env(spec, pair)
    reference = PumaFaultyVectorEnv(2, scenario=pair, autoreset_mode=AutoresetMode.DISABLED)
    assert envs.single_action_space == gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    assert envs.observation_space.shape == (2, 21) and envs.k == 10
    features, _ = envs.reset(seed=3)
    reference.reset(seed=3)
    assert envs.single_observation_space.contains(features[0])
    action = np.array([[0.3, -0.2, 0.1], [-0.5, 0.4, 0.0]], dtype=np.float32)
    torque = spec.unscale_action(pair[0].limits)(action).astype(np.float64)
    np.testing.assert_allclose(torque, 100.0 * action, rtol=1e-6)
    returns = np.zeros(2)
    for decision in range(5):
        features, reward, terminated, truncated, info = envs.step(action)
        total = np.zeros(2)
        for _ in range(10):
            _, r, _, _, expected = reference.step(torque)
            total += r
        returns += total
        np.testing.assert_array_equal(info["env_reward"], total)
        np.testing.assert_array_equal(info["env_return"], returns)
        np.testing.assert_array_equal(reward, np.maximum(0.01 * total, -10.0))
        np.testing.assert_array_equal(info["q"], expected["q"])
        assert list(truncated) == [decision >= 4, decision >= 4]
    assert info["time"][0] == pytest.approx(0.045) and info["time"][1] == pytest.approx(0.05)
    assert not terminated.any()


def test_the_learner_reward_is_clipped_and_divergence_costs_the_penalty():
    envs = agent_env(DIRECT, [puma_env.nominal()], reward_scale=1.0, reward_clip=0.5,
                     divergence_penalty=7.0)
    envs.reset(seed=0)
    terminated = np.zeros(1, dtype=bool)
    while not terminated.any():  # full torque on every joint: the arm leaves its bounds
        _, reward, terminated, _, info = envs.step(np.ones((1, 3), np.float32))
    assert info["diverged"][0] and reward[0] == pytest.approx(-0.5 - 7.0)
    with pytest.raises(ValueError, match="positive"):
        agent_env(DIRECT, [puma_env.nominal()], reward_clip=0.0)


def test_reset_mask_restarts_the_base_and_features_of_those_arms_only():
    """Arms are independent: in a batch where arm 0 restarts mid-episode, each arm runs as it
    would alone (its base's integrals, its features' memory), bit for bit."""
    spec = AgentSpec("sac", "pid_smc", "tuned", control_dt=0.01, action_limit=None, history=2)
    pair = [short(0.07), short(0.07)]
    batch = agent_env(spec, pair)
    alone = [agent_env(spec, [s]) for s in pair]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (6, 2, 3)).astype(np.float32)
    features, _ = batch.reset(seed=[0, 1])
    firsts = [env.reset(seed=i)[0] for i, env in enumerate(alone)]
    np.testing.assert_array_equal(features, np.concatenate(firsts))
    for step in range(6):
        if step == 3:
            before = features.copy()
            features, _ = batch.reset(options={"reset_mask": np.array([True, False])})
            alone[0] = agent_env(spec, [pair[0]])
            first = alone[0].reset(seed=0)[0]
            np.testing.assert_array_equal(features[0], first[0])
            np.testing.assert_array_equal(features[1], before[1])
        features, reward, *_ = batch.step(actions[step])
        for i, env in enumerate(alone):
            each, each_reward, *_ = env.step(actions[step, i:i + 1])
            np.testing.assert_array_equal(features[i], each[0])
            assert reward[i] == each_reward[0]


def test_the_agent_env_refuses_other_autoreset_modes_and_a_step_before_reset():
    with pytest.raises(ValueError, match="Disabled"):
        AgentVecEnv(PumaFaultyVectorEnv(1), RESIDUAL)
    with pytest.raises(TypeError, match="PumaFaultyVectorEnv"):
        AgentVecEnv(gym.make_vec("PumaFaulty-v0", num_envs=1, vectorization_mode="sync",
                                 vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED}),
                    RESIDUAL)
    envs = agent_env(RESIDUAL, [SCENARIOS[0]])
    with pytest.raises(gym.error.ResetNeeded):
        envs.step(np.zeros((1, 3), np.float32))
    with pytest.raises(ValueError, match="one dt and torque limit"):
        agent_env(RESIDUAL, [SCENARIOS[0], SCENARIOS[1].replace(dt=5e-3)]).reset()


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_each_algorithm_trains_on_the_batched_env_through_sb3(rl, algo):
    """A few hundred decisions of SAC, PPO and TD3 on 4 arms whose episodes end at different
    steps; the buffer holds the true last features of every ended episode."""
    from stable_baselines3.common.noise import NormalActionNoise

    from puma_env.envs.sb3 import Sb3VecEnv

    spec = AgentSpec(algo, "pid_smc", "tuned", control_dt=0.01, action_limit=None)
    envs = make_training_env(spec, n_envs=4, scenario=SCENARIOS, seed=0)
    assert isinstance(envs, Sb3VecEnv) and envs.observation_space.shape == (24,)
    kwargs = tiny_kwargs(algo)
    if algo == "td3":
        kwargs["action_noise"] = NormalActionNoise(np.zeros(3), TD3_ACTION_NOISE_STD * np.ones(3))
    model = algorithm_class(algo)(env=envs, seed=0, device="cpu", **kwargs)
    model.learn(total_timesteps=256)
    assert model.num_timesteps == 256
    if algo != "ppo":
        buffer = model.replay_buffer
        assert buffer.dones[:buffer.size()].astype(bool).any(axis=0).all()  # every arm ended
        assert np.isfinite(buffer.next_observations[:buffer.size()]).all()


# --- the numpy actor --------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ALGORITHMS)
def test_the_numpy_actor_is_sb3s_deterministic_action(rl, tiny_model, algo, tmp_path):
    spec = AgentSpec(algo, "ctc", None, control_dt=0.01, action_limit=None)
    path = tiny_model(spec)
    model = algorithm_class(algo).load(path, device="cpu")
    actor = NumpyActor(actor_path(path))
    assert actor.input_size == Features(spec).size and actor.squash == (algo != "ppo")
    features = np.random.default_rng(2).uniform(-FEATURE_CLIP, FEATURE_CLIP, size=(
        500, actor.input_size)).astype(np.float32)
    expected = model.predict(features, deterministic=True)[0]
    actions = actor.predict(features)[0]
    assert actions.dtype == np.float32 and np.abs(expected).max() > 0.1
    np.testing.assert_allclose(actions, expected, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(actor.predict(features[7])[0], actions[7])  # batch-free
    with pytest.raises(ValueError, match="deterministic"):
        actor.predict(features[0], deterministic=False)
    # exported from the zip alone (the algorithm from the metadata): the same file
    for suffix in (".zip", ".json"):
        shutil.copyfile(path.with_suffix(suffix), tmp_path / f"copy{suffix}")
    export_actor(tmp_path / "copy.zip")
    with np.load(actor_path(path)) as a, np.load(tmp_path / "copy.actor.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for key in a.files:
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize("squash", [False, True])
def test_a_gsde_ppo_actor_exports_its_mean_and_a_squashed_one_is_refused(rl, squash, tmp_path):
    """gSDE (the zoo's PPO setting for robot arms) explores with state-dependent noise; its
    deterministic action is the Gaussian mean, which the export evaluates (here with ReLU)."""
    spec = AgentSpec("ppo", "ctc", None, control_dt=0.01, action_limit=None)
    envs = make_training_env(spec, n_envs=1, scenario=SCENARIOS[0])
    kwargs = tiny_kwargs("ppo")
    kwargs["policy_kwargs"].update(activation_fn=rl.common.torch_layers.nn.ReLU,
                                   squash_output=squash, log_std_init=-2.0)
    model = algorithm_class("ppo")(env=envs, seed=0, device="cpu", use_sde=True, **kwargs)
    path = tmp_path / "model.zip"
    model.save(path)
    if squash:
        with pytest.raises(ValueError, match="squash_output"):
            export_actor(path, model)
        return
    actor = NumpyActor(export_actor(path, model))
    features = np.random.default_rng(3).uniform(-FEATURE_CLIP, FEATURE_CLIP, size=(
        300, actor.input_size)).astype(np.float32)
    expected = model.predict(features, deterministic=True)[0]
    assert np.abs(expected).max() > 0.1 and not actor.squash
    np.testing.assert_allclose(actor.predict(features)[0], expected, rtol=0, atol=1e-6)


def test_a_stale_or_missing_export_falls_back_to_torch_or_raises(rl, tiny_model, tmp_path):
    path = tiny_model(RESIDUAL)
    for suffix in (".zip", ".json"):
        shutil.copyfile(path.with_suffix(suffix), tmp_path / f"model{suffix}")
    model_path = tmp_path / "model.zip"
    with pytest.raises(FileNotFoundError, match="export_actor"):
        agents.make("sac", model_path=model_path, backend="numpy")
    assert agents.make("sac", model_path=model_path).backend == "torch"
    with np.load(actor_path(path)) as data:  # an export of some other zip
        arrays = {key: data[key] for key in data.files}
    arrays["source_sha256"] = np.array("0" * 64)
    np.savez(actor_path(model_path), **arrays)
    with pytest.warns(UserWarning, match="re-export"):
        assert agents.make("sac", model_path=model_path).backend == "torch"
    with pytest.raises(ValueError, match="SHA-256"):
        agents.make("sac", model_path=model_path, backend="numpy")
    export_actor(model_path)
    assert agents.make("sac", model_path=model_path).backend == "numpy"


# --- the policy: what the judge runs is what training applied ----------------------------------


class CommandRecorder(VectorWrapper):
    """Each arm's torque commands, episode by episode, as the native env takes them."""

    def __init__(self, env):
        super().__init__(env)
        self.episodes = [[] for _ in range(env.num_envs)]
        self._frozen = np.zeros(env.num_envs, dtype=bool)

    def reset(self, *, seed=None, options=None):
        mask = (options or {}).get("reset_mask", np.ones(self.num_envs, dtype=bool))
        for i in np.flatnonzero(mask):
            self.episodes[i].append([])
        self._frozen[mask] = False
        return self.env.reset(seed=seed, options=options)

    def step(self, actions):
        result = self.env.step(actions)
        for i in np.flatnonzero(~self._frozen):
            self.episodes[i][-1].append(np.array(actions[i]))
        self._frozen |= result[2] | result[3]
        return result


@pytest.mark.parametrize("spec", [RESIDUAL, DIRECT], ids=["sac-residual-pid_smc-tuned",
                                                          "ppo-direct"])
def test_the_judge_applies_the_torques_of_training_bit_for_bit(rl, tiny_model, spec):
    """The model driven by its numpy actor in the training env (Sb3VecEnv over AgentVecEnv,
    arms reset as their episodes end) and the policy the judge builds from the saved model
    (lockstep.run_batch, and run_episode on the single env) command the same torques at every
    simulation step of every episode, bit for bit."""
    from puma_env.envs.sb3 import Sb3VecEnv

    path = tiny_model(spec)
    actor = NumpyActor(actor_path(path))
    native = PumaFaultyVectorEnv(len(SCENARIOS), scenario=SCENARIOS,
                                 autoreset_mode=AutoresetMode.DISABLED)
    recorder = CommandRecorder(native)
    envs = Sb3VecEnv(AgentVecEnv(recorder, spec))
    envs.seed(0)
    features = envs.reset()
    for _ in range(16):  # 16 decisions: arm 0 runs 5 episodes and a bit, arm 3 two and a bit
        features, *_ = envs.step(actor.predict(features)[0])

    tasks = [episode.EpisodeTask("sac", scenario, seed=i, keep_trajectory=True,
                                 policy_kwargs={"model_path": str(path), "backend": "numpy"})
             for i, scenario in enumerate(SCENARIOS)]
    results = lockstep.run_batch(tasks)
    judged = [r.trajectory.torque_command for r in results]
    single = episode.run_episode(PumaFaultyEnv(SCENARIOS[1]),
                                 LearnedPolicy(SCENARIOS[1].limits, model_path=path), seed=1)
    np.testing.assert_array_equal(single.torque_command, judged[1])
    for i, episodes in enumerate(recorder.episodes):
        assert len(episodes) >= 3, "every arm is reset at least twice"
        for j, commands in enumerate(episodes):
            applied = np.array(commands).reshape(-1, 3)
            if j < len(episodes) - 1:  # a whole episode (the judge stops before a diverging
                # step, training applied it)
                assert len(applied) - len(judged[i]) == (results[i].status == "diverged")
            np.testing.assert_array_equal(applied[:len(judged[i])], judged[i][:len(applied)],
                                          err_msg=f"arm {i}, episode {j}")


def test_the_policy_has_the_sb3_predict_and_serves_a_batch():
    policy = agents.make("sac")
    obs = PumaFaultyEnv(puma_env.nominal()).reset(seed=0)[0]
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
    policy = agents.make("sac-copy", num_arms=2)
    assert isinstance(policy, LearnedPolicy) and policy.model_path == tmp_path / "b.zip"
    assert policy.config()["name"] == "sac-copy"
    obs = np.zeros((2, 15))
    np.testing.assert_array_equal(policy.act(obs), agents.make("sac", num_arms=2).act(obs))
    with pytest.raises(ValueError, match="registered twice"):
        register_models(tmp_path)
    (tmp_path / "bad").mkdir()
    write_metadata(tmp_path / "bad" / "c.zip", old_spec(), register_as="no-dict")
    with pytest.raises(ValueError, match="register_as must be"):
        register_models(tmp_path / "bad")


def test_a_residual_keeps_the_base_gains_it_was_trained_with(tmp_path):
    """The metadata's recorded base gains, not today's values of the set it names: a set such
    as "tuned" may be retuned after the model was trained."""
    shipped = ROOT / "agents" / "models" / "rl-ppo-pid_smc.json"
    metadata = json.loads(shipped.read_text())
    trained = {k: [2.0 * x for x in v] for k, v in metadata["base_gains_values"].items()}
    shutil.copyfile(shipped.with_suffix(".actor.npz"), tmp_path / "m.actor.npz")
    (tmp_path / "m.json").write_text(json.dumps({**metadata, "base_gains_values": trained,
                                                 "register_as": None}))
    base = LearnedPolicy(model_path=tmp_path / "m.zip").chain.base
    assert {k: list(getattr(base.gains, k)) for k in trained} == trained
    assert base.gains != agents.make("pid_smc", gains="tuned").gains


# --- the shipped model ------------------------------------------------------------------------


def test_the_shipped_model_loads_and_runs_without_nan():
    assert DEFAULT_MODEL_PATH.is_file(), "the shipped model agents/models/sac_puma.zip"
    assert DEFAULT_MODEL_PATH.stat().st_size < 5e6
    exported = actor_path(DEFAULT_MODEL_PATH)
    assert exported.is_file() and exported.stat().st_size < 2e5, exported
    policy = agents.make("sac")
    assert policy.backend == "numpy"  # the export is of the shipped zip
    env = PumaFaultyEnv(puma_env.paper().replace(duration=3.5))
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
        policy = agents.make("sac", backend=backend)
        assert policy.backend == backend
        trajectory = episode.run_episode(PumaFaultyEnv(puma_env.paper()), policy,
                                         seed=0)
        assert trajectory.status == "ok"
        runs[backend] = trajectory
    numpy_run, torch_run = runs["numpy"], runs["torch"]
    np.testing.assert_allclose(numpy_run.torque_command, torch_run.torque_command, rtol=0,
                               atol=2e-4)
    np.testing.assert_allclose(_flat_metrics(episode.episode_metrics(numpy_run)),
                               _flat_metrics(episode.episode_metrics(torch_run)), rtol=1e-6)


def test_a_learned_row_names_its_algorithm_base_and_base_gains(rl, tiny_model):
    """A model run through the generic name (``sac`` with ``model_path=``) is not "SAC with
    the default gains": its row says what it is, from its metadata."""
    residual = AgentSpec("ppo", "pid_smc", "tuned", control_dt=0.01, action_limit=None)
    path = tiny_model(residual)
    assert agents.registry.describe("sac", "default", {"model_path": str(path)}) == (
        "PPO+PID-SMC", "base PID-SMC tuned, as trained")
    assert agents.registry.describe("sac", "default", {"model_path": str(tiny_model(DIRECT))}) \
        == ("PPO (direct)", "no base (direct torque)")
    assert agents.registry.describe("rl-ppo-pid_smc", "default")[0] == "PPO+PID-SMC"
    assert agents.registry.describe("sac", "default")[0] == "SAC"  # the registered model


def test_puma_evals_row_of_a_model_file_names_what_it_is(rl, tiny_model, capsys):
    from evaluate.cli import puma_eval

    path = tiny_model(AgentSpec("ppo", "pid_smc", "tuned", control_dt=0.01, action_limit=None))
    assert puma_eval.main(["--controllers", "pid", "--sac-model", str(path), "--duration",
                           "0.05", "--format", "json", "--quiet"]) == 0
    table = json.loads(capsys.readouterr().out)
    assert [row["label"] for row in table["controllers"]] == ["PID", "PPO+PID-SMC"]
    # the caption's gain set is PID's; the learned row's gains are its base's, as trained
    assert table["gains"] == "default; PPO+PID-SMC: base PID-SMC tuned, as trained"
