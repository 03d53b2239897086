"""Soft actor-critic (SAC) baseline: a trained model as a policy of :mod:`agents.policies`, and its
training with stable-baselines3.

==========  =====================================================================================
module      holds
==========  =====================================================================================
policy      ``SACPolicy`` (``agents.make("sac")``), the shipped model's path, the model metadata
actor       the actor in numpy: ``export_actor`` from a zip, ``NumpyActor``, ``load_actor``
config      ``AgentSpec``, ``Features`` (the agent's observation), the hyperparameter table
wrappers    the training env's wrappers (``make_agent_env``) and ``ScenarioMix``
train       ``train`` and the ``puma-train-sac`` command (needs the ``rl`` extra)
plots       the learning curve of a run
==========  =====================================================================================

``import agents`` imports this package, hence :mod:`agents.sac.policy` and what it needs
(``actor``, ``config``): never the training code, the wrappers or stable-baselines3.

How the agent meets the env
---------------------------
The training env (:func:`agents.sac.wrappers.make_agent_env`) is ``PumaFaulty-v0`` wrapped,
innermost first, in

1. ``ResidualTorque``: the commanded torque is ``u = u_base(obs) + a`` with ``u_base`` a base
   controller (computed torque with the nominal model, :class:`agents.ctc.CTC`) run at every
   simulation step and ``a`` the agent's correction, bounded by ``action_limit`` (N m).
   Without a base controller the agent commands the whole torque (``a`` bounded by the torque
   limit).
2. ``ActionRepeat``: the agent decides every ``k = control_dt / dt`` simulation steps; its
   correction is held in between and the rewards of the ``k`` steps are summed.
3. :class:`stable_baselines3.common.monitor.Monitor`: episode returns in the env's units.
4. ``LearnerReward`` (training only): the learner sees the reward times ``reward_scale``,
   clipped below at ``-reward_clip``, and a one-off penalty ``reward_clip / (1 - gamma)`` (the
   worst cost for ever) when the run diverges, so that diverging never pays.
5. ``AgentObservation``: the agent sees the fixed-scale features of
   :class:`agents.sac.config.Features` (tracking error, its rate and its integral, the joint
   angles and the reference rates), not the raw observation.
6. ``RescaleAction``: actions in [-1, 1].

Observation scaling is fixed (:data:`agents.sac.config.FEATURE_SCALES`), not learned (no
``VecNormalize``): the physical scales are known, the scaling is the same at every stage of
training and needs no statistics file beside the model; the scales are written into the
model's JSON metadata.

:class:`~agents.sac.policy.SACPolicy` (``agents.make("sac", model_path=...)``) replays exactly
the same chain on raw env observations: the same features (same scales, same error integral),
the same action rescaling, the same base controller and the same hold of ``k`` steps. It is
therefore stateful; ``reset()`` clears the hold counter and the integral.

Inference without torch
-----------------------
:func:`agents.sac.actor.export_actor` writes the deterministic actor of a saved model (its
Linear layers in float32 and the activation) to ``<name>.actor.npz`` beside ``<name>.zip``;
training does it for the final and the selected model, ``puma-train-sac --export-actor
MODEL.zip`` for any saved one. ``SACPolicy`` then runs the actor in numpy
(:class:`agents.sac.actor.NumpyActor`) and needs neither torch nor stable-baselines3; without
the export it loads the zip with them.
"""

from agents.sac.policy import DEFAULT_MODEL_PATH, SACPolicy

__all__ = ["DEFAULT_MODEL_PATH", "SACPolicy"]
