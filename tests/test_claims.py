"""Every ranking claim of the prose is bound to a results file (issue 31).

README.md and docs/*.md rank controllers, gain sets and learned agents in sentences ("X is
third, behind A and B", "X scores best", "X beats Y"). The generated blocks
(``<!-- NAME:begin -->`` ... ``<!-- NAME:end -->``) are written from the results files by
tools and checked elsewhere; this file checks the hand-written rest:

* :func:`test_every_ranking_line_is_a_claim_or_methodology` finds every line outside generated
  blocks and code fences that uses ranking vocabulary (:data:`RANKING`) and requires it to be
  covered by the quote of a registered claim (:data:`CLAIMS`), or to be methodology (one of
  :data:`METHODOLOGY`: how ranks are computed, not how entries rank);
* :func:`test_claim` checks, per claim, that its quote is in its document and that the results
  files still say what it says (or, for a claim on a few short episodes no results file holds,
  that running them again does), so that a change of a ranking fails here until the prose
  follows.
"""

from __future__ import annotations

import functools
import json
import math
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import pytest

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
MODELS = ROOT / "agents" / "models"
DOCUMENTS = ("README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md")))

#: Ranking vocabulary: a line using it states a rank, a best or a comparison, or is methodology.
RANKING = re.compile(
    r"\b(rank(s|ed|ing)?|best|beat(s|en)?|wins?|won|winners?|outperform\w*|strongest|weakest"
    r"|worst|leads?|(better|worse) than|ahead of|behind|(first|second|third) place)\b",
    re.IGNORECASE)

#: Phrases that make a ranking line methodology (how ranks, bests and tests are defined, or a
#: word of the vocabulary used in another sense), not a claim about entries.
METHODOLOGY = (
    # statistics and the ranking rule (docs/evaluation.md, docs/tuning.md, docs/leaderboard.md)
    "signed-rank", "mean rank over the episodes", "mean *rank* over the episodes",
    "ranking rule", "ranked per column", "rank orders the scores", "share the rank",
    "the column's best", "ranked best need not", "ranks within episodes", "are ranked (midranks",
    "the best of a", "rank-1 controller", "several share rank 1", "value of the best",
    "ranks the zeros", "for the best itself", "equal to the best", "the best is chosen",
    "happens to rank first", "weighs the sizes", "ranked below the best", "ranks give the",
    "as the worst value", "the best run's median", "the table's best", "compare_to_best",
    "the best mean rank of the column", "best value", "ranked 1.", "a family's best score is bold",
    # JSON and CSV field names
    "`best = true`", "`rank`", "`best`", "entries[0].rank", "rank, episode_rank, best",
    '"rank", "episode_rank", "best"', "best first:",
    "the `vs best` column", "rows are ranked by score",
    "comparison with the best",
    "a lost episode ranks", "ranks after every", "a diverged run ranks last",
    "the bold marks the best", "ranks the controllers by one score", "lists, per family, the best",
    "sentence on the rank of", "ranks in the board", "controller's ranks.",
    "a ranking of hand-set gains", "worse than any completed run",
    # tuning and training procedure: which trial or checkpoint is kept
    "the best trial", "best feasible training trial", "5 best feasible trials",
    "never worse than the defaults", "its winner may", "the best is kept as",
    "best mean return over three", "best validation return;", "the worst completed episodes",
    # numerics, hardware and other senses of the words
    "the worst difference measured", "triad, best", "best of 5 runs", "the best triad",
    "leaves it behind", "left behind", "1 ms behind", "25 % above the worst",
    "not tuned to win", "tracks worse than the ideal controller", "how the laws rank",
    # the question of the ftc-v2 RL study (docs/rl.md), not an answer
    "does a learned residual beat",
)


# --- documents --------------------------------------------------------------------------------


def normalise(text: str) -> str:
    """The text with bold markers dropped and whitespace collapsed, for quote matching."""
    return " ".join(text.replace("**", "").split())


@functools.cache
def lines(doc: str) -> tuple[str, ...]:
    """The lines of a document, relative to the repository."""
    return tuple((ROOT / doc).read_text(encoding="utf-8").splitlines())


def prose_lines(doc: str) -> Iterator[tuple[int, str]]:
    """(line number, line) of the lines outside generated blocks and code fences."""
    block, fence = None, False
    for number, line in enumerate(lines(doc), 1):
        marker = re.match(r"\s*<!--\s*([\w.-]+):(begin|end)\s*-->", line)
        if marker:
            block = marker.group(1) if marker.group(2) == "begin" else None
        elif line.lstrip().startswith(("```", "~~~")):
            fence = not fence
        elif block is None and not fence:
            yield number, line


def quote_lines(doc: str, quote: str) -> set[int]:
    """The numbers of the lines that the (whitespace-normalised) quote spans in ``doc``."""
    text, line_of = "", []
    for number, line in enumerate(lines(doc), 1):
        words = normalise(line)
        if words:
            text += (" " if text else "") + words
            line_of += [number] * (len(words) + 1)
    wanted, covered, start = normalise(quote), set(), text.find(normalise(quote))
    while start >= 0:
        covered.update(line_of[start:start + len(wanted)])
        start = text.find(wanted, start + 1)
    return covered


def block(doc: str, name: str) -> list[str]:
    """The lines of the generated block ``name`` of ``doc``."""
    text = lines(doc)
    begin = text.index(f"<!-- {name}:begin -->")
    return list(text[begin + 1:text.index(f"<!-- {name}:end -->", begin)])


def markdown_table(text: list[str], title: str) -> list[list[str]]:
    """The body rows (cells stripped) of the first table after the line starting ``title``."""
    start = next(i for i, line in enumerate(text) if line.startswith(title))
    rows = []
    for line in text[start + 1:]:
        if line.startswith("|"):
            rows.append([cell.strip() for cell in line.strip().strip("|").split("|")])
        elif rows:
            break
    return [row for row in rows[1:] if not set(row[0]) <= set("-: ")]


# --- results files ------------------------------------------------------------------------------


@functools.cache
def results(path: str) -> Any:
    """A JSON results file, its path relative to docs/results, parsed once."""
    return json.loads((RESULTS / path).read_text(encoding="utf-8"))


ALL_METRICS = ("iae", "ise", "iate", "isv")
TRACKING = ("iae", "ise", "iate")
#: The tracking columns as :func:`significant` names them, in :func:`cells` order.
TRACKING_COLUMNS = tuple(f"{m} j{j}" for m in TRACKING for j in (1, 2, 3))


def cells(table: str, controller: str, metrics: tuple[str, ...]) -> list[dict[str, Any]]:
    """The cells (one per metric and joint) of ``controller`` in a puma-eval JSON table."""
    row = next(c for c in results(table)["controllers"] if c["name"] == controller)
    return [dict(cell, metric=m) for m in metrics for cell in row["metrics"][m]]


def mean_rank(table: str, controller: str, metrics: tuple[str, ...] = ALL_METRICS) -> float:
    """The mean of a controller's column ranks, as puma-eval's rank sentence computes it."""
    ranks = [cell["rank"] for cell in cells(table, controller, metrics)]
    return sum(ranks) / len(ranks)


def order(table: str, metrics: tuple[str, ...] = ALL_METRICS) -> list[str]:
    """The controllers of a table, best mean rank first."""
    names = [c["name"] for c in results(table)["controllers"]]
    return sorted(names, key=lambda name: mean_rank(table, name, metrics))


def significant(table: str, controller: str) -> set[str]:
    """The tracking columns ("iae j1", ...) where a controller is significantly worse."""
    return {f"{c['metric']} j{c['joint']}" for c in cells(table, controller, TRACKING)
            if c["significant_vs_best"]}


def board(suite: str) -> list[dict[str, Any]]:
    """The entries of a shipped leaderboard, best first."""
    return results(f"leaderboard/{suite}.json")["entries"]


def entry(suite: str, controller: str, gains: str = "default") -> dict[str, Any]:
    """The leaderboard row of a controller (registry name) with a gain set."""
    return next(e for e in board(suite) if (e["controller"], e["gains"]) == (controller, gains))


def key(row: dict[str, Any]) -> tuple[str, str]:
    """A leaderboard row's (controller, gains)."""
    return row["controller"], row["gains"]


def family_best(suite: str, family: str, n: int = 3) -> list[tuple[str, str]]:
    """The ``n`` best rows of a family, as the findings block orders them."""
    rows = sorted(board(suite), key=lambda e: (e["families"][family]["score"], e["rank"]))
    return [key(row) for row in rows[:n]]


def wins_against_best(suite: str, row: dict[str, Any]) -> int:
    """The episodes in which a row costs less than the board's best row."""
    best = {episode["index"]: episode["cost"] for episode in board(suite)[0]["episodes"]}
    return sum(episode["cost"] < best[episode["index"]] for episode in row["episodes"])


Pairs = dict[frozenset[str], tuple[str, str]]


def verdicts(doc: str, name: str) -> dict[str, Pairs]:
    """The tuning verdicts of a generated block: per condition ("Noise-free", "Encoder
    noise"), per pair of controllers, the verdict on test set A and on test set B."""
    text = block(doc, name)
    text = text[next(i for i, line in enumerate(text) if "Verdicts between tuned" in line):]
    return {condition: {frozenset(row[:2]): (row[3], row[5])
                        for row in markdown_table(text, f"*{condition}:*")}
            for condition in ("Noise-free", "Encoder noise")}


def better(pairs: Pairs, first: str, second: str, test: int = 0) -> str:
    """Which of two controllers the verdict on test A (0) or B (1) finds better, or "tie"."""
    verdict = pairs[frozenset((first, second))][test]
    return verdict.removesuffix(" better") if verdict.endswith(" better") else "tie"


# --- claims -------------------------------------------------------------------------------------


class Claim(NamedTuple):
    """A sentence of ``doc`` (``quote``, whitespace-normalised) and the check that holds it."""

    doc: str
    quote: str
    check: Callable[[], None]


def paper_fourth() -> None:
    assert order("table.json")[:4] == ["dob", "pid_smc", "pid", "aft2ftsmc"]


def paper_no_win() -> None:
    assert order("table.json")[0] != "aft2ftsmc"
    mine = cells("table.json", "aft2ftsmc", ALL_METRICS)
    for rival in ("dob", "pid_smc", "pid"):
        beaten = sum(theirs["rank"] < ours["rank"]
                     for theirs, ours in zip(cells("table.json", rival, ALL_METRICS), mine))
        assert beaten >= len(mine) - 2, rival  # "almost every column"
    assert all(c["rank"] == 1 for c in cells("table.json", "dob", TRACKING))


def paper_ahead_of_ctc_nftsmc() -> None:
    assert order("table.json").index("aft2ftsmc") == 3
    assert order("table.json")[-1] == "ctc_ff"
    mine = cells("table.json", "aft2ftsmc", TRACKING)
    for rival in ("ctc", "nftsmc"):
        assert all(ours["rank"] < theirs["rank"]
                   for ours, theirs in zip(mine, cells("table.json", rival, TRACKING))), rival


def montecarlo_winner() -> None:
    assert order("table.json")[:2] == ["dob", "pid_smc"]
    table = "montecarlo/table.json"
    assert order(table)[:4] == ["dob", "pid_smc", "aft2ftsmc", "pid"]
    assert [round(mean_rank(table, name), 2) for name in ("dob", "pid_smc")] == [1.58, 2.00]
    assert all(c["n_diverged"] == 0 for c in results(table)["controllers"])


def first_by_joint(table: str) -> None:
    """PID-SMC first in the tracking columns of joints 1 and 2, DOB in those of joint 3."""
    for name, joints in (("pid_smc", (1, 2)), ("dob", (3,))):
        firsts = {column for column, c in zip(TRACKING_COLUMNS, cells(table, name, TRACKING))
                  if c["rank"] == 1}
        assert firsts == {column for column in TRACKING_COLUMNS
                          if int(column[-1]) in joints}, name


def montecarlo_columns() -> None:
    table = "montecarlo/table.json"
    first_by_joint(table)
    for name in ("ctc", "ctc_ff", "nftsmc", "sac"):
        assert len(significant(table, name)) == 9, name
    assert significant(table, "pid") == {"iae j1", "iae j3", "iate j3"}
    assert significant(table, "aft2ftsmc") == {"iae j1", "ise j1"}
    assert significant(table, "dob") == {"iae j1", "iae j2"}


def montecarlo_1000() -> None:
    table = "montecarlo-1000/table.json"
    stated = {"dob": 1.50, "pid_smc": 2.00, "aft2ftsmc": 3.25, "pid": 3.75, "nftsmc": 5.67,
              "sac": 5.83, "ctc": 6.58, "ctc_ff": 7.42}
    assert order(table) == list(stated)
    assert {name: round(mean_rank(table, name), 2) for name in stated} == stated
    first_by_joint(table)
    assert significant(table, "pid_smc") == {c for c in TRACKING_COLUMNS if c.endswith("3")}
    assert significant(table, "dob") == {c for c in TRACKING_COLUMNS if not c.endswith("3")}
    assert all(len(significant(table, name)) == 9 for name in stated
               if name not in ("pid_smc", "dob"))
    diverged = {c["name"]: c["n_diverged"] for c in results(table)["controllers"]}
    assert (min(diverged.values()), max(diverged.values())) == (0, 8)
    assert diverged["sac"] == 0 and diverged["aft2ftsmc"] == 8
    assert {name for name, n in diverged.items() if n == 1} == {"ctc", "dob", "ctc_ff"}


def results_verdicts() -> None:
    table = verdicts("docs/results.md", "tuning-verdicts")
    others = ("CTC", "NFTSMC", "AFT2FTSMC", "DOB")
    assert all(better(table["Noise-free"], "PID-SMC", other) == "PID-SMC" for other in others)
    assert better(table["Noise-free"], "PID", "PID-SMC") == "tie"
    aft2ftsmc_vs_pid_dob_ctc_nftsmc(table)


def aft2ftsmc_vs_pid_dob_ctc_nftsmc(table: dict[str, Pairs]) -> None:
    """Tuned on ideal joints: AFT2FTSMC ties with PID and DOB, beats only CTC (NFTSMC on B)."""
    assert [better(table["Noise-free"], "AFT2FTSMC", x) for x in ("PID", "DOB", "CTC")] == [
        "tie", "tie", "AFT2FTSMC"]
    assert better(table["Noise-free"], "AFT2FTSMC", "NFTSMC") == "tie"
    assert better(table["Noise-free"], "AFT2FTSMC", "NFTSMC", test=1) == "AFT2FTSMC"
    assert better(table["Noise-free"], "AFT2FTSMC", "PID-SMC") == "PID-SMC"


def tuning_clean() -> None:
    table = verdicts("docs/tuning.md", "study-clean")
    for other in ("CTC", "NFTSMC", "AFT2FTSMC", "DOB"):
        assert better(table["Noise-free"], "PID-SMC", other) == "PID-SMC", other
    assert better(table["Noise-free"], "PID-SMC", "PID") == "tie"
    assert better(table["Noise-free"], "PID-SMC", "PID", test=1) == "PID-SMC"
    aft2ftsmc_vs_pid_dob_ctc_nftsmc(table)
    assert [better(table["Noise-free"], "DOB", x) for x in ("CTC", "NFTSMC")] == ["DOB", "DOB"]


def tuning_clean_with_noise() -> None:
    pairs = verdicts("docs/tuning.md", "study-clean")["Encoder noise"]
    found = [better(pairs, *pair) for pair in pairs]
    assert found.count("tie") > len(found) / 2
    for other in ("PID-SMC", "PID", "NFTSMC", "DOB"):
        assert better(pairs, other, "AFT2FTSMC") == other


def tuning_noisy() -> None:
    table = verdicts("docs/tuning.md", "study-noisy")
    for other in ("NFTSMC", "AFT2FTSMC"):
        assert better(table["Noise-free"], "PID-SMC", other) == "PID-SMC"
    noisy = {pair: better(table["Encoder noise"], *pair) for pair in table["Encoder noise"]}
    assert {pair for pair, winner in noisy.items() if winner != "tie"} == {
        frozenset(("AFT2FTSMC", "NFTSMC")), frozenset(("AFT2FTSMC", "CTC"))}
    assert noisy[frozenset(("AFT2FTSMC", "NFTSMC"))] == noisy[frozenset(("AFT2FTSMC", "CTC"))]
    assert noisy[frozenset(("AFT2FTSMC", "CTC"))] == "AFT2FTSMC"
    assert better(table["Noise-free"], "NFTSMC", "CTC") == "tie"  # held before issue 23


def tuning_robust() -> None:
    table = verdicts("docs/tuning.md", "study-robust")
    for other in ("CTC", "PID", "NFTSMC", "AFT2FTSMC"):
        assert better(table["Noise-free"], "PID-SMC", other) == "PID-SMC", other
    assert better(table["Noise-free"], "PID-SMC", "DOB") == "tie"
    for other, test in (("CTC", 0), ("PID", 1), ("NFTSMC", 0), ("AFT2FTSMC", 1)):
        assert better(table["Encoder noise"], "PID-SMC", other, test) == "PID-SMC", other


def aft2ftsmc_noisy_set() -> None:
    rows = markdown_table(block("docs/tuning.md", "study-noisy"),
                          "**Test set A, encoder noise")
    row = next(r for r in rows if r[:2] == ["AFT2FTSMC", "tuned"])
    assert row[4] == "7" and row[6] == "best"
    assert float(row[5]) == min(float(r[5]) for r in rows)


def fewest_lost_gain_set() -> None:
    classical = {"ctc", "pid", "pid_smc", "nftsmc", "aft2ftsmc", "dob"}
    lost = {gains: sum(entry("ftc-v1", name, gains)["lost"] for name in classical)
            for gains in ("default", "tuned", "tuned-noisy", "tuned-robust")}
    assert min(lost, key=lost.get) == "tuned-robust"


def v1_summary() -> None:
    v1_overall()
    assert family_best("ftc-v1", "lagged", 1) == [("pid", "tuned")]
    fewest_lost_gain_set()
    dob_above_aft2ftsmc_nftsmc_ctc()


def v1_overall() -> None:
    first, second = board("ftc-v1")[:2]
    assert key(first) == ("pid", "tuned") and key(second) == ("rl-ppo-pid_smc", "default")
    assert [first["rank"], second["rank"]] == [1, 2] and not second["vs_best"]["significant"]
    assert wins_against_best("ftc-v1", second) > len(second["episodes"]) / 2
    for family in ("lagged", "paper-lagged"):
        assert second["families"][family]["score"] > first["families"][family]["score"]


def v1_real_joints() -> None:
    fewest_lost_gain_set()
    for family in ("lagged", "paper-lagged"):
        for name, gains in family_best("ftc-v1", family):
            # DOB's tuned-robust set is its defaults: the findings block names the default row
            robust = entry("ftc-v1", name, "tuned-robust")["families"][family]
            assert (name, gains) == ("pid", "tuned") or robust == entry(
                "ftc-v1", name, gains)["families"][family], (family, name, gains)


def v1_paper_world() -> None:
    allowed = {("pid_smc", "tuned"), ("pid_smc", "tuned-noisy"), ("rl-ppo-pid_smc", "default")}
    extra = {"hard": {("dob", "tuned")}, "paper-noisy": {("aft2ftsmc", "tuned-noisy")}}
    for family in ("paper", "paper-noisy", "actuator-faults", "hard", "sensor-faults"):
        best = set(family_best("ftc-v1", family))
        assert best <= allowed | extra.get(family, set()), family
        assert extra.get(family, set()) <= best, family


def dob_above_aft2ftsmc_nftsmc_ctc() -> None:
    dob = entry("ftc-v1", "dob")
    assert dob["lost"] == 1
    rivals = [e for e in board("ftc-v1") if e["controller"] in ("aft2ftsmc", "nftsmc", "ctc")]
    assert all(dob["rank"] < e["rank"] for e in rivals)


def v1_aft2ftsmc() -> None:
    families = board("ftc-v1")[0]["families"]
    among = [f for f in families if any(n == "aft2ftsmc" for n, _ in family_best("ftc-v1", f))]
    assert among == ["paper-noisy"]
    assert ("aft2ftsmc", "tuned-noisy") in family_best("ftc-v1", "paper-noisy")
    rows = [e for e in board("ftc-v1") if e["controller"] == "aft2ftsmc"]
    assert min(rows, key=lambda e: e["score"])["gains"] == "tuned-robust"
    assert {key(e) for e in board("ftc-v1") if e["lost"] == 0} == {
        ("aft2ftsmc", "tuned-robust"), ("sac", "default")}


def v2_winners_of_v1() -> None:
    stated = {("pid", "tuned"): (16, 18), ("rl-ppo-pid_smc", "default"): (24, 25),
              ("pid_smc", "tuned-noisy"): (22, 23)}
    assert [key(e) for e in board("ftc-v1")[:3]] == list(stated)
    assert {k: (entry("ftc-v2", *k)["rank"], entry("ftc-v2", *k)["lost"]) for k in stated} == (
        stated)
    assert sum(f["episodes"] for f in board("ftc-v2")[0]["families"].values()) == 280


def v2_real_joints_lead() -> None:
    top = board("ftc-v2")[:3]
    assert [key(e) for e in top] == [("pid_smc", "tuned-robust"), ("aft2ftsmc", "tuned-robust"),
                                     ("pid", "tuned-robust")]
    assert [e["rank"] for e in top] == [1, 2, 3] and all(e["lost"] <= 1 for e in top)
    v1 = {key(e): e["rank"] for e in board("ftc-v1")}
    climb = {key(e): v1[key(e)] - e["rank"] for e in board("ftc-v2") if key(e) in v1}
    assert max(climb, key=climb.get) == ("aft2ftsmc", "tuned-robust")
    ranks = [entry(suite, "aft2ftsmc", gains)["rank"]
             for gains in ("tuned-robust", "default") for suite in ("ftc-v1", "ftc-v2")]
    assert ranks == [13, 2, 16, 11]


def v2_tuned_real() -> None:
    rows = {name: entry("ftc-v2", name, "tuned-real") for name in ("aft2ftsmc", "dob", "pid")}
    directions = {name: (row["vs_best"]["significant"], row["vs_best"]["direction"])
                  for name, row in rows.items()}
    assert directions == {"aft2ftsmc": (True, "better"), "dob": (True, "better"),
                          "pid": (True, "worse")}
    for name in ("aft2ftsmc", "dob"):
        assert wins_against_best("ftc-v2", rows[name]) > len(rows[name]["episodes"]) / 2
    assert all(7 <= row["families"]["lagged"]["lost"] <= 8 for row in rows.values())
    assert all(row["families"]["lagged"]["episodes"] == 32 for row in rows.values())
    pid_smc = entry("ftc-v2", "pid_smc", "tuned-real")
    assert pid_smc["config"] == entry("ftc-v2", "pid_smc")["config"]


def v2_friction_feedforward() -> None:
    n = len(board("ftc-v2"))
    for gains, stated in (("default", (0.68, 0.78)), ("tuned-real", (0.135, 0.144))):
        ff, ctc = entry("ftc-v2", "ctc_ff", gains), entry("ftc-v2", "ctc", gains)
        digits = 2 if gains == "default" else 3
        assert (round(ff["score"], digits), round(ctc["score"], digits)) == stated
        assert ff["rank"] < ctc["rank"] and ctc["rank"] > n / 2 and ff["rank"] > n / 2


def rl_design_base() -> None:
    configurations = results("rl/study.json")["configurations"].values()
    residual = [c for c in configurations if c["config"]["base"] == "pid_smc"]
    assert residual and all(c["config"]["base_gains"] == "tuned" for c in residual)
    assert all(len(c["seeds"]) == 10 for c in residual)


def rl_v2_bases() -> None:
    assert [key(e) for e in board("ftc-v2")[:2]] == [("pid_smc", "tuned-robust"),
                                                     ("aft2ftsmc", "tuned-robust")]
    ctc = [e for e in board("ftc-v2") if e["controller"] == "ctc"]
    assert min(ctc, key=lambda e: e["score"])["gains"] == "tuned-real"


def robustness_friction() -> None:
    axis = results("robustness/robustness.json")["axes"]["friction"]
    assert axis["values"] == [0.0, 0.5, 1.0, 1.5, 2.0]
    scores = {name: row["score"] for name, row in axis["rows"].items()}
    assert sorted(scores, key=lambda name: scores[name][2])[:2] == ["dob", "pid_smc"]
    assert {round(scores[name][2], 3) for name in ("dob", "pid_smc")} == {0.027, 0.028}
    more = [100 * (s[4] / s[2] - 1) for s in scores.values()]
    assert (5 * round(min(more) / 5), 5 * round(max(more) / 5)) == (45, 70)
    assert (round(scores["pid_smc"][4], 3), round(scores["aft2ftsmc"][4], 3)) == (0.043, 0.056)


def robustness_ranking() -> None:
    axes = results("robustness/robustness.json")["axes"]
    lowest_two, points = [], 0
    for axis_name, axis in axes.items():
        rows = axis["rows"]
        for i, value in enumerate(axis["values"]):
            points += 1
            score = {name: row["score"][i] for name, row in rows.items()}
            ranked = sorted(score, key=score.get)
            lowest_two.append((axis_name, value, set(ranked[:2]) == {"pid_smc", "dob"}))
            if axis_name == "friction" and value == 0.0:
                assert ranked[0] == "pid"
            if axis_name == "model_error" and value == 0.4:
                assert ranked.index("dob") > ranked.index("pid")
            assert set(ranked[2:4]) <= {"pid", "aft2ftsmc", "dob", "pid_smc"}
            for a, b in (("pid", "aft2ftsmc"), ("aft2ftsmc", "pid")):
                assert rows[b]["low"][i] <= score[a] <= rows[b]["high"][i], (axis_name, value)
            feedback = max(score[n] for n in ("pid", "pid_smc", "aft2ftsmc", "dob"))
            assert round(math.log10(min(score["nftsmc"], score["ctc"]) / feedback)) >= 1
            assert ranked[-1] == "ctc"
    assert points == 11 and sum(ok for *_, ok in lowest_two) == 9


def sac_against_aft2ftsmc_and_ctc() -> None:
    sac = [c["mean"] for c in cells("table.json", "sac", ("iae",))]
    aft2ftsmc = [c["mean"] for c in cells("table.json", "aft2ftsmc", ("iae",))]
    ratios = [a / b for a, b in zip(sac, aft2ftsmc)]
    assert (round(min(ratios), 1), round(max(ratios))) == (3.5, 25)
    assert sac[1] > cells("table.json", "ctc", ("iae",))[1]["mean"]


def sac_selection() -> None:
    model = json.loads((MODELS / "sac_puma.json").read_text(encoding="utf-8"))
    assert model["selected_timesteps"] == 10_000 and model["timesteps"] > 10_000


def friction_feedforward_on_the_real_arm() -> None:
    """Run again: CTC and CTC+FF on the real arm's fault-free motion and on paper-real."""
    from evaluate.running.dispatch import run_tasks
    from evaluate.running.episode import EpisodeTask
    from puma_env import nominal, on_a_real_puma560, paper_real

    episodes = [on_a_real_puma560(nominal()), paper_real()]
    tasks = [EpisodeTask(controller=name, scenario=scenario, seed=0, episode=i)
             for i, scenario in enumerate(episodes) for name in ("ctc", "ctc_ff")]
    (ctc, ff, ctc_paper, ff_paper) = [r.metrics.iae for r in run_tasks(tasks)]
    assert [float(f"{x:.2g}") for x in ff] == [0.0092, 0.0060, 0.0078]
    assert [float(f"{x:.2g}") for x in ctc] == [0.16, 0.052, 0.095]
    ratios = [c / f for c, f in zip(ctc, ff)]
    assert round(min(ratios)) == 9 and round(max(ratios)) == 18
    assert (round(ff_paper[0], 2), round(ctc_paper[0], 2)) == (0.29, 0.20)


CLAIMS = (
    Claim("docs/controllers.md", "it tracks 9 to 18 times better than CTC (IAE 0.0092, 0.0060, "
          "0.0078 rad s against 0.16, 0.052, 0.095: `on_a_real_puma560(nominal())`, seed 0); on "
          "`paper-real` it is worse on joint 1 (0.29 against 0.20)",
          friction_feedforward_on_the_real_arm),
    Claim("README.md", "the paper's controller (AFT2FTSMC) is fourth, behind DOB, PID-SMC and "
          "PID", paper_fourth),
    Claim("docs/results.md", "AFT2FTSMC does not win here. DOB (computed torque with a "
          "disturbance observer), PID-SMC (a model-based PID sliding surface) and the "
          "independent-joint PID beat it on almost every column", paper_no_win),
    Claim("docs/results.md", "DOB ranks first in every tracking column. AFT2FTSMC is fourth, "
          "well ahead of computed torque and NFTSMC", paper_ahead_of_ctc_nftsmc),
    Claim("docs/results.md", "CTC+FF is last", paper_ahead_of_ctc_nftsmc),
    Claim("docs/results.md", "DOB and PID-SMC, the first two above, have the best mean ranks "
          "too (1.58 and 2.00), ahead of AFT2FTSMC and PID; no controller diverges in these 20 "
          "scenarios", montecarlo_winner),
    Claim("docs/results.md", "PID-SMC ranks first in the six tracking columns of joints 1 and 2, "
          "DOB in the three of joint 3; CTC, CTC+FF, NFTSMC and SAC are significantly worse than "
          "the column's first in all nine, PID, AFT2FTSMC and DOB only in a few (PID in IAE j1 "
          "and j3 and IATE j3, AFT2FTSMC in IAE and ISE j1, DOB in IAE j1 and j2)",
          montecarlo_columns),
    Claim("docs/results.md", "over the twelve columns DOB has the best mean rank (1.50), ahead "
          "of PID-SMC (2.00), AFT2FTSMC (3.25), PID (3.75), NFTSMC (5.67), SAC (5.83), CTC "
          "(6.58) and CTC+FF (7.42); PID-SMC ranks first in the six tracking columns of joints 1 "
          "and 2, DOB in the three of joint 3, each significantly ahead of the other there, and "
          "every other controller is significantly worse than the column's first in all nine. "
          "The divergences are rare on the sampler's feasible scenarios: 1 (CTC, DOB, CTC+FF) "
          "to 8 (AFT2FTSMC) of 1000, none for SAC", montecarlo_1000),
    Claim("docs/results.md", "PID-SMC is better than every other tuned controller but PID, with "
          "which it ties on A; the paper's AFT2FTSMC ties with PID and DOB and beats only CTC "
          "(and NFTSMC on B)", results_verdicts),
    Claim("docs/results.md", "On it, PID with the gains tuned on ideal joints scores best and "
          "leads the lagged, rate-limited drives; the PPO residual on PID-SMC is second, not "
          "significantly different per episode, and loses on lagged drives; the gains tuned for "
          "real joints (`tuned-robust`) lose the fewest episodes; DOB with its default gains "
          "ranks above every AFT2FTSMC, NFTSMC and CTC row", v1_summary),
    Claim("docs/leaderboard.md", "The winners of ftc-v1 are not the winners of ftc-v2. ftc-v1's "
          "first three rows, PID (tuned), PPO+PID-SMC and PID-SMC (tuned-noisy), rank 16, 24 and "
          "22 here and lose 18, 25 and 23 of the 280 episodes", v2_winners_of_v1),
    Claim("docs/leaderboard.md", "lead: PID-SMC, AFT2FTSMC and PID with them are first, second "
          "and third, none losing more than one episode. AFT2FTSMC climbs most: 13th on ftc-v1 "
          "with these gains, 2nd here; with its defaults 16th there, 11th here.",
          v2_real_joints_lead),
    Claim("docs/leaderboard.md", "Tuning on the real arm itself (`tuned-real`) wins episodes and "
          "loses families. AFT2FTSMC and DOB with `tuned-real` are better than the best row in "
          "most episodes (the signed-rank column says `better*`; PID's says `worse*`), but all "
          "three lose 7-8 of the 32 `lagged` episodes", v2_tuned_real),
    Claim("docs/leaderboard.md", "CTC+FF beats CTC with their defaults (0.68 against 0.78) and "
          "with `tuned-real` (0.135 against 0.144), but both stay in the lower half",
          v2_friction_feedforward),
    Claim("docs/leaderboard.md", "Overall, PID with the gains tuned on ideal joints scores best. "
          "The PPO residual on PID-SMC (`rl-ppo-pid_smc`, trained on the PID-SMC gains of the "
          "earlier tuning, which it keeps, [rl.md](rl.md)) is second; per episode it is not "
          "significantly different from the best-scored row (`n.s.` in the table): it wins more "
          "episodes than it loses, but loses on the lagged families", v1_overall),
    Claim("docs/leaderboard.md", "Gains tuned for real joints lose the fewest episodes (the "
          "`tuned-robust` rows' Lost column), and with tuned PID they lead the `lagged` and "
          "`paper-lagged` families.", v1_real_joints),
    Claim("docs/leaderboard.md", "on `paper`, `paper-noisy`, `actuator-faults`, `hard` and "
          "`sensor-faults` the best three rows are PID-SMC tuned on ideal joints or with encoder "
          "noise, the PPO residual, (on `hard`) tuned DOB and (on `paper-noisy`) AFT2FTSMC tuned "
          "with noise.", v1_paper_world),
    Claim("docs/leaderboard.md", "DOB (computed torque with a disturbance observer, active FTC) "
          "ranks above every AFT2FTSMC, NFTSMC and CTC row with its default gains, losing one "
          "episode.", dob_above_aft2ftsmc_nftsmc_ctc),
    Claim("docs/leaderboard.md", "AFT2FTSMC, the paper's proposal, is among the best three of "
          "one family only (`paper-noisy`, tuned with noise); its best score is its "
          "`tuned-robust` set's, which with SAC is one of the two rows that lose no episode.",
          v1_aft2ftsmc),
    Claim("docs/tuning.md", "Tuned on ideal joints, scored noise-free, PID-SMC is better than "
          "CTC, NFTSMC, AFT2FTSMC and DOB, and ties with PID on A (better on B). AFT2FTSMC, the "
          "paper's proposal, ties with PID and DOB and is better only than CTC (and NFTSMC on "
          "B). DOB beats CTC and NFTSMC.", tuning_clean),
    Claim("docs/tuning.md", "most verdicts become ties; PID-SMC, PID, NFTSMC and DOB stay better "
          "than AFT2FTSMC", tuning_clean_with_noise),
    Claim("docs/tuning.md", "Tuned with encoder noise, PID-SMC is better than NFTSMC and "
          "AFT2FTSMC noise-free; with noise, AFT2FTSMC beats NFTSMC and CTC, and the rest tie.",
          tuning_noisy),
    Claim("docs/tuning.md", "Tuned for real joints (then scored on the ideal-drive test sets), "
          "PID-SMC is better than CTC, PID, NFTSMC and AFT2FTSMC noise-free and ties with DOB; "
          "with noise it beats CTC, PID (on B), NFTSMC and AFT2FTSMC (on B).", tuning_robust),
    Claim("docs/aft2ftsmc.md", "that set loses 7 noisy test episodes of 64 and has the best mean "
          "rank there", aft2ftsmc_noisy_set),
    Claim("docs/rl.md", "each as a residual on the law ranked first on ftc-v1 when the study was "
          "designed (PID-SMC, `tuned`: 10 seeds; today's ranks are in [leaderboard.md]"
          "(leaderboard.md))", rl_design_base),
    Claim("docs/rl.md", "on ftc-v2's two strongest tuned laws, PID-SMC and AFT2FTSMC with the "
          "`tuned-robust` gains; on computed torque (the model-based law friction and model error "
          "hurt most) with its best gains there, `tuned-real`", rl_v2_bases),
    Claim("docs/robustness.md", "With the consensus friction (scale 1) the best laws (PID-SMC, "
          "DOB) cost 0.027-0.028 rad s; twice that friction costs every law 45-70 % more "
          "(PID-SMC 0.043, AFT2FTSMC 0.056)", robustness_friction),
    Claim("docs/robustness.md", "The ranking holds across both sweeps: PID-SMC and DOB lowest at "
          "9 of the 11 points (without friction PID is lowest; at b = 0.4 DOB is behind PID), "
          "then PID and AFT2FTSMC within each other's intervals, NFTSMC and CTC an order of "
          "magnitude above. CTC, the law that trusts the model most, is worst everywhere",
          robustness_ranking),
    Claim("docs/learned.md", "It is still 3.5 to 25 times worse than AFT2FTSMC in IAE",
          sac_against_aft2ftsmc_and_ctc),
    Claim("docs/learned.md", "its joint-2 IAE is worse than CTC alone's.",
          sac_against_aft2ftsmc_and_ctc),
    Claim("docs/learned.md", "Its best validation return is at 10 000 decisions", sac_selection),
)

#: Claims whose evidence no results file holds (doc, quote, where the evidence is): each is
#: debt, to be bound to a results file or rewritten, not methodology.
# --- tests --------------------------------------------------------------------------------------


def test_every_ranking_line_is_a_claim_or_methodology() -> None:
    covered: dict[str, set[int]] = {doc: set() for doc in DOCUMENTS}
    for doc, quote, *_ in CLAIMS:
        covered[doc] |= quote_lines(doc, quote)
    phrases = tuple(phrase.lower() for phrase in METHODOLOGY)
    unbound = [f"{doc}:{number}: {line.strip()}" for doc in DOCUMENTS
               for number, line in prose_lines(doc)
               if RANKING.search(line) and number not in covered[doc]
               and not any(phrase in line.lower() for phrase in phrases)]
    assert not unbound, "ranking lines neither claimed nor methodology:\n" + "\n".join(unbound)


@pytest.mark.parametrize("claim", CLAIMS, ids=lambda c: f"{c.doc}:{c.check.__name__}")
def test_claim(claim: Claim) -> None:
    assert quote_lines(claim.doc, claim.quote), f"{claim.doc} no longer says {claim.quote!r}"
    claim.check()
