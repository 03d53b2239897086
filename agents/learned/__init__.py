"""Learned agents on any registered controller: the spec of how an agent meets the env
(:mod:`agents.learned.spec`), its features (:mod:`~agents.learned.features`), the chain from
decisions to torques (:mod:`~agents.learned.chain`), the batched training env
(:mod:`~agents.learned.vec_env`), the numpy actor of a trained model
(:mod:`~agents.learned.actor`) and the model as a policy (:mod:`~agents.learned.policy`).

Importing the package registers the shipped SAC model as ``"sac"`` and every model of
``agents/models/`` whose metadata has a ``"register_as"`` entry
(:func:`agents.learned.policy.register_models`); it imports neither the training env nor
stable-baselines3. How an agent meets the env, and why: ``docs/learned.md``.
"""

from agents.learned import policy

policy.register_models(policy.MODELS_DIR)
