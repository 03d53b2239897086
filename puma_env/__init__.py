"""PumaFaulty: a PUMA560 arm with actuator faults, payload change and disturbances.

Importing the package registers ``PumaFaulty-v0`` with Gymnasium::

    import gymnasium as gym
    import puma_env
    env = gym.make("PumaFaulty-v0")
"""

from gymnasium.envs.registration import register, registry

from puma_env import scenarios
from puma_env.dynamics import ArmModel, make_model
from puma_env.env import PumaFaultyEnv, RewardWeights
from puma_env.observation import OBS_LAYOUT, split_observation
from puma_env.scenario import Scenario
from puma_env.vector_env import PumaFaultyVectorEnv

__all__ = ["OBS_LAYOUT", "ArmModel", "PumaFaultyEnv", "PumaFaultyVectorEnv", "RewardWeights",
           "Scenario", "make_model", "scenarios", "split_observation"]

if "PumaFaulty-v0" not in registry:
    register(id="PumaFaulty-v0", entry_point="puma_env.env:PumaFaultyEnv",
             vector_entry_point="puma_env.vector_env:PumaFaultyVectorEnv")
