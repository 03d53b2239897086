"""The Optuna studies of a tuning run: storage, creation or resumption, and the batched rounds.

Every controller has its own study, named ``"<prefix>-<controller>"``, in one Optuna storage (a
journal file or an RDB URL): a study resumes where it stopped, and several processes on one
storage share its trials. :func:`optimize` runs the trials in rounds through the ask-and-tell
interface: each round asks up to ``batch_trials`` trials of *every* study and scores them all
in one batched run (:func:`evaluate.studies.tuning.objective.score_candidates`).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import socket
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from agents.gains import Tunable
from agents.registry import gains_class_of
from evaluate.studies.tuning.objective import (EFFORT_DESCRIPTION, NOMINAL_BOUND,
                                               OBJECTIVE_DESCRIPTION, ScenarioSets,
                                               score_candidates)
from evaluate.studies.tuning.space import (default_point, distributions, search_space, suggest,
                                           widened)

__all__ = ["DEFAULT_BATCH_TRIALS", "MAX_WIDENINGS", "RETRIED", "STALE_AFTER_S",
           "TRIALS_PER_DIMENSION", "WIDENING_SHARE", "OptimizationLog", "Stage", "budget",
           "budget_rule", "completed", "fail_stale_trials", "is_feasible", "open_storage",
           "open_study", "optimize", "study_config"]

#: Trials asked per controller in each batched round, by default.
DEFAULT_BATCH_TRIALS = 8
#: Trials of a first stage per dimension of the controller's space.
TRIALS_PER_DIMENSION = 12
#: A widened stage adds this share of the first stage's budget.
WIDENING_SHARE = 1 / 3
#: At most this many widened stages follow the first.
MAX_WIDENINGS = 2
#: Seconds after which a RUNNING trial whose process cannot be checked (another host's, or
#: one without a PID) is failed as stale, and run again.
STALE_AFTER_S = 6 * 3600.0
#: The user attribute of a trial failed because its run stopped (an interrupt, a killed
#: worker): why. Such a trial does not count in the budget, so a rerun runs it again.
RETRIED = "retried"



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


def budget_rule(trials_per_dimension: int = TRIALS_PER_DIMENSION) -> str:
    """The budget rule, stated before the runs and applied to every controller alike."""
    return (f"{trials_per_dimension} trials per dimension of the search space (trial 0 = the "
            "defaults); when the best feasible training trial then sits within 2 % of a bound "
            "of a log range, that range is widened 10 times beyond the bound and a third of "
            "the first budget is added (the trials so far copied into the widened study), at "
            f"most {MAX_WIDENINGS} times; linear ranges are not widened")


def budget(controller: str, trials_per_dimension: int = TRIALS_PER_DIMENSION) -> int:
    """Trials of a controller's first stage: ``trials_per_dimension`` x its space's dimension
    (:data:`BUDGET_RULE`)."""
    return trials_per_dimension * len(search_space(controller))


@dataclass
class Stage:
    """The study of one controller on one range of its space.

    Attributes
    ----------
    controller : str
    study : optuna.Study
        Named ``"<prefix>-<controller>"`` for the first stage, ``"...-widened-<k>-<ranges>"``
        after ``k`` widenings (``ranges``: a digest of the widened space); a widened study
        holds copies of every trial of the one before.
    space : dict of str to Tunable
        The ranges of this stage (the declared space, widened ``widening`` times).
    trials : int
        Trials the study holds when the stage is done (copies included).
    widening : int
    """

    controller: str
    study: Any
    space: dict[str, Tunable]
    trials: int
    widening: int = 0


def _create(name: str, storage: Any, sets: ScenarioSets, multi_objective: bool,
            space: Mapping[str, Tunable]) -> Any:
    import optuna

    study = optuna.create_study(
        storage=storage, study_name=name, load_if_exists=True,
        directions=["minimize", "minimize"] if multi_objective else ["minimize"])
    config = {**study_config(sets, multi_objective),
              "space": {k: asdict(t) for k, t in space.items()}}
    recorded = study.user_attrs.get("config")
    if recorded is None:
        study.set_user_attr("config", config)
    elif recorded != config:
        raise ValueError(f"study {name!r} in this storage was run with another "
                         f"configuration: {recorded} (now {config}); use another --study-name "
                         "or storage")
    return study


def open_study(controller: str, storage: Any, sets: ScenarioSets, *, prefix: str,
               multi_objective: bool, trials_per_dimension: int = TRIALS_PER_DIMENSION
               ) -> Stage:
    """Create or load the first stage of ``controller``'s study in ``storage``, with trial 0
    (the defaults) enqueued.

    The study is named ``"<prefix>-<controller>"``; it records :func:`study_config` and its
    space, and refuses to resume under another one.
    """
    space = search_space(controller)
    study = _create(f"{prefix}-{controller}", storage, sets, multi_objective, space)
    study.enqueue_trial(default_point(controller), skip_if_exists=True)
    return Stage(controller, study, space, budget(controller, trials_per_dimension))


def _best(study: Any) -> Any:
    """The feasible complete trial of lowest objective (trial 0 if none is feasible)."""
    trials = completed(study)
    feasible = [t for t in trials if is_feasible(t)] or trials[:1]
    return min(feasible, key=lambda t: t.user_attrs["objective"])


def _widen(stage: Stage, storage: Any, sets: ScenarioSets, multi_objective: bool,
           trials_per_dimension: int) -> Stage | None:
    """The next stage of ``stage``: the ranges its best trial sits near widened
    (:func:`evaluate.studies.tuning.space.widened`), every trial copied into a new study, and
    :data:`WIDENING_SHARE` of the first stage's budget more; None when no range is widened or
    after :data:`MAX_WIDENINGS`."""
    import optuna
    from optuna.trial import TrialState

    space = widened(stage.space, _best(stage.study).params)
    if space is None or stage.widening >= MAX_WIDENINGS:
        return None
    base = stage.study.study_name.split("-widened-")[0]
    # the ranges in the name: a rerun with a larger budget may widen other ranges
    ranges = hashlib.sha256(json.dumps({k: asdict(t) for k, t in space.items()},
                                       sort_keys=True).encode()).hexdigest()[:8]
    study = _create(f"{base}-widened-{stage.widening + 1}-{ranges}", storage, sets,
                    multi_objective, space)
    copied = [t for t in stage.study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    if not study.trials:
        dists = distributions(space)
        for t in copied:
            study.add_trial(optuna.trial.create_trial(
                params=t.params, distributions=dists, values=t.values,
                user_attrs=t.user_attrs, system_attrs=t.system_attrs))
    extra = math.ceil(WIDENING_SHARE * budget(stage.controller, trials_per_dimension))
    return Stage(stage.controller, study, space, len(copied) + extra, stage.widening + 1)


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
    widenings: dict[str, list[dict[str, Any]]] = field(default_factory=dict)


def optimize(stages: dict[str, Stage], sets: ScenarioSets, *, seed: int, storage: Any,
             batch_trials: int = DEFAULT_BATCH_TRIALS, worker: int = 0,
             multi_objective: bool = False,
             trials_per_dimension: int = TRIALS_PER_DIMENSION,
             say: Any = None) -> OptimizationLog:
    """Run every controller's stages until its budget is spent, in rounds of one batched
    evaluation; ``stages`` is updated in place to each controller's last stage.

    Each round asks up to ``batch_trials`` trials of every stage that has fewer than its
    ``trials`` (trials another process is running count), builds their gains, scores them all
    on the training set and the nominal episode in one :func:`score_candidates` call, and tells
    each study its values: the objective (and the effort, ``multi_objective``), with the
    score's parts as user attributes and the nominal bound as the trial's constraint. A stage
    whose budget is spent is followed by a widened one when its best trial sits near a bound
    (:func:`_widen`), the same rule for every controller.
    """
    log = OptimizationLog()
    start = time.perf_counter()

    def counts() -> tuple[int, int]:  # (trials complete, trials planned) of every stage
        return (sum(len(completed(stage.study)) for stage in stages.values()),
                sum(stage.trials for stage in stages.values()))

    done, planned = counts()
    # the bar counts complete trials (a resumed study starts at its count); its total grows
    # when a stage is widened, and the ETA follows
    with tqdm(total=planned, initial=done, unit="trial", desc=f"puma-tune seed {seed}",
              file=say, disable=say is None, dynamic_ncols=True) as bar:
        while _round(stages, sets, log, seed=seed, storage=storage, batch_trials=batch_trials,
                     worker=worker, multi_objective=multi_objective,
                     trials_per_dimension=trials_per_dimension, say=say):
            done, bar.total = counts()
            bar.update(done - bar.n)
    log.wall_time_s = time.perf_counter() - start
    return log


def _round(stages: dict[str, Stage], sets: ScenarioSets, log: OptimizationLog, *, seed: int,
           storage: Any, batch_trials: int, worker: int, multi_objective: bool,
           trials_per_dimension: int, say: Any) -> bool:
    """One round of :func:`optimize`: trials asked, scored and told, or the stages widened;
    False when there is nothing left to do.

    Whatever stops the round (an interrupt above all), the trials it asked and did not tell
    are failed for a retry (:func:`_give_back`): none is left RUNNING.
    """
    from optuna.trial import TrialState

    asked = []
    told: set[int] = set()
    try:
        for controller, stage in stages.items():
            fail_stale_trials(stage.study)
            started = sum(RETRIED not in t.user_attrs for t in stage.study.get_trials(
                deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING,
                                        TrialState.FAIL, TrialState.PRUNED)))
            room = min(batch_trials, stage.trials - started)
            if room <= 0:
                continue
            stage.study.sampler = _sampler(seed, worker, len(stage.study.trials))
            for _ in range(room):
                trial = stage.study.ask()
                asked.append((controller, stage.study, trial, {}))
                trial.set_user_attr("host", socket.gethostname())
                trial.set_user_attr("pid", os.getpid())
                try:
                    gains = gains_class_of(controller).from_multipliers(
                        suggest(trial, stage.space))
                except ValueError as exc:  # a search space that reaches invalid gains
                    trial.set_user_attr("error", str(exc))
                    stage.study.tell(trial, state=TrialState.FAIL)
                    asked.pop()
                    continue
                asked[-1] = (controller, stage.study, trial, gains.to_dict())
        if not asked:
            return _widen_all(stages, sets, log, storage=storage,
                              multi_objective=multi_objective,
                              trials_per_dimension=trials_per_dimension, say=say)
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
            told.add(trial.number)
    except BaseException as stop:  # re-raised, after the trials are given back
        for _, study, trial, _ in asked:
            if trial.number not in told:
                _give_back(study, trial, f"its run stopped ({type(stop).__name__})")
        raise
    log.rounds += 1
    log.trials += len(asked)
    log.episodes += len(asked) * (len(sets.train) + 1)
    log.arm_steps += len(asked) * (sum(s.num_steps for s, _ in sets.train)
                                   + sets.nominal.num_steps)
    if say is not None:
        tqdm.write(f"puma-tune: round {log.rounds}: {len(asked)} trials "
                   f"({len(asked) * (len(sets.train) + 1)} episodes) in "
                   f"{time.perf_counter() - round_start:.1f} s", file=say)
    return True


def _widen_all(stages: dict[str, Stage], sets: ScenarioSets, log: OptimizationLog, *,
               storage: Any, multi_objective: bool, trials_per_dimension: int,
               say: Any) -> bool:
    """Replace every stage whose budget is spent by its widened stage (:func:`_widen`);
    False when none is."""
    grown = {c: _widen(stage, storage, sets, multi_objective, trials_per_dimension)
             for c, stage in stages.items()
             if len(completed(stage.study)) >= stage.trials}
    grown = {c: g for c, g in grown.items() if g is not None}
    for controller, stage in grown.items():
        log.widenings.setdefault(controller, []).append(
            {"study": stage.study.study_name, "trials": stage.trials,
             "space": {k: asdict(t) for k, t in stage.space.items()}})
        if say is not None:
            changed = [k for k in stage.space if stage.space[k] != stages[controller].space[k]]
            tqdm.write(f"puma-tune: {controller}: best trial near the edge of "
                       f"{', '.join(changed)}; widened (stage {stage.widening})", file=say)
    stages.update(grown)
    return bool(grown)


def _give_back(study: Any, trial: Any, why: str) -> None:
    """Fail ``trial`` (live or frozen) for a retry: marked :data:`RETRIED` with ``why``, so
    it does not count in the budget; an enqueued trial (the defaults) is enqueued again."""
    from optuna.trial import TrialState

    storage = study._storage  # a study's storage: no public accessor in Optuna
    storage.set_trial_user_attr(trial._trial_id, RETRIED, why)
    fixed = storage.get_trial(trial._trial_id).system_attrs.get("fixed_params")
    study.tell(trial.number, state=TrialState.FAIL)
    if fixed is not None:
        study.enqueue_trial(fixed)


def fail_stale_trials(study: Any, now: float | None = None) -> list[int]:
    """Fail for a retry every RUNNING trial of ``study`` whose process is gone: one of this
    host whose PID is dead, or one older than :data:`STALE_AFTER_S` whose process cannot be
    checked (another host's, or without a PID); returns their numbers."""
    from optuna.trial import TrialState

    now = time.time() if now is None else now
    host = socket.gethostname()
    stale = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        pid = trial.user_attrs.get("pid")
        if trial.user_attrs.get("host") == host and isinstance(pid, int):
            gone = not _alive(pid)
            why = f"its worker (PID {pid} on {host}) is gone"
        else:
            started = trial.datetime_start.timestamp() if trial.datetime_start else now
            gone = now - started > STALE_AFTER_S
            why = f"RUNNING for more than {STALE_AFTER_S:g} s"
        if gone:
            _give_back(study, trial, why)
            stale.append(trial.number)
    return stale


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def completed(study: Any) -> list[Any]:
    """The study's complete trials, in trial order."""
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def is_feasible(trial: Any) -> bool:
    """Whether a complete trial meets the nominal bound (:data:`NOMINAL_BOUND`)."""
    return trial.user_attrs["nominal_error"] < NOMINAL_BOUND
