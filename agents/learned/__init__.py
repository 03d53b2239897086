"""Learned agents: a trained model as a policy (:mod:`agents.learned.policy`, registered as
``"sac"``), its numpy actor (:mod:`~agents.learned.actor`) and what fixes how it meets the env
(:mod:`~agents.learned.spec`).

``import agents`` imports only the policy and what it needs, never stable-baselines3. How the
agent meets the env, and why: ``docs/learned.md``.
"""

from agents.learned import policy  # noqa: F401  (registers "sac")
