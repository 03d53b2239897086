"""Checks of the numbers a controller is given: gains and the control period.

Numbers must be real (``int``, ``float`` and their numpy kinds, never ``bool``, ``str``,
``complex`` or ``None``) and finite; each check raises :class:`ValueError` naming the value.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

from puma_env.typing import Vector3

__all__ = ["per_joint", "real_number"]


def real_number(name: str, value: Any) -> float:
    """``value`` as a finite float, refusing bool, str, complex and None by ``name``.

    Parameters
    ----------
    name : str
        The value's name, for the message.
    value : object
        An int, float or numpy real scalar.

    Returns
    -------
    float

    Raises
    ------
    ValueError
        If ``value`` is not a real number or is not finite.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    number = float(value)
    if not np.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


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

    Returns
    -------
    Vector3

    Raises
    ------
    ValueError
        Naming ``name``, if ``value`` is not 1 or 3 finite real numbers within the bound.
    """
    items = list(value) if isinstance(value, (tuple, list, np.ndarray)) else [value] * 3
    if len(items) != 3:
        raise ValueError(f"{name} must be a number or 3 numbers (one per joint), got {value!r}")
    first, second, third = (real_number(f"{name}[{j}]", x) for j, x in enumerate(items))
    low = [x for x in (first, second, third) if x < minimum or (x == minimum and not inclusive)]
    if low:
        bound = ">=" if inclusive else ">"
        raise ValueError(f"{name} must be {bound} {minimum} on every joint, got {value!r}")
    return first, second, third
