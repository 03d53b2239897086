"""``puma-tune``: one optimizer and one budget for every controller (Optuna studies).

Every controller is tuned the same way: Optuna's TPE sampler, seeded, the same number of
trials, the same training scenarios; trial 0 is the default gains, so the tuned gains are never
worse than the defaults on the training objective. What a controller may tune is declared
beside its gains (:attr:`agents.gains.Gains.search_space`: a multiplier range per gain, log or
linear, joint ratios kept or freed), so a user's registered controller with such a declaration
is tuned the same way. The objective, the penalties, the constraint and the scenario sets are
described in ``docs/tuning.md``; in short:

* **objective**: the geometric mean over the training episodes of the summed IAE over the
  three joints (rad s); a diverged or failed episode costs its IAE so far plus a penalty
  growing with the time it lost (:func:`episode_cost`);
* **constraint**: on the fault-free ``nominal`` scenario, max |e| after
  :data:`NOMINAL_SETTLE_TIME` below :data:`NOMINAL_BOUND` (``optuna.Trial.set_constraint``);
* **selection**: the best feasible trials are re-scored on a validation set, with the defaults;
  the one with the lowest validation objective is reported (:func:`select`);
* **publication**: default and tuned gains on a test set that tuning never saw, noise-free and
  with encoder noise (:data:`ENCODER_NOISE`), and on the paper's scenario.

Speed: the trials are evaluated in batches through the ask-and-tell interface. Each round asks
up to ``batch_trials`` trials of *every* controller's study and runs all their training and
nominal episodes as the arms of one vector env (:func:`evaluate.runner.run_tasks`, which may
mix controllers and gains in one batch); then it tells every study its results.

Studies persist in an Optuna storage, a journal file by default (an RDB URL such as
``sqlite:///studies.db`` is accepted too): a study resumes where it stopped, and several
``puma-tune`` processes on one storage share its trials (each stops when the study has its
budget of trials).

Examples
--------
::

    puma-tune --controllers pid,ctc --trials 40 --train-episodes 8 --out runs/quick
    puma-tune --trials 100 --train-episodes 16 --out runs/tuned      # the shipped study
    puma-tune --trials 100 --train-episodes 16 --noise --out runs/noisy
    puma-tune --trials 100 --train-episodes 16 --multi-objective --out runs/pareto
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import json
import math
import shlex
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import agents
from agents.gains import Tunable
from agents.registry import gains_class_of
from agents.gain_sets import GainSet
from evaluate import montecarlo, stats
from evaluate.harness import EpisodeResult, EpisodeTask
from evaluate.runner import run_tasks
from evaluate.table_text import label
from puma_env import scenarios
from puma_env.faults import BiasFault
from puma_env.sensors import SensorNoise
from puma_env.scenario import Scenario

#: Controllers tuned by default: the classical ones of the benchmark's table.
DEFAULT_CONTROLLERS = ("ctc", "pid", "pid_smc", "nftsmc", "aft2ftsmc")
#: A diverged or failed episode costs as if each joint erred by LOST_ERROR from its end to
#: the end of the episode, and LOST_MARGIN longer: the env's divergence bound on |q|.
LOST_ERROR = 4.0 * math.pi  # rad
LOST_MARGIN = 1.0  # s, so that even a divergence at the last step costs 3 LOST_ERROR x 1 s
NOMINAL_BOUND = 1e-2  # rad, max |e| after NOMINAL_SETTLE_TIME on the nominal scenario
NOMINAL_SETTLE_TIME = 0.5  # s
#: Encoder-level measurement noise (docs/tuning.md, "Sensor noise"): the quantisation of the
#: PUMA 560's coarsest joint encoder (joint 3, 1.17e-4 rad per count, std = count / sqrt(12))
#: and the rate from a backward difference of two such readings at 1 ms (sqrt(2) q_std / dt).
ENCODER_NOISE = SensorNoise(q_std=3.4e-5, qd_std=0.048)
#: A multiplier within this fraction of its range (on the log scale for a log range) of a
#: bound is reported as sitting on the edge.
EDGE_FRACTION = 0.02
#: Best feasible trials re-scored on the validation set (the defaults always are).
VALIDATION_CANDIDATES = 5
DEFAULT_BATCH_TRIALS = 8
OBJECTIVE_DESCRIPTION = (
    "geometric mean over the training episodes of the summed IAE over joints 1-3 (rad s); a "
    f"diverged or failed episode adds 3 x {LOST_ERROR:.4g} rad x (time lost + {LOST_MARGIN:g} "
    f"s); constraint: max |e| after {NOMINAL_SETTLE_TIME:g} s < {NOMINAL_BOUND:g} rad on the "
    "nominal scenario")
EFFORT_DESCRIPTION = ("geometric mean over the training episodes of the summed torque total "
                      "variation per second over joints 1-3 (N m/s, the chattering index)")


# --- scenario sets ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ScenarioSets:
    """The episodes of a tuning study.

    Attributes
    ----------
    train, validation, test : tuple of (Scenario, int)
        ``evaluate.montecarlo.sample_scenarios`` sets, each with its own seed (:attr:`seeds`).
    nominal : Scenario
        The constraint's episode: ``nominal`` with a zero bias "fault" at
        :data:`NOMINAL_SETTLE_TIME`, which adds no torque but makes the online metrics record
        the peak error after it.
    paper : Scenario
        The paper's scenario, which is in none of the sets.
    seeds : dict of str to int
        Seed of each randomized set.
    noise : SensorNoise
        Sensor noise of the training, validation and nominal episodes (off by default).
    """

    train: tuple[tuple[Scenario, int], ...]
    validation: tuple[tuple[Scenario, int], ...]
    test: tuple[tuple[Scenario, int], ...]
    nominal: Scenario
    paper: Scenario
    seeds: dict[str, int]
    noise: SensorNoise

    def describe(self) -> dict[str, Any]:
        """What defines the sets (for the study record and the gain file): per set its seed,
        size and a digest of its episodes, which changes if the sampler draws other ones."""
        return {"sampler": "puma_env.scenarios.randomized",
                "duration_s": self.train[0][0].duration,
                "noise": self.noise.to_dict(),
                **{name: {"seed": self.seeds[name], "episodes": len(getattr(self, name)),
                          "digest": episodes_digest(getattr(self, name))}
                   for name in ("train", "validation", "test")}}


def episodes_digest(episodes: Sequence[tuple[Scenario, int]]) -> str:
    """A short SHA-256 digest of the scenarios and env seeds of a set of episodes."""
    text = json.dumps([[scenario.to_dict(), seed] for scenario, seed in episodes],
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def set_seeds(seed: int) -> dict[str, int]:
    """Seeds of the training, validation and test sets, drawn from ``seed``: three distinct
    32-bit integers, none equal to the small seeds ``puma-eval --episodes`` uses by default."""
    train, validation, test = (int(s) for s in np.random.SeedSequence(seed).generate_state(3))
    return {"train": train, "validation": validation, "test": test}


def with_noise(episodes: Sequence[tuple[Scenario, int]],
               noise: SensorNoise) -> tuple[tuple[Scenario, int], ...]:
    """The same episodes with ``noise`` on the measurements."""
    return tuple((scenario.replace(sensor_noise=noise), seed) for scenario, seed in episodes)


def scenario_sets(seed: int, train: int, validation: int, test: int, *,
                  noise: SensorNoise | None = None, duration: float | None = None
                  ) -> ScenarioSets:
    """The training, validation and test sets of a study, and its nominal and paper episodes.

    Parameters
    ----------
    seed : int
        Seed of the study; the sets' seeds come from it (:func:`set_seeds`).
    train, validation, test : int
        Episodes in each set.
    noise : SensorNoise, optional
        Measurement noise of the training and validation sets and of the nominal episode
        (the test set is scored both without and with :data:`ENCODER_NOISE` anyway).
    duration : float, optional
        Cut every episode to this length (s), for quick runs.
    """
    noise = noise or SensorNoise()
    seeds = set_seeds(seed)

    def draw(name: str, n: int) -> tuple[tuple[Scenario, int], ...]:
        return with_noise(montecarlo.sample_scenarios(seeds[name], n, duration=duration), noise)

    nominal = scenarios.nominal()
    nominal = nominal.replace(
        faults=(BiasFault(joint=1, onset=NOMINAL_SETTLE_TIME, magnitude=0.0),),
        sensor_noise=noise)
    paper = scenarios.paper()
    if duration is not None:
        nominal, paper = nominal.truncated(duration), paper.truncated(duration)
    return ScenarioSets(train=draw("train", train), validation=draw("validation", validation),
                        test=draw("test", test), nominal=nominal, paper=paper, seeds=seeds,
                        noise=noise)


# --- scoring ---------------------------------------------------------------------------------


def episode_cost(result: EpisodeResult, duration: float) -> float:
    """The tuning cost of one episode (rad s): the summed IAE over joints of its finite part,
    plus, if it diverged or failed, ``3 LOST_ERROR (duration - end_time + LOST_MARGIN)``: as
    if each joint erred by :data:`LOST_ERROR` from then on, and :data:`LOST_MARGIN` longer."""
    iae = 0.0 if result.metrics is None else float(sum(result.metrics.iae))
    if result.status == "ok":
        return iae
    return iae + 3 * LOST_ERROR * (max(duration - result.end_time, 0.0) + LOST_MARGIN)


def geometric_mean(values: Sequence[float]) -> float:
    """exp(mean(log(values))) of positive values: every episode weighs by its ratio, so the
    few hardest episodes, orders of magnitude above the others, do not decide alone."""
    return float(np.exp(np.mean(np.log(values))))


def episode_effort(result: EpisodeResult) -> float:
    """The summed torque total variation per second over joints (N m/s) of the finite part."""
    return 0.0 if result.metrics is None else float(sum(result.metrics.chattering))


def nominal_error(result: EpisodeResult) -> float:
    """max |e| (rad) after :data:`NOMINAL_SETTLE_TIME` of a run of :attr:`ScenarioSets.nominal`
    (over the whole run if it is shorter); :data:`LOST_ERROR` if it did not complete."""
    if result.status != "ok" or result.metrics is None:
        return LOST_ERROR
    late = result.metrics.faults[0].peak if result.metrics.faults else result.metrics.peak
    return float(max(late))


@dataclass(frozen=True)
class Score:
    """One gain set scored on a set of episodes.

    Attributes
    ----------
    objective : float
        Geometric mean of :func:`episode_cost` (rad s).
    effort : float
        Geometric mean of :func:`episode_effort` (N m/s).
    costs : tuple of float
        :func:`episode_cost` of every episode, in the set's order.
    lost : int
        Episodes that diverged or failed.
    nominal_error : float or None
        :func:`nominal_error`, if the nominal episode was run.
    """

    objective: float
    effort: float
    costs: tuple[float, ...]
    lost: int
    nominal_error: float | None = None

    @property
    def feasible(self) -> bool:
        """Whether the nominal bound holds (True when the nominal episode was not run)."""
        return self.nominal_error is None or self.nominal_error < NOMINAL_BOUND


def score_candidates(candidates: Sequence[tuple[str, Mapping[str, Any]]],
                     episodes: Sequence[tuple[Scenario, int]], nominal: Scenario | None = None,
                     *, batched: bool | None = None
                     ) -> tuple[list[Score], list[list[EpisodeResult]]]:
    """Score gain sets of any controllers on the same episodes, all in one batched run.

    Parameters
    ----------
    candidates : sequence of (str, dict)
        Controller name and gains dict (``Gains.to_dict()``) of each candidate.
    episodes : sequence of (Scenario, int)
        The episodes (scenario, env seed) every candidate runs.
    nominal : Scenario, optional
        Also run this episode (env seed 0) for the nominal bound.
    batched : bool or None
        :func:`evaluate.runner.run_tasks`'s engine: the vector env (default) or the
        per-episode reference path.

    Returns
    -------
    (list of Score, list of list of EpisodeResult)
        Per candidate, its score and the results of its episodes (nominal excluded).
    """
    per_candidate = len(episodes) + (nominal is not None)
    tasks = []
    for controller, gains in candidates:
        tasks += [EpisodeTask(controller, scenario, seed, i, dict(gains))
                  for i, (scenario, seed) in enumerate(episodes)]
        if nominal is not None:
            tasks.append(EpisodeTask(controller, nominal, 0, len(episodes), dict(gains)))
    results = run_tasks(tasks, batched=batched)
    scores, runs = [], []
    for c in range(len(candidates)):
        mine = results[c * per_candidate:(c + 1) * per_candidate]
        run = mine[:len(episodes)]
        costs = tuple(episode_cost(r, s.duration) for r, (s, _) in zip(run, episodes))
        scores.append(Score(
            objective=geometric_mean(costs),
            effort=geometric_mean([episode_effort(r) for r in run]),
            costs=costs, lost=sum(r.status != "ok" for r in run),
            nominal_error=nominal_error(mine[-1]) if nominal is not None else None))
        runs.append(run)
    return scores, runs


# --- search space ----------------------------------------------------------------------------


def search_space(controller: str) -> dict[str, Tunable]:
    """The multipliers a registered controller may tune (``Gains.search_parameters``).

    Raises
    ------
    ValueError
        If the controller has no gains class or declares no search space.
    """
    parameters = gains_class_of(controller).search_parameters()
    if not parameters:
        raise ValueError(f"{controller!r} declares no search space (Gains.search_space)")
    return parameters


def suggest(trial: Any, controller: str) -> dict[str, float]:
    """The multipliers of an Optuna trial, one ``suggest_float`` per search parameter."""
    return {name: trial.suggest_float(name, t.low, t.high, log=t.log)
            for name, t in search_space(controller).items()}


def default_point(controller: str) -> dict[str, float]:
    """Every multiplier at 1: the default gains (trial 0 of every study)."""
    return {name: 1.0 for name in search_space(controller)}


def edge_warnings(controller: str, multipliers: Mapping[str, float]) -> list[str]:
    """The multipliers within :data:`EDGE_FRACTION` of a bound of their range, as sentences."""
    warnings = []
    for name, t in search_space(controller).items():
        value = multipliers[name]
        scale = np.log if t.log else (lambda x: x)
        position = (scale(value) - scale(t.low)) / (scale(t.high) - scale(t.low))
        for side, near in (("lower", position <= EDGE_FRACTION),
                           ("upper", position >= 1.0 - EDGE_FRACTION)):
            if near:
                warnings.append(f"{controller}.{name} at the {side} edge of its range: "
                                f"multiplier {value:.4g} in [{t.low:g}, {t.high:g}]")
    return warnings


# --- studies ---------------------------------------------------------------------------------


def open_storage(spec: str | Path) -> Any:
    """An Optuna storage: an RDB URL (contains ``://``) as given, else a journal file."""
    import optuna

    if "://" in str(spec):
        return str(spec)
    return optuna.storages.JournalStorage(
        optuna.storages.journal.JournalFileBackend(str(spec)))


def study_config(sets: ScenarioSets, multi_objective: bool) -> dict[str, Any]:
    """What a study's trials depend on; a study resumed with another config is refused."""
    return {"objective": OBJECTIVE_DESCRIPTION,
            "effort": EFFORT_DESCRIPTION if multi_objective else None,
            "train": sets.describe()["train"], "noise": sets.noise.to_dict(),
            "duration_s": sets.train[0][0].duration}


def open_study(controller: str, storage: Any, sets: ScenarioSets, *, prefix: str,
               multi_objective: bool) -> Any:
    """Create or load the study of ``controller`` in ``storage``, with trial 0 enqueued.

    The study is named ``"<prefix>-<controller>"``; it records :func:`study_config` and
    refuses to resume under another one.
    """
    import optuna

    study = optuna.create_study(
        storage=storage, study_name=f"{prefix}-{controller}", load_if_exists=True,
        directions=["minimize", "minimize"] if multi_objective else ["minimize"])
    config = study_config(sets, multi_objective)
    recorded = study.user_attrs.get("config")
    if recorded is None:
        study.set_user_attr("config", config)
    elif recorded != config:
        raise ValueError(f"study {study.study_name!r} in this storage was run with another "
                         f"configuration: {recorded} (now {config}); use another --study-name "
                         "or storage")
    study.enqueue_trial(default_point(controller), skip_if_exists=True)
    return study


def _sampler(seed: int, worker: int, asked: int) -> Any:
    """The TPE sampler of one round: seeded by the study seed, the worker and the number of
    trials already in the study, so a rerun is the same study and a resumed or concurrent
    one draws new points."""
    import optuna

    round_seed = int(np.random.SeedSequence([seed, worker, asked]).generate_state(1)[0])
    return optuna.samplers.TPESampler(seed=round_seed, multivariate=True, constant_liar=True)


@dataclass
class OptimizationLog:
    """What the optimization of one process did, for the report."""

    rounds: int = 0
    trials: int = 0
    episodes: int = 0
    arm_steps: int = 0
    wall_time_s: float = 0.0


def optimize(studies: Mapping[str, Any], sets: ScenarioSets, *, trials: int, seed: int,
             batch_trials: int = DEFAULT_BATCH_TRIALS, worker: int = 0,
             multi_objective: bool = False, say: Any = None) -> OptimizationLog:
    """Run every study until it has ``trials`` trials, in rounds of one batched evaluation.

    Each round asks up to ``batch_trials`` trials of every study that has fewer than
    ``trials`` (trials another process is running count), builds their gains, scores them all
    on the training set and the nominal episode in one :func:`score_candidates` call, and tells
    each study its values: the objective (and the effort, ``multi_objective``), with the
    score's parts as user attributes and the nominal bound as the trial's constraint.
    """
    from optuna.trial import TrialState

    log = OptimizationLog()
    start = time.perf_counter()
    steps = sum(s.num_steps for s, _ in sets.train) + sets.nominal.num_steps
    while True:
        asked = []
        for controller, study in studies.items():
            started = len(study.get_trials(deepcopy=False, states=(
                TrialState.COMPLETE, TrialState.RUNNING, TrialState.FAIL, TrialState.PRUNED)))
            room = min(batch_trials, trials - started)
            if room <= 0:
                continue
            study.sampler = _sampler(seed, worker, len(study.trials))
            for _ in range(room):
                trial = study.ask()
                try:
                    gains = gains_class_of(controller).from_multipliers(
                        suggest(trial, controller))
                except ValueError as exc:  # a search space that reaches invalid gains
                    trial.set_user_attr("error", str(exc))
                    study.tell(trial, state=TrialState.FAIL)
                    continue
                asked.append((controller, study, trial, gains.to_dict()))
        if not asked:
            break
        round_start = time.perf_counter()
        scores, _ = score_candidates([(c, g) for c, _, _, g in asked], sets.train, sets.nominal)
        for (controller, study, trial, _), score in zip(asked, scores):
            for key in ("objective", "effort", "lost", "nominal_error"):
                trial.set_user_attr(key, getattr(score, key))
            trial.set_user_attr("worker", worker)
            # feasible when <= 0: the samplers prefer feasible trials
            trial.set_constraint("nominal_bound", score.nominal_error - NOMINAL_BOUND)
            study.tell(trial, [score.objective, score.effort] if multi_objective
                       else score.objective)
        log.rounds += 1
        log.trials += len(asked)
        log.episodes += len(asked) * (len(sets.train) + 1)
        log.arm_steps += len(asked) * steps
        if say is not None:
            print(f"puma-tune: round {log.rounds}: {len(asked)} trials "
                  f"({len(asked) * (len(sets.train) + 1)} episodes) in "
                  f"{time.perf_counter() - round_start:.1f} s", file=say, flush=True)
    log.wall_time_s = time.perf_counter() - start
    return log


def completed(study: Any) -> list[Any]:
    """The study's complete trials, in trial order."""
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def is_feasible(trial: Any) -> bool:
    return trial.user_attrs["nominal_error"] < NOMINAL_BOUND


def pareto_front(trials: Sequence[Any]) -> list[Any]:
    """The feasible trials no other feasible trial dominates on (objective, effort), sorted by
    objective."""
    points = [(t.user_attrs["objective"], t.user_attrs["effort"], t)
              for t in trials if is_feasible(t)]
    front = [(a, b, t) for a, b, t in points
             if not any(c <= a and d <= b and (c < a or d < b) for c, d, _ in points)]
    return [t for _, _, t in sorted(front, key=lambda p: (p[0], p[1]))]


# --- selection and publication ---------------------------------------------------------------


@dataclass(frozen=True)
class Selection:
    """The reported gains of one controller.

    Attributes
    ----------
    controller : str
    trial : int
        Number of the selected trial (0: the defaults won on the validation set).
    multipliers : dict of str to float
        Its point of the search space.
    gains : dict
        Its gains (``Gains.to_dict()``).
    train_objective, validation_objective : float
        Its objective on the training and validation sets.
    default_train_objective, default_validation_objective : float
        The same for the defaults (trial 0).
    best_train_objective : float
        The best feasible training objective of the study.
    trials, feasible : int
        Complete trials of the study, and how many meet the nominal bound.
    edges : tuple of str
        :func:`edge_warnings` of the selected point.
    """

    controller: str
    trial: int
    multipliers: dict[str, float]
    gains: dict[str, Any]
    train_objective: float
    validation_objective: float
    default_train_objective: float
    default_validation_objective: float
    best_train_objective: float
    trials: int
    feasible: int
    edges: tuple[str, ...]


def select(studies: Mapping[str, Any], sets: ScenarioSets,
           candidates: int = VALIDATION_CANDIDATES) -> dict[str, Selection]:
    """Re-score every study's best feasible trials and its defaults on the validation set
    (one batched run for all controllers) and keep, per controller, the lowest validation
    objective. The defaults are among the candidates, so the reported gains are never worse
    than the defaults on the validation set either."""
    shortlists = {}
    for controller, study in studies.items():
        trials = completed(study)
        default = next(t for t in trials if t.params == default_point(controller))
        best = sorted((t for t in trials if is_feasible(t)),
                      key=lambda t: t.user_attrs["objective"])
        shortlists[controller] = [default] + [t for t in best[:candidates] if t is not default]
    flat = [(c, t) for c, ts in shortlists.items() for t in ts]
    gains = [gains_class_of(c).from_multipliers(t.params).to_dict() for c, t in flat]
    scores, _ = score_candidates(list(zip([c for c, _ in flat], gains)), sets.validation)
    chosen: dict[str, Selection] = {}
    for controller, study in studies.items():
        rows = [(t, g, s) for (c, t), g, s in zip(flat, gains, scores) if c == controller]
        default_trial, _, default_score = rows[0]
        trial, trial_gains, score = min(rows, key=lambda row: row[2].objective)
        trials = completed(study)
        feasible = [t for t in trials if is_feasible(t)]
        chosen[controller] = Selection(
            controller=controller, trial=trial.number, multipliers=dict(trial.params),
            gains=trial_gains, train_objective=trial.user_attrs["objective"],
            validation_objective=score.objective,
            default_train_objective=default_trial.user_attrs["objective"],
            default_validation_objective=default_score.objective,
            best_train_objective=min((t.user_attrs["objective"] for t in feasible),
                                     default=default_trial.user_attrs["objective"]),
            trials=len(trials), feasible=len(feasible),
            edges=tuple(edge_warnings(controller, trial.params)))
    return chosen


@dataclass(frozen=True)
class ResultTable:
    """Default and tuned gains of every controller on one episode set.

    Attributes
    ----------
    title : str
    rows : tuple of str
        ``"<controller>"`` and ``"<controller> tuned"``, in that order per controller.
    costs : ndarray, shape (episodes, rows)
        :func:`episode_cost` of every episode and row.
    completed : ndarray of bool, shape (episodes, rows)
        Whether the row completed the episode.
    """

    title: str
    rows: tuple[str, ...]
    costs: np.ndarray
    completed: np.ndarray

    def to_dict(self) -> dict[str, Any]:
        return {"title": self.title, "rows": list(self.rows), "costs": self.costs.tolist(),
                "completed": self.completed.tolist()}


def publication_tables(selections: Mapping[str, Selection], sets: ScenarioSets) -> list[ResultTable]:
    """Default and tuned gains on the test set, noise-free and with :data:`ENCODER_NOISE`,
    and on the paper's scenario (noise-free), all in one batched run."""
    rows, candidates = [], []
    for controller, selection in selections.items():
        default = gains_class_of(controller)().to_dict()
        rows += [controller, f"{controller} tuned"]
        candidates += [(controller, default), (controller, selection.gains)]
    clean = tuple((s.replace(sensor_noise=SensorNoise()), seed) for s, seed in sets.test)
    noisy = with_noise(clean, ENCODER_NOISE)
    paper = ((sets.paper, 0),)
    episodes = clean + noisy + paper
    scores, runs = score_candidates(candidates, episodes)
    costs = np.array([s.costs for s in scores]).T
    done = np.array([[r.status == "ok" for r in run] for run in runs]).T
    parts = ((f"Test set, noise-free ({len(clean)} episodes)", slice(0, len(clean))),
             (f"Test set, encoder noise ({len(clean)} episodes)",
              slice(len(clean), 2 * len(clean))),
             ("Paper scenario (not in any set)", slice(2 * len(clean), len(episodes))))
    return [ResultTable(title, tuple(rows), costs[part], done[part]) for title, part in parts]


# --- report ----------------------------------------------------------------------------------


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def _row_cells(row: str) -> str:
    """The controller and gains cells of a :class:`ResultTable` row (``"pid tuned"``)."""
    controller, _, tuned = row.partition(" ")
    return f"{label(controller)} | {'tuned' if tuned else 'default'}"


def table_markdown(table: ResultTable, alpha: float = 0.05) -> str:
    """A :class:`ResultTable` as markdown: per row the geometric mean of the episode costs with
    its 95 % bootstrap interval and the interquartile mean (lost episodes counted with their
    penalty), the episodes lost, the mean rank, and the Wilcoxon-Holm comparison with the best
    row (:mod:`evaluate.stats`; a lost episode ranks after every completed one)."""
    episodes, n_rows = table.costs.shape
    lines = [f"**{table.title}.** Summed IAE over joints 1-3 (rad s), lower is better; a lost "
             "(diverged or failed) episode costs its penalty."]
    if episodes == 1:
        lines += ["", "| Controller | Gains | Summed IAE | Status |", "| --- | --- | ---: | --- |"]
        for k, row in enumerate(table.rows):
            status = "ok" if table.completed[0, k] else "lost (penalty included)"
            lines.append(f"| {_row_cells(row)} | {_fmt(table.costs[0, k])} | {status} |")
        return "\n".join(lines) + "\n"
    ranked = np.where(table.completed, table.costs, np.inf)
    mean_rank = np.mean([montecarlo.competition_rank([(x,) for x in row]) for row in ranked],
                        axis=0)
    best = int(np.argmin(mean_rank))
    intervals = stats.bootstrap_ci(np.log(table.costs), seed=0)  # of the mean log cost
    friedman, comparisons = stats.compare_to_best(ranked, best, alpha)
    lines += ["", "| Controller | Gains | Geometric mean [95 % CI] | IQM | Lost | Mean rank | "
                  "vs best |", "| --- | --- | --- | ---: | ---: | ---: | --- |"]
    for k, row in enumerate(table.rows):
        interval, comparison = intervals[k], comparisons[k]
        ci = (f"[{_fmt(math.exp(interval.low))}, {_fmt(math.exp(interval.high))}]"
              if interval.low is not None else f"({interval.note})")
        if k == best:
            versus = "best"
        elif comparison.p_value_holm is None:
            versus = comparison.note or "-"
        else:
            versus = (f"{'worse*' if comparison.significant else 'n.s.'} "
                      f"(p_Holm = {comparison.p_value_holm:.2g})")
        lost = int(episodes - table.completed[:, k].sum())
        lines.append(f"| {_row_cells(row)} | {_fmt(geometric_mean(table.costs[:, k]))} {ci} | "
                     f"{_fmt(stats.interquartile_mean(table.costs[:, k]))} | {lost} | "
                     f"{mean_rank[k]:.2f} | {versus} |")
    friedman_text = (f"p = {friedman.p_value:.2g}" if friedman.p_value is not None
                     else friedman.note)
    lines += ["", f"All {episodes} episodes of every row; the interval is a paired BCa bootstrap "
                  "of the mean log cost. Friedman test across the "
                  f"{n_rows} rows: {friedman_text}; * = significantly worse than the best at "
                  f"{alpha:g} (Wilcoxon signed-rank, Holm-corrected)."]
    return "\n".join(lines) + "\n"


def gains_markdown(selection: Selection) -> str:
    """The default and tuned values of every tuned gain of one controller."""
    cls = gains_class_of(selection.controller)
    default = cls().to_dict()
    lines = [f"**{label(selection.controller)}** (trial {selection.trial} of "
             f"{selection.trials})", "", "| Gain | Default | Tuned | Multiplier |",
             "| --- | --- | --- | --- |"]

    def show(value: Any) -> str:
        return ", ".join(_fmt(x) for x in value) if isinstance(value, list) else _fmt(value)

    for name, tunable in cls.search_space.items():
        keys = [f"{name}[{j}]" for j in (1, 2, 3)] if tunable.per_joint else [name]
        multiplier = ", ".join(_fmt(selection.multipliers[k]) for k in keys)
        lines.append(f"| {name} | {show(default[name])} | {show(selection.gains[name])} | "
                     f"{multiplier} |")
    return "\n".join(lines) + "\n"


def report_markdown(record: Mapping[str, Any], selections: Mapping[str, Selection],
                    tables: Sequence[ResultTable], figure: str | None = None) -> str:
    """The study's report: budget and wall time, selection, tuned gains, edge warnings and
    the test tables (the text ``docs/tuning.md`` shows)."""
    budget, timing = record["budget"], record["wall_time_s"]
    log = record["optimization"]
    sets = record["scenario_sets"]
    noise = sets["noise"]
    mode = ("tracking and effort (multi-objective TPE)" if record["effort"] else "tracking") + (
        ", encoder noise" if noise["q_std"] or noise["qd_std"] else ", noise-free")
    lines = [
        f"### Study `{record['study_name']}`: {mode}", "",
        f"Command: `{record['command']}`", "",
        "| Budget | |", "| --- | --- |",
        f"| Controllers | {', '.join(label(c) for c in selections)} |",
        f"| Trials per controller | {budget['trials']} (trial 0 = the defaults), TPE "
        f"(multivariate, constant liar), seed {record['seed']}, "
        f"{budget['batch_trials']} trials per controller per round |",
        f"| Training set | {sets['train']['episodes']} randomized episodes "
        f"(seed {sets['train']['seed']}) + the nominal episode, per trial |",
        f"| Validation set | {sets['validation']['episodes']} episodes (seed "
        f"{sets['validation']['seed']}), the defaults and the {VALIDATION_CANDIDATES} best "
        "feasible trials re-scored |",
        f"| Test set | {sets['test']['episodes']} episodes (seed {sets['test']['seed']}), "
        "noise-free and with encoder noise, + the paper scenario |",
        f"| Episode length | {sets['duration_s']:g} s at 1 ms |",
        f"| Tuning noise | q_std = {noise['q_std']:g} rad, qd_std = {noise['qd_std']:g} rad/s |"
        if noise["q_std"] or noise["qd_std"] else "| Tuning noise | none |",
        f"| Optimization | {log['trials']} trials, {log['episodes']} episodes "
        f"({log['arm_steps']:.3g} arm-steps) in {log['rounds']} batched rounds: "
        f"{timing['optimization']:.0f} s, {log['arm_steps'] / timing['optimization']:.3g} "
        "arm-steps/s |",
        f"| Validation, test | {timing['validation']:.0f} s, {timing['test']:.0f} s |",
        f"| Wall time, total | {timing['total']:.0f} s ({timing['total'] / 60:.1f} min) |",
        "", "Selection (objective: geometric mean of the penalised summed IAE, rad s):", "",
        "| Controller | Feasible trials | Train: default | Train: best | Selected trial | "
        "Train: selected | Validation: default | Validation: selected |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for s in selections.values():
        lines.append(f"| {label(s.controller)} | {s.feasible}/{s.trials} | "
                     f"{_fmt(s.default_train_objective)} | {_fmt(s.best_train_objective)} | "
                     f"{s.trial} | {_fmt(s.train_objective)} | "
                     f"{_fmt(s.default_validation_objective)} | "
                     f"{_fmt(s.validation_objective)} |")
    edges = [e for s in selections.values() for e in s.edges]
    lines += ["", "Edge warnings: " + ("; ".join(edges) if edges else
                                       "none (no selected multiplier within "
                                       f"{EDGE_FRACTION:.0%} of a bound of its range).")]
    lines += ["", "Tuned gains:", ""]
    lines += [gains_markdown(s) for s in selections.values()]
    lines += [table_markdown(t) for t in tables]
    if figure is not None:
        lines += [f"![Pareto fronts]({figure})", ""]
    return "\n".join(lines)


# --- figure ----------------------------------------------------------------------------------


def pareto_figure(studies: Mapping[str, Any]) -> Any:
    """Every controller's Pareto front (tracking vs effort) on the same log-log axes, with
    each study's other feasible trials faint and its defaults marked (matplotlib, Agg)."""
    from matplotlib.figure import Figure

    from evaluate.figures import colours

    palette = colours(list(studies))
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.add_subplot()
    for controller, study in studies.items():
        trials = completed(study)
        colour = palette[controller]
        feasible = [t for t in trials if is_feasible(t)]
        ax.scatter([t.user_attrs["objective"] for t in feasible],
                   [t.user_attrs["effort"] for t in feasible], s=6, alpha=0.25, color=colour,
                   linewidths=0)
        front = pareto_front(trials)
        ax.step([t.user_attrs["objective"] for t in front],
                [t.user_attrs["effort"] for t in front], where="post", color=colour,
                marker="o", markersize=3.5, label=f"{label(controller)} ({len(front)})")
        default = next(t for t in trials if t.params == default_point(controller))
        ax.scatter([default.user_attrs["objective"]], [default.user_attrs["effort"]],
                   marker="*", s=110, color=colour, edgecolors="black", linewidths=0.6,
                   zorder=3)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("tracking: geometric mean of the penalised summed IAE (rad s)")
    ax.set_ylabel("effort: geometric mean of the summed torque variation (N m/s)")
    ax.set_title("Pareto fronts on the training set (star: default gains)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(title="controller (front size)", fontsize=8)
    return fig


# --- command line ----------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``puma-tune``."""
    parser = argparse.ArgumentParser(
        prog="puma-tune",
        description="Tune every controller with one optimizer (Optuna TPE) and one budget; "
                    "select on a validation set, report on a test set.",
        epilog="Objective, penalties, scenario sets and noise: docs/tuning.md.")
    parser.add_argument("--controllers", default=",".join(DEFAULT_CONTROLLERS), metavar="LIST",
                        help="comma-separated registered controllers with a search space "
                             f"(default: {','.join(DEFAULT_CONTROLLERS)})")
    parser.add_argument("--import", dest="imports", action="append", default=[],
                        metavar="MODULE|FILE.py",
                        help="import a module or Python file first (your own registered "
                             "controller with a search space); repeatable")
    parser.add_argument("--trials", type=int, default=100, metavar="N",
                        help="trials per controller, trial 0 being the defaults (default 100)")
    parser.add_argument("--train-episodes", type=int, default=16, metavar="K",
                        help="randomized training episodes per trial (default 16)")
    parser.add_argument("--validation-episodes", type=int, default=32, metavar="N",
                        help="validation episodes (default 32)")
    parser.add_argument("--test-episodes", type=int, default=64, metavar="N",
                        help="test episodes, each run noise-free and noisy (default 64)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the samplers and of the scenario sets (default 0)")
    parser.add_argument("--batch-trials", type=int, default=DEFAULT_BATCH_TRIALS, metavar="B",
                        help="trials asked per controller per batched round (default "
                             f"{DEFAULT_BATCH_TRIALS})")
    parser.add_argument("--noise", action="store_true",
                        help="tune on measurements with encoder noise (q_std = "
                             f"{ENCODER_NOISE.q_std:g} rad, qd_std = {ENCODER_NOISE.qd_std:g} "
                             "rad/s)")
    parser.add_argument("--multi-objective", action="store_true",
                        help="minimise tracking and control effort (torque variation) "
                             "together; draws the Pareto fronts")
    parser.add_argument("--duration", type=float, metavar="SECONDS",
                        help="cut every episode to this length (quick runs and tests)")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="write the gain file, the record, the report (and the Pareto "
                             "figure) into DIR; the default storage lives there too")
    parser.add_argument("--storage", metavar="URL|FILE",
                        help="Optuna storage: a journal file (default DIR/studies.journal) or "
                             "an RDB URL such as sqlite:///studies.db")
    parser.add_argument("--study-name", metavar="NAME",
                        help="studies are named NAME-<controller> and the gain file NAME.json "
                             "(default: tuned, with -noisy and -pareto suffixes for those "
                             "modes)")
    parser.add_argument("--worker", type=int, default=0, metavar="K",
                        help="give each process working on the same studies its own K, so "
                             "their samplers differ (default 0)")
    parser.add_argument("--trials-only", action="store_true",
                        help="only run trials (a worker joining a study): no validation, "
                             "test or report")
    parser.add_argument("--quiet", action="store_true", help="no messages on stderr")
    return parser


def _record(argv: Sequence[str], args: argparse.Namespace, study_name: str,
            controllers: Sequence[str], sets: ScenarioSets, log: OptimizationLog,
            wall: dict[str, float]) -> dict[str, Any]:
    try:
        version = importlib.metadata.version("puma-faulty")
    except importlib.metadata.PackageNotFoundError:
        version = "unknown"
    import optuna

    return {"command": shlex.join(["puma-tune", *argv]), "study_name": study_name,
            "seed": args.seed,
            "package_version": version, "optuna_version": optuna.__version__,
            "objective": OBJECTIVE_DESCRIPTION,
            "effort": EFFORT_DESCRIPTION if args.multi_objective else None,
            "penalty": {"lost_error_rad": LOST_ERROR, "lost_margin_s": LOST_MARGIN},
            "constraint": {"nominal_bound_rad": NOMINAL_BOUND,
                           "after_s": NOMINAL_SETTLE_TIME},
            "budget": {"trials": args.trials, "train_episodes": args.train_episodes,
                       "batch_trials": args.batch_trials,
                       "validation_candidates": VALIDATION_CANDIDATES},
            "search_space": {c: {name: asdict(t) for name, t in search_space(c).items()}
                             for c in controllers},
            "scenario_sets": sets.describe(), "optimization": asdict(log),
            "wall_time_s": wall}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``puma-tune`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    say = None if args.quiet else sys.stderr
    try:
        agents.base.import_plugins(args.imports)  # the same --import as puma-eval
    except Exception as exc:  # noqa: BLE001 - any failure of the user's code is a usage error
        parser.error(f"--import: {type(exc).__name__}: {exc}")
    try:
        import optuna
    except ImportError:
        parser.error("puma-tune needs Optuna: pip install -e \".[tune]\"")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    for controller in controllers:
        if controller not in agents.available():
            parser.error(f"unknown controller {controller!r}; registered: {agents.available()}")
        try:
            search_space(controller)
        except ValueError as exc:
            parser.error(str(exc))
    for option in ("trials", "train_episodes", "validation_episodes", "test_episodes",
                   "batch_trials"):
        if getattr(args, option) < 1:
            parser.error(f"--{option.replace('_', '-')} must be >= 1")
    if args.out is None and args.storage is None:
        parser.error("give --out DIR (the storage defaults to DIR/studies.journal) or --storage")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    storage = open_storage(args.storage or args.out / "studies.journal")
    prefix = args.study_name or "tuned" + ("-noisy" if args.noise else "") + (
        "-pareto" if args.multi_objective else "")

    total_start = time.perf_counter()
    sets = scenario_sets(args.seed, args.train_episodes, args.validation_episodes,
                         args.test_episodes, noise=ENCODER_NOISE if args.noise else None,
                         duration=args.duration)
    try:
        studies = {c: open_study(c, storage, sets, prefix=prefix,
                                 multi_objective=args.multi_objective) for c in controllers}
    except ValueError as exc:
        parser.error(str(exc))
    log = optimize(studies, sets, trials=args.trials, seed=args.seed,
                   batch_trials=args.batch_trials, worker=args.worker,
                   multi_objective=args.multi_objective, say=say)
    if args.trials_only or args.out is None:
        if say is not None:
            print(f"puma-tune: {log.trials} trials in {log.wall_time_s:.1f} s", file=say)
        return 0
    start = time.perf_counter()
    selections = select(studies, sets)
    validation_time = time.perf_counter() - start
    start = time.perf_counter()
    tables = publication_tables(selections, sets)
    wall = {"optimization": log.wall_time_s, "validation": validation_time,
            "test": time.perf_counter() - start}
    wall["total"] = time.perf_counter() - total_start
    record = _record(argv, args, prefix, controllers, sets, log, wall)
    figure = None
    if args.multi_objective:
        figure = "pareto.png"
        pareto_figure(studies).savefig(args.out / figure, dpi=130)
    GainSet(name=prefix, controllers={c: s.gains for c, s in selections.items()}, metadata={
        "description": f"Gains selected by puma-tune ({prefix}): see docs/tuning.md",
        "study": {k: record[k] for k in ("command", "seed", "package_version", "objective",
                                         "penalty", "constraint", "budget", "search_space",
                                         "scenario_sets")},
    }).save(args.out / f"{prefix}.json")
    record["selections"] = {c: asdict(s) for c, s in selections.items()}
    record["tables"] = [t.to_dict() for t in tables]
    (args.out / "record.json").write_text(json.dumps(record, indent=2, allow_nan=False) + "\n",
                                          encoding="utf-8")
    report = report_markdown(record, selections, tables, figure)
    (args.out / "report.md").write_text(report, encoding="utf-8")
    print(report)
    if say is not None:
        print(f"puma-tune: done in {wall['total']:.0f} s; outputs in {args.out}", file=say)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
