"""Fault detectors beside the controllers: residuals of the nominal model and decisions on them.

Importing the package registers the shipped detectors with :mod:`agents.detectors.registry`
(:func:`~agents.detectors.registry.make` builds one by name), in this order: the
generalized-momentum residual with a fixed threshold, the same with a CUSUM, the torque
residual. The interface is :class:`agents.detectors.base.Detector`; docs/fdi.md has the
definitions, sources and scores.
"""

from agents.detectors import momentum, cusum, torque  # noqa: F401  (in that order)
