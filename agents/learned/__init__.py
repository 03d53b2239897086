"""Soft actor-critic (SAC) baseline: a trained model as a policy (:mod:`agents.sac.policy`,
registered as ``"sac"``), its numpy actor (:mod:`~agents.sac.actor`), its features and
hyperparameters (:mod:`~agents.sac.config`), its training env (:mod:`~agents.sac.wrappers`) and
its training with stable-baselines3 (:mod:`~agents.sac.train`, the ``rl`` extra).

``import agents`` imports only the policy and what it needs, never the training code or
stable-baselines3. How the agent meets the env, and why: ``docs/sac.md``.
"""

from agents.sac import policy  # noqa: F401  (registers "sac")
