"""Paired tests of a Monte Carlo table: Friedman, Wilcoxon signed-rank against the best, Holm.

Pure functions of a column of the table, a matrix of shape ``(episodes, controllers)`` (every
controller ran the same scenarios, so the tests are paired). ``+inf`` marks an episode a
controller did not complete: worse than any completed run, tied with the other lost ones (the
ranking rule of :mod:`evaluate.reporting.summary`). A result that cannot be computed is None
with a note saying why; nothing raises on degenerate data. The intervals are in
:mod:`evaluate.scoring.bootstrap`; the reasoning in ``docs/evaluation.md``, "Statistics of a
Monte Carlo table".
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

from puma_env.typing import FloatArray


class TestResult(NamedTuple):
    """A test's statistic and p-value, or why there is none."""

    statistic: float | None
    p_value: float | None
    note: str = ""


class Comparison(NamedTuple):
    """One controller against the best of its column.

    Attributes
    ----------
    p_value : float or None
        Two-sided Wilcoxon signed-rank p-value; None if there is no test (``note``).
    p_value_holm : float or None
        ``p_value`` adjusted by Holm's step-down over the comparisons of the column.
    significant : bool
        The difference is significant at the level asked for.
    note : str
        Empty, or why there is no test or no significance mark.
    direction : str
        ``"better"`` or ``"worse"`` than the best row by the sign of the signed-rank sum
        (R+ - R-, the ranks of the paired differences ``row - best``: negative when the row's
        lower costs weigh more), ``""`` without a test.
    """

    p_value: float | None
    p_value_holm: float | None
    significant: bool
    note: str = ""
    direction: str = ""

    def mark(self) -> str:
        """``better*`` or ``worse*`` (significant, by :attr:`direction`), else ``n.s.``."""
        return f"{self.direction}*" if self.significant else "n.s."


def _paired_matrix(values: ArrayLike) -> FloatArray:
    """``values`` as a float matrix (episodes, controllers), checked: no NaN, no -inf."""
    x = np.asarray(values, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"values must be (episodes, controllers), got shape {x.shape}")
    if np.isnan(x).any() or (x == -np.inf).any():
        raise ValueError("values must be numbers or +inf (a run that did not complete)")
    return x


def friedman(values: ArrayLike) -> TestResult:
    """Friedman's test that all controllers perform alike, episodes as blocks.

    ``scipy.stats.friedmanchisquare`` (tie-corrected, chi-square approximation, which scipy
    calls reliable for more than 10 episodes).

    Parameters
    ----------
    values : array_like, shape (n_episodes, n_controllers)
        Lower is better; ``+inf`` for an episode the controller did not complete.

    Returns
    -------
    TestResult
        No test (``None``) with fewer than 3 controllers or 2 episodes, or when every
        controller ties with every other in every episode.
    """
    x = _paired_matrix(values)
    n, k = x.shape
    if k < 3:
        return TestResult(None, None, f"needs at least 3 controllers, got {k}")
    if n < 2:
        return TestResult(None, None, "needs at least 2 episodes")
    if (x == x[:, :1]).all():
        return TestResult(None, None, "every controller ties in every episode")
    result = stats.friedmanchisquare(*x.T)
    return TestResult(float(result.statistic), float(result.pvalue))


def holm(p_values: ArrayLike) -> FloatArray:
    """Holm's step-down adjusted p-values (Holm 1979), in the order given.

    With the ``m`` p-values sorted, ``p_(1) <= ... <= p_(m)``, the adjusted value of the
    ``i``-th is ``max_{j <= i} min(1, (m - j + 1) p_(j))``; rejecting where it is below
    ``alpha`` controls the family-wise error rate at ``alpha``.

    Parameters
    ----------
    p_values : array_like, 1-D

    Returns
    -------
    numpy.ndarray

    Examples
    --------
    >>> holm([0.01, 0.04, 0.03, 0.005]).tolist()
    [0.03, 0.06, 0.06, 0.02]
    """
    p = np.asarray(p_values, dtype=float)
    if p.ndim != 1 or np.isnan(p).any() or (p < 0.0).any() or (p > 1.0).any():
        raise ValueError("p_values must be a 1-D array of numbers in [0, 1]")
    order = np.argsort(p, kind="stable")
    scaled = (p.size - np.arange(p.size)) * p[order]
    adjusted = np.empty_like(p)
    adjusted[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return adjusted


WILCOXON_EXACT_MAX = 50
"""Up to this many non-zero differences without ties the Wilcoxon p-value is exact."""


def _signed_rank_p(difference: FloatArray) -> TestResult:
    """Two-sided Wilcoxon signed-rank test of paired differences (``+-inf`` allowed).

    Exact without ties up to :data:`WILCOXON_EXACT_MAX` differences, else the tie-corrected
    normal approximation (scipy's exact test is wrong with ties, and its exhaustive
    permutations take seconds a test).
    """
    nonzero = difference[difference != 0.0]
    if nonzero.size == 0:
        return TestResult(None, None, "equal to the best in every episode")
    ties = np.unique(np.abs(nonzero)).size < nonzero.size
    method = "exact" if nonzero.size <= WILCOXON_EXACT_MAX and not ties else "asymptotic"
    result = stats.wilcoxon(nonzero, zero_method="wilcox", method=method)
    return TestResult(float(result.statistic), float(result.pvalue))


def _direction(difference: FloatArray) -> str:
    """``"worse"`` when the signed-rank sum R+ - R- of ``difference`` (row - best) is
    positive, ``"better"`` when negative, ``""`` when zero."""
    nonzero = difference[difference != 0.0]
    ranks = stats.rankdata(np.abs(nonzero))  # +-inf rank last, as the test ranks them
    balance = ranks[nonzero > 0.0].sum() - ranks[nonzero < 0.0].sum()
    return "worse" if balance > 0.0 else "better" if balance < 0.0 else ""


def wilcoxon_holm(values: ArrayLike, best: int, alpha: float = 0.05) -> list[Comparison]:
    """Each controller against ``best``: Wilcoxon signed-rank tests, Holm-corrected.

    The paired difference of an episode is ``values[:, c] - values[:, best]``, 0 where neither
    completed it (both ``+inf``); zero differences are dropped (``zero_method="wilcox"``); the
    p-value is exact for up to :data:`WILCOXON_EXACT_MAX` differences without ties, else from
    the tie-corrected normal approximation (``scipy.stats.wilcoxon``, ``method="exact"`` or
    ``"asymptotic"``). Holm's correction runs over the controllers that have a test.

    Parameters
    ----------
    values : array_like, shape (n_episodes, n_controllers)
        Lower is better; ``+inf`` for an episode the controller did not complete.
    best : int
        Column of the reference controller.
    alpha : float
        Significance level of the adjusted p-values.

    Returns
    -------
    list of Comparison
        One per controller; no test for the best itself, with a single episode, or for a
        controller equal to the best in every episode.
    """
    x = _paired_matrix(values)
    if not 0 <= best < x.shape[1]:
        raise ValueError(f"best must be a column of values, got {best}")
    tests: list[TestResult] = []
    directions: list[str] = []
    for c in range(x.shape[1]):
        directions.append("")
        if c == best:
            tests.append(TestResult(None, None, "the best"))
            continue
        if x.shape[0] < 2:
            tests.append(TestResult(None, None, "needs at least 2 episodes"))
            continue
        both_out = np.isinf(x[:, c]) & np.isinf(x[:, best])
        difference = np.where(both_out, 0.0, x[:, c] - np.where(both_out, 0.0, x[:, best]))
        tests.append(_signed_rank_p(difference))  # (inf - inf would be NaN: both_out is 0)
        directions[c] = _direction(difference) if tests[-1].p_value is not None else ""
    tested = [c for c, t in enumerate(tests) if t.p_value is not None]
    adjusted = dict(zip(tested, holm([tests[c].p_value for c in tested])))
    return [Comparison(t.p_value, None, False, t.note) if c not in adjusted else
            Comparison(t.p_value, float(adjusted[c]), bool(adjusted[c] < alpha),
                       direction=directions[c])
            for c, t in enumerate(tests)]


def compare_to_best(values: ArrayLike, best: int,
                    alpha: float = 0.05) -> tuple[TestResult, list[Comparison]]:
    """The tests of one column: Friedman, then Wilcoxon against the best, Holm-corrected.

    A difference is marked significant only if its Holm-adjusted p-value is below ``alpha``
    and, with three controllers or more, the Friedman test rejects at ``alpha`` too. The best
    is chosen from the same data, which makes the comparisons against it too eager under the
    hypothesis that all controllers are alike; the Friedman test, which does not depend on
    that choice, protects them (with two controllers the two-sided test is symmetric and needs
    no protection).

    Parameters
    ----------
    values : array_like, shape (n_episodes, n_controllers)
        Lower is better; ``+inf`` for an episode the controller did not complete.
    best : int
        Column of the best controller (the best mean rank).
    alpha : float
        Significance level.

    Returns
    -------
    (TestResult, list of Comparison)
        The Friedman test and one comparison per controller.
    """
    omnibus = friedman(values)
    comparisons = wilcoxon_holm(values, best, alpha)
    if len(comparisons) < 3 or (omnibus.p_value is not None and omnibus.p_value < alpha):
        return omnibus, comparisons
    why = (f"Friedman p = {omnibus.p_value:.2g} >= {alpha:g}" if omnibus.p_value is not None
           else f"Friedman test n/a: {omnibus.note}")
    return omnibus, [c._replace(significant=False, note=c.note or f"not marked: {why}")
                     for c in comparisons]


__all__ = ["Comparison", "TestResult", "compare_to_best", "friedman", "holm", "wilcoxon_holm"]
