"""What a tuning run may claim: the spread of the tuned scores over study seeds, and verdicts
between controllers that hold for every study seed.

One study seed gives one training set, one validation set and one sampler stream; another
gives other tuned gains, and a ranking that one seed shows may not survive it. So a verdict
between two controllers is stated only where the tuned gains of *every* study seed show it on
the test set (:func:`pair_verdicts`): for each seed, a Wilcoxon signed-rank test of the paired
per-episode costs of the two controllers' tuned gains (a lost episode ranks after every
completed one), Holm-corrected over the pairs of that seed, the direction being the sign of the
signed-rank sum (:class:`evaluate.scoring.significance.Comparison`). Where the seeds disagree,
or one is not significant, the verdict is a tie within tuning noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from evaluate.scoring import significance
from evaluate.scoring.cost import geometric_mean
from evaluate.studies.tuning.selection import ResultTable, row_name

__all__ = ["TIE", "PairVerdict", "pair_verdicts", "seed_scores"]

#: The verdict where the study seeds do not all show the same significant difference.
TIE = "tie within tuning noise"


def _columns(table: ResultTable, controller: str, seeds: Sequence[int]) -> list[int]:
    return [table.rows.index(row_name(controller, k, seed)) for k, seed in enumerate(seeds)]


def seed_scores(table: ResultTable, controller: str, seeds: Sequence[int]) -> list[float]:
    """The geometric mean cost on ``table`` of the tuned gains of every study seed."""
    return [geometric_mean(table.costs[:, c]) for c in _columns(table, controller, seeds)]


@dataclass(frozen=True)
class PairVerdict:
    """Two controllers' tuned gains compared on one test table, seed by seed.

    Attributes
    ----------
    first, second : str
        The controllers.
    marks : tuple of str
        Per study seed, how ``second`` compares with ``first``: ``"better*"``, ``"worse*"``
        or ``"n.s."`` (Holm-corrected over the pairs of that seed).
    winner : str or None
        The controller every study seed finds significantly better, or None (a tie).
    """

    first: str
    second: str
    marks: tuple[str, ...]
    winner: str | None

    @property
    def verdict(self) -> str:
        """``"<winner> better"``, or :data:`TIE`."""
        return TIE if self.winner is None else f"{self.winner} better"


def pair_verdicts(table: ResultTable, controllers: Sequence[str], seeds: Sequence[int],
                  alpha: float = 0.05) -> list[PairVerdict]:
    """Every pair of ``controllers`` on ``table``: the per-seed marks and the verdict that
    holds for every study seed (module docstring)."""
    ranked = np.where(table.completed, table.costs, np.inf)
    columns = {c: _columns(table, c, seeds) for c in controllers}
    pairs = list(combinations(controllers, 2))
    marks: dict[tuple[str, str], list[str]] = {pair: [] for pair in pairs}
    for k in range(len(seeds)):
        tests = []
        for first, second in pairs:
            paired = ranked[:, [columns[first][k], columns[second][k]]]
            tests.append(significance.wilcoxon_holm(paired, best=0)[1])
        tested = [i for i, t in enumerate(tests) if t.p_value is not None]
        adjusted = dict(zip(tested, significance.holm([tests[i].p_value for i in tested])))
        for i, pair in enumerate(pairs):
            significant = i in adjusted and adjusted[i] < alpha
            marks[pair].append(f"{tests[i].direction}*" if significant else "n.s.")
    verdicts = []
    for first, second in pairs:
        seen = set(marks[first, second])
        winner = second if seen == {"better*"} else first if seen == {"worse*"} else None
        verdicts.append(PairVerdict(first, second, tuple(marks[first, second]), winner))
    return verdicts
