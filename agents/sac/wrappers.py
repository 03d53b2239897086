"""The training env of the SAC agent: ``PumaFaulty-v0`` wrapped as the agent meets it
(:func:`make_agent_env`, steps 1-6 of :mod:`agents.sac`), and the mixture of scenarios it is
trained on (:class:`ScenarioMix`).

:func:`make_agent_env` needs stable-baselines3 (its ``Monitor``); the wrappers themselves do
not.
"""

from __future__ import annotations

import functools
from typing import Any, Mapping, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RescaleAction

from agents.sac.config import AgentSpec, Features, unit_bounds
from agents.sac.policy import total_torque
from puma_env import scenarios
from puma_env.dynamics import ArmModel
from puma_env.observation import OBS_SIZE
from puma_env.scenario import Scenario

__all__ = ["ActionRepeat", "AgentObservation", "LearnerReward", "ResidualTorque",
           "ScenarioMix", "make_agent_env"]


class ResidualTorque(gym.Wrapper):
    """The agent's action (N m, bounded) is added to a base controller's torque at each step.

    Parameters
    ----------
    env : gymnasium.Env
        A PumaFaulty env (raw observations, torque actions).
    spec : AgentSpec
        Base controller and action bound.
    model : ArmModel or None
        Nominal model of the base controller.
    """

    def __init__(self, env: gym.Env, spec: AgentSpec, model: ArmModel | None = None) -> None:
        super().__init__(env)
        self.base = spec.make_base(env.unwrapped.scenario.limits, model)
        self.action_space = spec.action_box()
        self._obs = np.zeros(OBS_SIZE)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        if self.base is not None:
            self.base.reset()
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(
            total_torque(self.base, self._obs, action))
        self._obs = obs
        return obs, reward, terminated, truncated, info


class ActionRepeat(gym.Wrapper):
    """Hold each action for ``k`` env steps, summing the rewards; stop early at episode end."""

    def __init__(self, env: gym.Env, k: int) -> None:
        super().__init__(env)
        if k < 1:
            raise ValueError(f"k must be a positive number of steps, got {k}")
        self.k = int(k)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        total = 0.0
        for _ in range(self.k):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            if terminated or truncated:
                break
        return obs, total, terminated, truncated, info


class LearnerReward(gym.Wrapper):
    """The reward the learner sees: ``max(scale r, -clip)``, minus ``penalty`` at termination.

    Termination is the env's divergence. Rare diverging runs cost up to 1e4 per step, which
    would swamp the critic's regression; clipping keeps them as bad as the worst ordinary
    step, and the penalty makes ending an episode early never better than staying in it.
    """

    def __init__(self, env: gym.Env, scale: float, clip: float, penalty: float) -> None:
        super().__init__(env)
        if not (scale > 0.0 and clip > 0.0 and penalty >= 0.0):
            raise ValueError(f"scale and clip must be positive, penalty non-negative; got "
                             f"{scale}, {clip}, {penalty}")
        self.scale, self.clip, self.penalty = float(scale), float(clip), float(penalty)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        reward = max(self.scale * float(reward), -self.clip) - (self.penalty if terminated else 0.0)
        return obs, reward, terminated, truncated, info


class AgentObservation(gym.Wrapper):
    """Replace the raw observation by the agent's :class:`Features` (one call per decision)."""

    def __init__(self, env: gym.Env, spec: AgentSpec) -> None:
        super().__init__(env)
        self.features = Features(spec)
        self.observation_space = self.features.space()

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.features.reset()
        return self.features(obs), info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.features(obs), reward, terminated, truncated, info


class ScenarioMix:
    """A scenario sampler for domain randomisation: a weighted mixture of scenario sources.

    Parameters
    ----------
    weights : mapping of str to float
        Scenario source -> weight: a name (``"paper"``, ``"nominal"``), ``"randomized"`` (a
        fresh :func:`puma_env.scenarios.randomized` draw) or a JSON path.
    randomized : mapping or None
        Keyword arguments of :func:`puma_env.scenarios.randomized` (its defaults when None).

    Examples
    --------
    >>> mix = ScenarioMix({"nominal": 1.0, "randomized": 3.0}, {"max_faults": 1})
    >>> mix(np.random.default_rng(0)).name in ("nominal", "randomized")
    True
    """

    def __init__(self, weights: Mapping[str, float],
                 randomized: Mapping[str, Any] | None = None) -> None:
        if not weights or any(not (np.isfinite(w) and w >= 0.0) for w in weights.values()) \
                or sum(weights.values()) <= 0.0:
            raise ValueError(f"scenario weights must be non-negative with a positive sum, "
                             f"got {dict(weights)}")
        kwargs = dict(randomized or {})
        if "fault_kinds" in kwargs:
            kwargs["fault_kinds"] = tuple(kwargs["fault_kinds"])
        names = list(weights)
        self._sources = [functools.partial(scenarios.randomized, **kwargs)
                         if name == scenarios.RANDOMIZED else scenarios.resolve(name)
                         for name in names]
        w = np.asarray([weights[n] for n in names], dtype=np.float64)
        self._p = w / w.sum()

    def __call__(self, rng: np.random.Generator) -> Scenario:
        source = self._sources[int(rng.choice(len(self._sources), p=self._p))]
        return source if isinstance(source, Scenario) else source(rng)


def make_agent_env(spec: AgentSpec, mix: Mapping[str, float], *,
                   randomized: Mapping[str, Any] | None = None, dt: float | None = None,
                   learner_reward: tuple[float, float, float] | None = None,
                   monitor_file: str | None = None) -> gym.Env:
    """``PumaFaulty-v0`` wrapped as the agent meets it (module docstring, steps 1-6).

    Parameters
    ----------
    spec : AgentSpec
        Base controller, action bound, control period and features.
    mix : mapping of str to float
        Weights of the :class:`ScenarioMix` drawn at each reset.
    randomized : mapping or None
        Keyword arguments of :func:`puma_env.scenarios.randomized` for the mix.
    dt : float or None
        Simulation step (s); the scenarios' (1 ms) when None.
    learner_reward : (scale, clip, penalty) or None
        The :class:`LearnerReward` of training (none when None); Monitor logs the env's
        returns either way.
    monitor_file : str or None
        Monitor's CSV file prefix (no file when None).
    """
    from stable_baselines3.common.monitor import Monitor

    env = gym.make("PumaFaulty-v0", scenario=ScenarioMix(mix, randomized), dt=dt,
                   max_episode_steps=-1)  # the scenario ends the episode
    env = ResidualTorque(env, spec)
    env = ActionRepeat(env, spec.steps_per_decision(env.unwrapped.scenario.dt))
    env = Monitor(env, monitor_file)
    if learner_reward is not None:
        env = LearnerReward(env, *learner_reward)
    env = AgentObservation(env, spec)
    return RescaleAction(env, *unit_bounds())
