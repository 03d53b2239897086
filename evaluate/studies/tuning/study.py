"""The Optuna studies of a tuning run: storage, creation or resumption, and the batched rounds.

Every controller has its own study, named ``"<prefix>-<controller>"``, in one Optuna storage (a
journal file or an RDB URL): a study resumes where it stopped, and several processes on one
storage share its trials. :func:`optimize` runs the trials in rounds through the ask-and-tell
interface: each round asks up to ``batch_trials`` trials of *every* study and scores them all
in one batched run (:func:`evaluate.studies.tuning.objective.score_candidates`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.registry import gains_class_of
from evaluate.studies.tuning.objective import (EFFORT_DESCRIPTION, NOMINAL_BOUND,
                                               OBJECTIVE_DESCRIPTION, ScenarioSets,
                                               score_candidates)
from evaluate.studies.tuning.space import default_point, suggest

__all__ = ["DEFAULT_BATCH_TRIALS", "OptimizationLog", "completed", "is_feasible", "open_storage",
           "open_study", "optimize", "study_config"]

#: Trials asked per controller in each batched round, by default.
DEFAULT_BATCH_TRIALS = 8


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
    """Whether a complete trial meets the nominal bound (:data:`NOMINAL_BOUND`)."""
    return trial.user_attrs["nominal_error"] < NOMINAL_BOUND
