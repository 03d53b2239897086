"""Nonsingular fast terminal sliding mode control (NFTSMC) with the nominal model.

The paper's "conventional NFTSMC proposed in [20, 23, 24]" baseline, in the form of Yang and
Yang, "Nonsingular fast terminal sliding-mode control for nonlinear dynamical systems", Int.
J. Robust Nonlinear Control 21 (2011) 1865-1879 (also Mobayen's NFTSM designs). Per joint,
with e = q_d - q (eq. 8) and sig(x)^p = sign(x) |x|^p,

    s = e + k_1 sig(e)^l_1 + k_2 sig(e')^l_2,         1 < l_2 < 2,   l_1 > l_2.

On s = 0, e' = -sig((e + k_1 sig(e)^l_1) / k_2)^(1/l_2): the linear term alone gives
finite-time convergence (1/l_2 < 1) near e = 0, the l_1 term makes it fast far from it.

Derivation of the control. For p > 1, d/dx sig(x)^p = p |x|^(p-1) (continuous, zero at 0), so

    s' = e' (1 + k_1 l_1 |e|^(l_1-1)) + k_2 l_2 |e'|^(l_2-1) e'',
    e'' = q_d'' - q'' = q_d'' - M^{-1} (u - C q' - G)        (nominal model, eq. 6, A = 0).

Solving s' = -v for u would divide by |e'|^(l_2-1), singular at e' = 0 - the singularity the
nonsingular surface exists to avoid. Instead impose the reaching law *multiplied by the
non-negative factor* k_2 l_2 |e'|^(l_2-1):

    s' = -k_2 l_2 |e'|^(l_2-1) v,         v = K_lin s + K_sw tanh(s / phi).

This holds if e'' = -(1 / (k_2 l_2)) sig(e')^(2-l_2) (1 + k_1 l_1 |e|^(l_1-1)) - v, because
|e'|^(l_2-1) sig(e')^(2-l_2) = sign(e') |e'| = e'. Hence

    u = M^(q) [q_d'' + (1 / (k_2 l_2)) sig(e')^(2-l_2) (1 + k_1 l_1 |e|^(l_1-1)) + v]
        + C^(q, q') q' + G^(q),

with M^, C^, G^ the nominal AKB model (no payload, no fault knowledge). Every power has a
positive exponent: 2 - l_2 in (0, 1), l_1 - 1 > 0, l_2 - 1 > 0; the only division is by
the constant k_2 l_2 > 0. Then s s' = -k_2 l_2 |e'|^(l_2-1) s v <= 0, and the factor
vanishes only at e' = 0, where e'' = -v != 0 off the surface, so e' = 0 is crossed, not
an attractor (Yang and Yang's argument), and s reaches 0.

Departure from the source: Yang and Yang's switching term is K sign(s); here it is smoothed
as K_sw tanh(s / phi) (boundary layer) and joined by a linear term K_lin s, as in the
exponential reaching laws of Mobayen's designs, to avoid chattering at the 1 ms period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from agents.controller import Controller
from agents.gains import PositiveJointGains, Tunable
from agents.registry import register
from puma_env.typing import Vector3

__all__ = ["NFTSMC", "NFTSMCGains", "nftsmc_law"]


@dataclass(frozen=True)
class NFTSMCGains(PositiveJointGains):
    """Gains of :class:`NFTSMC`, per joint.

    - ``l2`` = 1.5 (p/q = 3/2 in Yang and Yang's notation), ``l1`` = 2 > l2. An l2 near 2
      makes sig(e')^(2-l2) sign-like, which chatters at a 1 ms period; 1.5 keeps the
      discrete limit cycle of e' at ~1e-5 rad/s.
    - ``k2`` = 0.1 s^l2 rad^(1-l2): on the surface near zero, e' = (|e| / k2)^(1/l2), which
      equals the linear rate 20 |e| (omega = 20 rad/s, as for the other baselines) at
      |e| = 0.01 rad; an error of 0.01 rad then vanishes in finite time, about 0.15 s.
    - ``k1`` = 10 1/rad: the fast term k1 sig(e)^2 takes over from e for |e| > 0.1 rad.
    - ``k_lin`` = 400 1/s^2 = omega^2: off the surface v acts as a stiffness on s ~ e, the
      same as the CTC's K_p; the equivalent control's nonlinear damping keeps that
      well damped (zeta ~ 0.8-1.2 for |e'| in 0.1-1 rad/s).
    - ``k_sw`` = 10 rad/s^2, ``phi`` = 0.05 rad: as for PID-SMC, a robust term for a
      rated-payload-size mismatch (about 10 N m on the lightest joint); in the layer it adds
      a stiffness k_sw / phi = 200 1/s^2.
    """

    k1: Vector3 = (10.0, 10.0, 10.0)  # 1/rad^(l1-1)
    k2: Vector3 = (0.1, 0.1, 0.1)  # s^l2 / rad^(l2-1)
    l1: Vector3 = (2.0, 2.0, 2.0)  # exponent of the fast term, > l2
    l2: Vector3 = (1.5, 1.5, 1.5)  # exponent of the terminal term, in (1, 2)
    k_lin: Vector3 = (400.0, 400.0, 400.0)  # 1/s^2, linear reaching gain
    k_sw: Vector3 = (10.0, 10.0, 10.0)  # rad/s^2, switching gain
    phi: Vector3 = (0.05, 0.05, 0.05)  # rad, boundary-layer width of tanh(s / phi)

    #: l2 linearly in [1.05, 1.95] (inside (1, 2) and below l1 = 2, which stays fixed, so
    #: every point is valid); the gains log-uniformly over four or five decades.
    search_space: ClassVar = {"k1": Tunable(0.001, 100.0), "k2": Tunable(0.01, 100.0),
                              "l2": Tunable(0.7, 1.3, log=False),
                              "k_lin": Tunable(0.01, 1000.0), "k_sw": Tunable(0.01, 1000.0),
                              "phi": Tunable(0.001, 100.0)}

    def __post_init__(self) -> None:
        super().__post_init__()
        l1, l2 = np.asarray(self.l1, dtype=np.float64), np.asarray(self.l2, dtype=np.float64)
        if np.any(l2 <= 1.0) or np.any(l2 >= 2.0):
            raise ValueError(f"NFTSMCGains.l2 must lie in (1, 2), got {self.l2!r}")
        if np.any(l1 <= l2):
            raise ValueError(f"NFTSMCGains.l1 must exceed l2, got l1={self.l1!r}, l2={self.l2!r}")


def nftsmc_law(e, ed, qdd_ref, state, gains, dt):
    """Commanded acceleration of one joint (elementwise), sig(x)^p = sign(x) |x|^p:

    q_d'' + v + sig(e')^(2-l2) (1 + k1 l1 |e|^(l1-1)) / (k2 l2),  v = K_lin s + K_sw tanh(s/phi).
    """
    k1, k2, l1, l2, k_lin, k_sw, phi = (gains[0], gains[1], gains[2], gains[3], gains[4],
                                        gains[5], gains[6])
    abs_e, abs_ed = np.abs(e), np.abs(ed)
    s = e + k1 * np.sign(e) * abs_e ** l1 + k2 * np.sign(ed) * abs_ed ** l2
    v = k_lin * s + k_sw * np.tanh(s / phi)
    return (qdd_ref + v + np.sign(ed) * abs_ed ** (2.0 - l2)
            * (1.0 + k1 * l1 * abs_e ** (l1 - 1.0)) / (k2 * l2))


@register("nftsmc")
class NFTSMC(Controller):
    """Nonsingular fast terminal SMC with nominal-model equivalent control; see the module.

    Examples
    --------
    >>> import numpy as np
    >>> NFTSMC().act(np.zeros(15)).shape
    (3,)
    """

    name = "nftsmc"
    label = "NFTSMC"
    color = "tab:purple"
    gains_class = NFTSMCGains
    law = staticmethod(nftsmc_law)
    model_based = True
