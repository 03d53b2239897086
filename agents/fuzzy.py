"""Interval type-2 (and type-1) fuzzy basis functions of the AFT2FTSMC approximator.

Each component of the ideal control law is identified by a fuzzy system of the joint's
tracking error and its derivative (Rahali et al. 2025, section 3):

    u_hat_bj = W_j(e_1(j), e_1'(j))^T Theta_j,                         # eq. (19)
    u_hat_b  = W(e_1, e_1')^T Theta,      u_a = u_hat_b,             # eq. (20), (23)

where W_j is "the average basis functions obtained by fuzzy type-2 system where each basis
function is obtained by the average of corresponding left and right basis functions". Section
4 fixes the antecedents: both inputs "are decomposed into five linguistic variables on the
normalized intervals [-1, 1] with five type-2 Gaussian membership functions". Everything else
(widths, input scaling, t-norm, rule base) the paper leaves open; our choices are documented in
:class:`FuzzyBasisConfig`.

The rule base is the full grid: rule ``r = i * n_sets + k`` reads "IF e is A_i AND e' is B_k
THEN u_hat = Theta_r", with the product t-norm, so that a rule's lower and upper firing
strengths are products of the inputs' lower and upper membership grades. The grid is separable
- the firing strengths are outer products of two ``n_sets``-vectors and their sums are products
of two sums - which is what makes the default basis cheap: three joints cost a handful of
numpy calls on arrays of 2 x 2 x 3 x 5 grades, with no loop over rules.

Four type reductions turn the interval firing strengths [f_l, f_u] into one basis vector W:

``"bmm"`` (default)
    W = (f_l / sum f_l + f_u / sum f_u) / 2, the paper's "average of left and right basis
    functions". This is the Begian-Melek-Mendel (BMM) type reduction with m = n = 1/2, *not*
    Nie-Tan: BMM normalises the lower and upper firing strengths separately, Nie-Tan normalises
    their sum.
``"nie-tan"``
    W = (f_l + f_u) / sum(f_l + f_u).
``"karnik-mendel"``
    W = (W_left + W_right) / 2, where W_left and W_right are the switch-point bases of the
    Karnik-Mendel centroid for the current Theta, so that W^T Theta = (y_l + y_r) / 2 is the KM
    output. This W depends on Theta (see :func:`karnik_mendel_bases`).
``"type1"``
    W = f / sum f, a type-1 system with the single standard deviation (sigma_l + sigma_u) / 2,
    for the ablation the paper does not run.

Every W is non-negative and sums to one over the rules. Inputs may carry any leading shape:
``e`` and ``e'`` of shape ``(3,)`` (one entry per joint) give W of shape ``(3, n_rules)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from puma_env.typing import FloatArray

__all__ = ["FuzzyBasis", "FuzzyBasisConfig", "TypeReduction", "karnik_mendel_bases"]

TypeReduction = Literal["bmm", "nie-tan", "karnik-mendel", "type1"]

# Largest exponent (in units of e) allowed for one input's best membership grade; products of
# two such grades stay normal floats (exp(-600) ~ 1e-261 > 2.2e-308).
_MAX_EXPONENT = 300.0


@dataclass(frozen=True)
class FuzzyBasisConfig:
    """Settings of the per-joint fuzzy system of eq. (19)-(23).

    Parameters
    ----------
    n_sets : int
        Linguistic values (Gaussian sets) per input; the paper uses five. Their centres are
        evenly spaced on the normalised interval [-1, 1], so there are ``n_sets**2`` rules.
    sigma_lower : float
        Standard deviation of the lower membership function, on the normalised axis.
    sigma_upper : float
        Standard deviation of the upper membership function, on the normalised axis. Both
        membership functions share the set's centre and have height 1; the type-2 set is the
        band between them (a Gaussian with uncertain standard deviation).
    e_scale : float
        Tracking error, in rad, that maps to the edge of the normalised interval: the input is
        ``clip(e, -e_scale, e_scale) / e_scale``.
    de_scale : float
        Tracking-error rate, in rad/s, that maps to the edge of the normalised interval.
    type_reduction : {"bmm", "nie-tan", "karnik-mendel", "type1"}
        How the interval firing strengths become the basis vector W (see the module docstring).
        ``"type1"`` uses one Gaussian per set with standard deviation
        ``(sigma_lower + sigma_upper) / 2``.

    Notes
    -----
    The defaults, for five sets (centre spacing h = 0.5):

    * Two neighbouring Gaussians of standard deviation sigma cross at h / 2 with grade
      exp(-h^2 / (8 sigma^2)); a crossing at 0.5 needs sigma = h / (2 sqrt(2 ln 2)) = 0.212.
      ``sigma_upper = 0.25`` and ``sigma_lower = 0.15`` bracket it: the upper functions cross
      at 0.61, the lower ones at 0.25, and the type-1 mean sigma = 0.2 at 0.46. The footprint
      of uncertainty is thus wide enough to make the type-2 sets differ visibly from type-1
      ones, while the lower sets still cover the interval without gaps.
    * ``e_scale = 0.05`` rad (2.9 deg) and ``de_scale = 0.5`` rad/s are our choice; the paper
      gives no scaling factors. They put the fuzzy system's resolution where the controller
      works (errors of a few degrees during a fault transient); beyond them the inputs are
      clipped, the basis stays constant, and the robust term u_r (eq. 25) takes over.

    The mapping to pyit2fls's ``IT2FS_Gaussian_UncertStd(domain, [centre, std_center,
    std_spread, height])`` is exact: pyit2fls uses ``std_center - std_spread / 2`` for the lower
    and ``std_center + std_spread / 2`` for the upper membership function, so
    ``std_center = (sigma_lower + sigma_upper) / 2``, ``std_spread = sigma_upper -
    sigma_lower`` and ``height = 1``.
    """

    n_sets: int = 5
    sigma_lower: float = 0.15
    sigma_upper: float = 0.25
    e_scale: float = 0.05  # rad
    de_scale: float = 0.5  # rad/s
    type_reduction: TypeReduction = "bmm"

    def __post_init__(self) -> None:
        if self.n_sets < 2:
            raise ValueError(f"n_sets must be at least 2, got {self.n_sets}")
        if not 0.0 < self.sigma_lower <= self.sigma_upper:
            raise ValueError(
                "need 0 < sigma_lower <= sigma_upper, got "
                f"sigma_lower={self.sigma_lower}, sigma_upper={self.sigma_upper}"
            )
        half_spacing = 1.0 / (self.n_sets - 1)
        if half_spacing**2 / (2.0 * self.sigma_lower**2) > _MAX_EXPONENT:
            raise ValueError(
                f"sigma_lower={self.sigma_lower} is too narrow for {self.n_sets} sets: the "
                "lower grades between two centres would underflow"
            )
        if not (0.0 < self.e_scale < np.inf and 0.0 < self.de_scale < np.inf):
            raise ValueError(
                "e_scale and de_scale must be positive and finite, got "
                f"{self.e_scale}, {self.de_scale}"
            )
        if self.type_reduction not in get_args(TypeReduction):
            raise ValueError(
                f"type_reduction must be one of {get_args(TypeReduction)}, "
                f"got {self.type_reduction!r}"
            )

    @property
    def n_rules(self) -> int:
        """Number of rules, ``n_sets**2`` (the full grid of the two inputs)."""
        return self.n_sets**2

    @property
    def centres(self) -> FloatArray:
        """Centres of the sets on the normalised interval, shape ``(n_sets,)``."""
        return np.linspace(-1.0, 1.0, self.n_sets)


class FuzzyBasis:
    """Basis functions W(e, e') of the fuzzy approximator u_hat = W^T Theta, eq. (19)-(23).

    Parameters
    ----------
    config : FuzzyBasisConfig, optional
        Fuzzy-system settings; the defaults are the paper's five sets per input with our
        widths, scaling and the BMM type reduction.

    Examples
    --------
    >>> basis = FuzzyBasis()
    >>> W = basis([0.01, -0.02, 0.0], [0.1, 0.0, -0.3])  # three joints
    >>> W.shape
    (3, 25)
    >>> bool(np.allclose(W.sum(axis=-1), 1.0))
    True
    >>> u_hat = np.einsum("jr,jr->j", W, np.ones((3, 25)))  # eq. (19)
    """

    def __init__(self, config: FuzzyBasisConfig | None = None) -> None:
        self.config = config if config is not None else FuzzyBasisConfig()
        cfg = self.config
        self.n_rules = cfg.n_rules
        if cfg.type_reduction == "type1":
            sigmas = np.array([0.5 * (cfg.sigma_lower + cfg.sigma_upper)])
        else:
            sigmas = np.array([cfg.sigma_lower, cfg.sigma_upper])
        # Internal layout: (function, input, batch, set), function 0 the lower and -1 the upper
        # membership function, input 0 e and 1 e'. The scaling to [-1, 1] is folded into the
        # centres and widths, so that (x / scale - c)^2 / (2 sigma^2) is computed as
        # (x - c scale)^2 / (2 sigma^2 scale^2) on the clipped physical input x.
        scale = np.array([cfg.e_scale, cfg.de_scale])
        #: Set centres in physical units, shape (input, set): ``c * scale``.
        self.scaled_centres = scale[:, None] * cfg.centres
        #: ``-1 / (2 sigma^2 scale^2)`` per membership function and input, shape (function, input).
        self.neg_inv_two_var = -0.5 / np.outer(sigmas**2, scale**2)
        self._half_range = scale[:, None, None]
        self._centres = self.scaled_centres[:, None, :]
        self._neg_inv_two_var = self.neg_inv_two_var[:, :, None, None]
        self._inv_n_functions = 1.0 / sigmas.size

    def normalise(self, e: ArrayLike, de: ArrayLike) -> FloatArray:
        """Scale and clip the physical inputs to the normalised interval [-1, 1].

        Parameters
        ----------
        e : array_like, shape (...)
            Tracking error e_1, rad.
        de : array_like, shape (...)
            Its derivative e_1', rad/s; same shape as ``e``.

        Returns
        -------
        ndarray, shape (..., 2)
            ``[e, e']`` clipped to ``[-e_scale, e_scale]`` and ``[-de_scale, de_scale]`` and
            divided by the scales. Infinite inputs map to the edges.

        Raises
        ------
        ValueError
            If ``e`` or ``de`` contains NaN.
        """
        x, shape = self._clipped(e, de)
        return np.moveaxis(x[..., 0] / self._half_range[..., 0], 0, -1).reshape(shape + (2,))

    def _clipped(self, e: ArrayLike, de: ArrayLike) -> tuple[FloatArray, tuple[int, ...]]:
        """Physical inputs clipped to the scales, shape ``(input, batch, 1)``, and the batch
        shape."""
        x = np.array((e, de), dtype=float)
        shape = x.shape[1:]
        x = x.reshape(2, -1, 1)
        if np.isnan(x).any():
            name = "e" if np.isnan(x[0]).any() else "de"
            raise ValueError(f"fuzzy input {name} contains NaN")
        # Clip before any scaling, so that huge inputs cannot overflow.
        return np.minimum(np.maximum(x, -self._half_range), self._half_range), shape

    def _grades(self, e: ArrayLike, de: ArrayLike) -> tuple[FloatArray, tuple[int, ...]]:
        """Membership grades, shape ``(function, input, batch, set)``, and the batch shape."""
        x, shape = self._clipped(e, de)
        d = x - self._centres
        d *= d
        return np.exp(d * self._neg_inv_two_var), shape

    def memberships(self, e: ArrayLike, de: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Lower and upper membership grades of both inputs in every set.

        Parameters
        ----------
        e, de : array_like, shape (...)
            Tracking error (rad) and its derivative (rad/s).

        Returns
        -------
        lower, upper : ndarray, shape (..., 2, n_sets)
            Grades exp(-(x - c)^2 / (2 sigma^2)) of the normalised inputs x with sigma_lower
            and sigma_upper; axis -2 is the input (0: e, 1: e'). For ``"type1"`` both are the
            type-1 grades.
        """
        g, shape = self._grades(e, de)
        n_sets = self.config.n_sets
        lower, upper = (
            np.moveaxis(g[s], 1, 0).reshape(shape + (2, n_sets)) for s in (0, -1)
        )
        return lower, upper

    def firing(self, e: ArrayLike, de: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Lower and upper firing strengths of the rules (product t-norm).

        Parameters
        ----------
        e, de : array_like, shape (...)
            Tracking error (rad) and its derivative (rad/s).

        Returns
        -------
        f_lower, f_upper : ndarray, shape (..., n_rules)
            ``f[i * n_sets + k] = mu_i(e) mu_k(e')`` with the lower, respectively upper,
            membership grades.
        """
        g, shape = self._grades(e, de)
        f = self._rule_products(g)
        return f[0].reshape(shape + (self.n_rules,)), f[-1].reshape(shape + (self.n_rules,))

    def _rule_products(self, g: FloatArray) -> FloatArray:
        """Products ``g[s, 0, b, i] * g[s, 1, b, k]`` over the rule grid, shape
        ``(function, batch, n_rules)``."""
        f = g[:, 0, :, :, None] * g[:, 1, :, None, :]
        return f.reshape(f.shape[:2] + (self.n_rules,))

    def __call__(
        self, e: ArrayLike, de: ArrayLike, theta: ArrayLike | None = None
    ) -> FloatArray:
        """Basis vector W(e, e') of eq. (19)-(23).

        Parameters
        ----------
        e : array_like, shape (...)
            Tracking error e_1, rad (one entry per joint for the controller).
        de : array_like, shape (...)
            Its derivative e_1', rad/s; same shape as ``e``.
        theta : array_like, shape (..., n_rules), optional
            Consequent parameters Theta. Required by ``"karnik-mendel"``, whose basis depends
            on them; the other type reductions do not use it.

        Returns
        -------
        ndarray, shape (..., n_rules)
            Non-negative basis vector summing to one, so that u_hat = W^T Theta.

        Raises
        ------
        ValueError
            If an input contains NaN, or ``theta`` is missing in ``"karnik-mendel"`` mode.
        """
        g, shape = self._grades(e, de)
        mode = self.config.type_reduction
        if mode == "bmm" or mode == "type1":
            # Separable normalisation, f / sum f = (mu_1 / sum mu_1) outer (mu_2 / sum mu_2),
            # and the mean over lower and upper (eq. 20) as one matrix product per batch entry.
            g /= np.add.reduce(g, axis=-1, keepdims=True)
            w = np.matmul(g[:, 0].transpose(1, 2, 0), g[:, 1].transpose(1, 0, 2))
            w *= self._inv_n_functions
            return w.reshape(shape + (self.n_rules,))
        f = self._rule_products(g)
        if mode == "nie-tan":
            w = f[0] + f[1]
            w /= np.add.reduce(w, axis=-1, keepdims=True)
            return w.reshape(shape + (self.n_rules,))
        if theta is None:
            raise ValueError("the karnik-mendel basis needs theta")
        n = self.n_rules
        w_left, w_right = karnik_mendel_bases(
            f[0].reshape(shape + (n,)), f[1].reshape(shape + (n,)), theta
        )
        return 0.5 * (w_left + w_right)


def karnik_mendel_bases(
    f_lower: ArrayLike, f_upper: ArrayLike, theta: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Switch-point bases of the Karnik-Mendel centroid of an interval TSK system.

    With rule outputs Theta and firing intervals [f_l, f_u], the KM type reduction gives

        y_l = min over f in [f_l, f_u] of f^T Theta / sum f,
        y_r = max over f in [f_l, f_u] of f^T Theta / sum f,

    attained at a switch point: for y_l, the rules with the smallest Theta fire at f_u and the
    others at f_l; for y_r the other way round. This function returns the normalised firing
    vectors at the optimal switch points, so that ``w_left @ theta = y_l`` and
    ``w_right @ theta = y_r``.

    Parameters
    ----------
    f_lower, f_upper : array_like, shape (..., n_rules)
        Lower and upper firing strengths, ``0 <= f_lower <= f_upper``, ``sum f_lower > 0``.
    theta : array_like, shape (..., n_rules)
        Rule consequents; broadcast against the firing strengths.

    Returns
    -------
    w_left, w_right : ndarray, shape (..., n_rules)
        Non-negative, each summing to one over the rules.

    Raises
    ------
    ValueError
        If ``theta`` contains NaN.

    Notes
    -----
    Instead of the iterative KM search, all n_rules + 1 switch points are evaluated at once
    from cumulative sums over the rules sorted by Theta, and the best is taken. This is the
    same optimum the KM iteration converges to, with no data-dependent loop. Where Theta has
    ties (e.g. Theta = 0 at start-up), several switch points give the same y_l or y_r and the
    first one is returned; W^T Theta does not depend on the choice.
    """
    theta = np.asarray(theta, dtype=float)
    if np.isnan(theta).any():
        raise ValueError("theta contains NaN")
    f_lower, f_upper, theta = np.broadcast_arrays(
        np.asarray(f_lower, dtype=float), np.asarray(f_upper, dtype=float), theta
    )
    order = np.argsort(theta, axis=-1, kind="stable")
    t = np.take_along_axis(theta, order, axis=-1)
    fl = np.take_along_axis(f_lower, order, axis=-1)
    fu = np.take_along_axis(f_upper, order, axis=-1)

    def prefix(a: FloatArray) -> FloatArray:
        # sum over the first k sorted rules, k = 0..n_rules
        return np.concatenate((np.zeros(a.shape[:-1] + (1,)), np.cumsum(a, axis=-1)), axis=-1)

    sl, su, sl_t, su_t = prefix(fl), prefix(fu), prefix(fl * t), prefix(fu * t)
    # The first k rules at f_u, the rest at f_l (left), and vice versa (right).
    y_left = (su_t + sl_t[..., -1:] - sl_t) / (su + sl[..., -1:] - sl)
    y_right = (sl_t + su_t[..., -1:] - su_t) / (sl + su[..., -1:] - su)
    rank = np.arange(t.shape[-1])
    k_left = np.argmin(y_left, axis=-1)[..., None]
    k_right = np.argmax(y_right, axis=-1)[..., None]
    inverse = np.argsort(order, axis=-1)
    w_left = np.take_along_axis(np.where(rank < k_left, fu, fl), inverse, axis=-1)
    w_right = np.take_along_axis(np.where(rank < k_right, fl, fu), inverse, axis=-1)
    return (
        w_left / w_left.sum(axis=-1, keepdims=True),
        w_right / w_right.sum(axis=-1, keepdims=True),
    )
