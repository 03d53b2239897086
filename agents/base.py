"""The names a controller is written with, in one place: ``from agents.base import ...``.

A facade over the modules that hold them (a user's plugin imports from here, and keeps
working as they move):

* :mod:`agents.policies`: the policy protocols (:class:`Policy`, :class:`BatchPolicy`) and
  :class:`BatchedPolicy`, the base of every policy serving ``num_arms`` arms at once;
* :mod:`agents.controller`: :class:`Controller`, a classical law written once, elementwise,
  run by numpy or compiled by :mod:`agents.compiled`, and the laws' helpers :func:`sig` and
  :func:`threads_for`;
* :mod:`agents.gains`: the gains dataclasses (:class:`Gains`, :class:`PositiveJointGains`)
  and their search spaces (:class:`Tunable`);
* :mod:`agents.validation`: the checks of gains and periods (:func:`real_number`,
  :func:`per_joint`);
* :mod:`agents.registry`: :func:`register`, :func:`make`, the plugins and how a controller is
  shown (:func:`presentation`).
"""

from __future__ import annotations

from agents.controller import BACKENDS, Controller, Law, sig, threads_for
from agents.gains import Gains, PositiveJointGains, Tunable
from agents.policies import DEFAULT_DT, GROUPS, BatchedPolicy, BatchPolicy, Policy, is_batched
from agents.registry import (_REGISTRY, Presentation, available, gains_class_of,  # noqa: F401
                             import_plugins, in_group, make, presentation, register)
from agents.validation import per_joint, real_number
from puma_env.typing import FloatArray

# _REGISTRY is the registry's own dict, re-exported unlisted: tests patch it through here.
__all__ = ["BACKENDS", "DEFAULT_DT", "GROUPS", "BatchPolicy", "BatchedPolicy", "Controller",
           "FloatArray", "Gains", "Law", "Policy", "PositiveJointGains", "Presentation",
           "Tunable", "available", "gains_class_of", "import_plugins", "in_group", "is_batched",
           "make", "per_joint", "presentation", "real_number", "register", "sig",
           "threads_for"]
