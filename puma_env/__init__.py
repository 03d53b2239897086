"""PumaFaulty: a PUMA560 arm with actuator faults, payload change and disturbances.

Importing the package registers ``PumaFaulty-v0`` with Gymnasium::

    import gymnasium as gym
    import puma_env
    env = gym.make("PumaFaulty-v0")

It is registered with ``max_episode_steps`` = the paper scenario's 10 000 steps; pass
``max_episode_steps=-1`` to ``gym.make`` or ``gym.make_vec`` for longer scenarios.
Stable-baselines3's VecEnv over the native vector env is :mod:`puma_env.sb3` (imported only
when asked for).
"""

from gymnasium.envs.registration import register, registry

from puma_env import scenarios
from puma_env.dynamics import ArmModel, make_model
from puma_env.env import REGISTERED_EPISODE_STEPS, PumaFaultyEnv, RewardWeights
from puma_env.observation import OBS_LAYOUT, split_observation
from puma_env.scenario import Scenario
from puma_env.vector_env import PumaFaultyVectorEnv

__all__ = ["OBS_LAYOUT", "ArmModel", "PumaFaultyEnv", "PumaFaultyVectorEnv", "RewardWeights",
           "Scenario", "make_model", "scenarios", "split_observation"]

if "PumaFaulty-v0" not in registry:  # max_episode_steps: docs/rl.md, "Episode length"
    register(id="PumaFaulty-v0", entry_point="puma_env.env:PumaFaultyEnv",
             vector_entry_point="puma_env.vector_env:PumaFaultyVectorEnv",
             max_episode_steps=REGISTERED_EPISODE_STEPS)
