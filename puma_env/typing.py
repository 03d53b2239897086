"""The array and vector types of the project's signatures, named once.

``FloatArray`` is any float64 array; ``BoolArray`` a boolean mask; ``Vector3`` a per-joint
triple of floats (joints 1-3), the form every per-joint field and gain takes once validated.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["BoolArray", "FloatArray", "IntArray", "Vector3"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]
Vector3 = tuple[float, float, float]
