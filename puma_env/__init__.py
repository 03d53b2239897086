"""PumaFaulty: a PUMA560 arm with actuator faults, payload change and disturbances.

Importing the package registers ``PumaFaulty-v0`` with Gymnasium::

    import gymnasium as gym
    import puma_env
    env = gym.make("PumaFaulty-v0")

The env is :class:`puma_env.env.PumaFaultyEnv`, its batched form
:class:`puma_env.vector_env.PumaFaultyVectorEnv`; the modules are listed in ``docs/physics.md``.
"""

from gymnasium.envs.registration import register, registry

if "PumaFaulty-v0" not in registry:
    register(id="PumaFaulty-v0", entry_point="puma_env.env:PumaFaultyEnv",
             vector_entry_point="puma_env.vector_env:PumaFaultyVectorEnv")
