"""Controllers and learning agents for the PUMA560 fault-tolerance benchmark.

Importing the package registers the shipped controllers with :mod:`agents.registry`, whose
:func:`~agents.registry.make` builds one by name. ``puma-eval``'s tables show them in this
registration order: the paper's baselines, then its controller (with its type-1 ablation), the
disturbance-observer controller (group ``"active"``, run when named), then the learned agents,
of which only the policy (:mod:`agents.learned.policy`) is imported.
"""

from agents import ctc, pid, pid_smc, nftsmc, aft2ftsmc, dob, learned  # noqa: F401  (in that order)
