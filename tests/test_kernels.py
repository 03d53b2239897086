"""The machine code of the step's heavy passes holds packed vector arithmetic.

A loop over arms is vectorized only while its body inlines every call, turns its branches into
selects and indexes with unsigned integers (puma_env/kernels.py); a change that breaks one of
these silently makes the step several times slower with the same numbers, which no other test
would see. So the passes are compiled afresh here (cached code cannot be inspected) and their
assembly is read for packed double-precision arithmetic (``mulpd``, ``addpd``, ``vmulpd``, ...
on xmm, ymm or zmm registers, whatever the CPU offers).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from puma_env import batch, kernels, layout, scenarios
from puma_env.jit import NUMBA_AVAILABLE

PACKED = re.compile(r"\bv?(?:mul|add|sub|div)pd\s")
SCALAR = re.compile(r"\bv?(?:mul|add|sub|div)sd\s")


@pytest.fixture(scope="module")
def arms():
    arms = batch.ArmBatch(8, np.ones(15), (1.0, 1.0, 1.0))
    for i in range(8):
        arms.load(i, scenarios.paper())
    return arms


def _assembly(kernel, *args):
    """The assembly of ``kernel`` compiled afresh (not from the cache) for ``args``."""
    import numba

    fresh = numba.njit(error_model="numpy")(kernel.py_func)
    fresh(*args)
    return next(iter(fresh.inspect_asm().values()))


@pytest.mark.skipif(not NUMBA_AVAILABLE, reason="numba not installed")
@pytest.mark.parametrize("name", ["integrate_rows", "finish_rows"])
def test_the_heavy_passes_are_vectorized(arms, name):
    """RK4 (integrate_rows) and the observation (finish_rows, through observe_rows): a
    vectorized loop keeps a scalar copy of its body for the chunk's last arms, so vectorized
    code has about as much packed arithmetic as scalar, unvectorized code none."""
    out = np.zeros((layout.OUT_SIZE, 8))
    args = {"integrate_rows": (0, 8, arms.params, arms.knots, arms.x, arms.steps, out,
                               arms.work),
            "finish_rows": (0, 8, arms.params, arms.knots, arms.sensor_faults, arms.x,
                            arms.steps, arms.memory, arms.delay, out, arms.bounds,
                            arms.work)}[name]
    asm = _assembly(getattr(kernels, name), *args)
    packed, scalar = len(PACKED.findall(asm)), len(SCALAR.findall(asm))
    assert packed >= 0.5 * scalar, (packed, scalar)
