"""Checks of the numbers a controller is given: gains and the control period.

They are the checks of every scenario field (:mod:`puma_env.validation`), so a gain and a
scenario value are refused alike: numbers must be real (``int``, ``float`` and their numpy
kinds, never ``bool``, ``str``, ``complex`` or ``None``) and finite, and a
:class:`puma_env.validation.FieldError` (a ``ValueError``) names the value.
"""

from __future__ import annotations

import math
from typing import Any

from puma_env import validation
from puma_env.typing import Vector3

__all__ = ["per_joint", "real_number"]


def real_number(name: str, value: Any) -> float:
    """``value`` as a finite float, refusing bool, str, complex and None by ``name``.

    Raises
    ------
    ValueError
        If ``value`` is not a real number or is not finite.
    """
    return validation.real(name, value)


def per_joint(name: str, value: Any, *, minimum: float = 0.0,
              inclusive: bool = False) -> Vector3:
    """A per-joint gain as 3 finite floats above ``minimum`` (or at it, if ``inclusive``).

    Parameters
    ----------
    name : str
        The gain's name, for the message.
    value : object
        Three real numbers (tuple, list or array), or a single one for every joint.
    minimum : float
        Lower bound of every entry.
    inclusive : bool
        Whether an entry may equal ``minimum``.

    Raises
    ------
    ValueError
        Naming the entry (``kp[1]``), if ``value`` is not 1 or 3 finite real numbers within
        the bound.
    """
    return validation.vector3(name, value, minimum, math.inf, open_low=not inclusive)
