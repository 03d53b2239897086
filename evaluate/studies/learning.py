"""The RL studies of ``docs/rl.md``, run and analysed: learned residuals and direct agents,
every seed on a suite.

A study (:class:`evaluate.studies.learning_designs.StudyDesign`) trains SAC and PPO as
residuals on chosen base laws and as direct torque, every run of a configuration with the
same budget of decisions; every run's selected model (chosen on validation alone,
:mod:`evaluate.studies.training`), at each milestone of its budget, is scored on the frozen
suite, and so is each base controller alone; the analysis gives IQMs, probabilities of
improvement and performance profiles over seeds. A run that finished is never redone, and a
scored model never scored again (``suite_scores.json`` beside the runs).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from collections import Counter
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agents import registry
from evaluate.running.dispatch import run_tasks
from evaluate.scoring.bootstrap import bootstrap_ci, interquartile_mean
from evaluate.scoring.seeds import improvement_probability, iqm_interval, performance_profile
from evaluate.studies import leaderboard
from evaluate.studies.learning_designs import (FTC_V1, FTC_V2, HYPERPARAMETER_CANDIDATES,
                                               HYPERPARAMETER_PASS, StudyDesign,
                                               configurations)
from evaluate.studies.training import (LEARNED_CONTROLLER, OtherCode, TrainingConfig,
                                       milestone_path, run_directory, train_run,
                                       validation_episodes, validation_score)
from puma_env.episodes import suites

__all__ = ["analyse", "continue_run", "hyperparameter_pass", "model_keys", "most_promising",
           "reference_of", "run_study", "shipped_choice", "suite_scores", "trained_base_gains",
           "validation_iqm"]


def run_study(out: str | os.PathLike[str], design: StudyDesign = FTC_V1, *,
              executor: Executor | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Train every run of ``design`` that has not finished (continuing interrupted ones, and
    starting again those whose checkpoint other code made); their results."""
    out = Path(out)
    runs = [(config, run_directory(out, config)) for config in configurations(design)]
    if executor is None:
        return [continue_run(c, d, progress=progress) for c, d in runs]
    futures = [executor.submit(continue_run, c, d) for c, d in runs]
    return [future.result() for future in futures]


def continue_run(config: TrainingConfig, directory: Path, *,
                 progress: bool = False) -> dict[str, Any]:
    """:func:`~evaluate.studies.training.train_run` resumed, or started again (said on stderr)
    when the code changed since its checkpoint: a study spans sessions, and one run is never
    trained by two codes."""
    try:
        return train_run(config, directory, resume=True, progress=progress)
    except OtherCode as stale:
        print(f"{stale}; starting it again", file=sys.stderr)
        return train_run(config, directory, restart=True, progress=progress)


def reference_of(config: TrainingConfig, base_gains: Mapping[str, Any] | None = None,
                 design: StudyDesign = FTC_V1) -> leaderboard.Row:
    """What a configuration is compared with: its base controller alone (with its gains), or,
    for a direct agent, the study's best law (:attr:`StudyDesign.best_law`).

    ``base_gains`` are the base's gains as the runs trained with them (their models' record,
    :func:`trained_base_gains`): a named set such as ``tuned`` may have been retuned since, and
    the reference must be the base the agents corrected.
    """
    if config.base and base_gains is not None:
        return leaderboard.Row(controller=config.base,
                               gains=f"{config.base_gains or 'default'} (as trained)",
                               policy_kwargs=dict(base_gains))
    base, gains = (config.base, config.base_gains) if config.base else design.best_law
    return leaderboard.Row(controller=base, gains=gains or "default",
                           policy_kwargs={} if gains is None else {"gains": gains})


def trained_base_gains(out: str | os.PathLike[str], config: TrainingConfig
                       ) -> dict[str, Any] | None:
    """The base gains a finished run of ``config`` trained with (its selected model's
    metadata), or None for a direct agent, a base without gains or a run without them."""
    if not config.base or config.base_gains is None:
        return None
    metadata = run_directory(out, config) / "selected.json"
    if not metadata.is_file():
        return None
    return json.loads(metadata.read_text(encoding="utf-8")).get("base_gains_values")


def _reference_key(row: leaderboard.Row) -> str:
    """The cache key of a reference: its name, gains and a digest of its gains' values (a
    named set retuned since must not find the scores of its old values)."""
    values = registry.make(row.controller, **row.policy_kwargs).gains.to_dict()
    text = json.dumps(values, sort_keys=True)
    return f"{row.controller}:{row.gains}:{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def model_keys(config: TrainingConfig) -> dict[int, str]:
    """Budget -> the key of a run's model at that budget in ``suite_scores.json``: the
    selected model (``<name>/seed-<k>``) for a run without milestones, else the model kept
    at each milestone (``<name>/seed-<k>@<decisions>``)."""
    key = str(run_directory(Path(""), config))
    if not config.milestones:
        return {config.timesteps: key}
    return {budget: f"{key}@{budget}" for budget in config.milestones}


def _model_path(out: Path, config: TrainingConfig, budget: int) -> Path:
    run = run_directory(out, config)
    return run / "selected.zip" if not config.milestones else milestone_path(run, budget)


def suite_scores(out: str | os.PathLike[str], results: Sequence[Mapping[str, Any]],
                 design: StudyDesign = FTC_V1, *, workers: int = 1,
                 progress: bool = False) -> dict[str, Any]:
    """Per run (at each milestone, :func:`model_keys`), and per base controller alone (as
    the runs trained with it, :func:`reference_of`): the suite's family scores and score, and
    each configuration's reference (``"references"``).

    Scores already in ``out/suite_scores.json`` (keyed by :func:`model_keys`, and by the
    base's name, gains and their digest) are kept; only the missing ones are run.
    """
    out = Path(out)
    path = out / "suite_scores.json"
    done: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}
    suite = suites.load(design.suite)
    rows: dict[str, leaderboard.Row] = {}
    for result in results:
        config = TrainingConfig.from_dict(result["config"])
        for budget, key in model_keys(config).items():
            rows[key] = leaderboard.Row(LEARNED_CONTROLLER, key, {
                "model_path": str(_model_path(out, config, budget))})
    trained = {}
    for result in results:
        config = TrainingConfig.from_dict(result["config"])
        trained.setdefault(config.name, trained_base_gains(out, config))
    references = {}
    for config in configurations(design):
        row = reference_of(config, trained.get(config.name), design)
        rows[_reference_key(row)] = row
        references[config.name] = {"key": _reference_key(row), "controller": row.controller,
                                   "gains": row.gains, "policy_kwargs": row.policy_kwargs}
    missing = [key for key in rows if key not in done]
    if missing:
        episodes = suite.episodes()
        tasks = leaderboard.suite_tasks(episodes, [rows[k] for k in missing])
        ran = run_tasks(tasks, workers=workers, progress=progress)
        costs = leaderboard.episode_costs(ran, [s.duration for _, s, _ in episodes],
                                          len(missing))
        lost = np.array([r.status != "ok" for r in ran]).reshape(len(episodes), len(missing))
        scored = leaderboard.score(costs, [name for name, _, _ in episodes])
        for r, key in enumerate(missing):
            done[key] = {"score": float(scored.score[r]),
                         "families": dict(zip(scored.families,
                                              scored.family_scores[r].tolist())),
                         "lost": int(lost[:, r].sum())}
        partial = path.with_name(path.name + ".partial")
        partial.write_text(json.dumps(done, indent=2) + "\n")
        os.replace(partial, path)
    return {"suite": design.suite, "checksum": suite.checksum(), "rows": done,
            "references": references}


def _on_test(seeds: Sequence[Mapping[str, Any]], reference: Mapping[str, Any]
             ) -> dict[str, Any]:
    """The runs' suite scores at one budget against the reference's: the IQM over seeds with
    its interval, and the probability of improving on the reference (per family)."""
    families = list(reference["families"])
    x = np.log([[s["families"][f] for f in families] for s in seeds])
    y = np.log([[reference["families"][f] for f in families]])
    iqm, interval = iqm_interval(np.log([s["score"] for s in seeds]))
    p, p_interval = improvement_probability(x, y)
    return {"scores": [s["score"] for s in seeds], "lost": [s["lost"] for s in seeds],
            "iqm": float(np.exp(iqm)),
            "iqm_ci": [None if interval.low is None else float(np.exp(interval.low)),
                       None if interval.high is None else float(np.exp(interval.high))],
            "improvement_probability": p, "improvement_ci": [p_interval.low, p_interval.high]}


def analyse(results: Sequence[Mapping[str, Any]], scores: Mapping[str, Any],
            design: StudyDesign = FTC_V1) -> dict[str, Any]:
    """Per configuration: its runs' suite scores, their IQM with a 95 % interval, the
    probability of improving on the base alone (per family, the runs against the base's one
    deterministic run), at the full budget and (``"budgets"``) at each milestone, and the
    learning curve (validation IQM and interval over seeds)."""
    rows = scores["rows"]
    by_name: dict[str, list[Mapping[str, Any]]] = {}
    for result in results:
        by_name.setdefault(result["name"], []).append(result)
    reference_validation: dict[str, float] = {}  # several configurations share a reference
    out = {}
    for name, runs in by_name.items():
        configs = [TrainingConfig.from_dict(r["config"]) for r in runs]
        known = scores["references"][name]
        base = leaderboard.Row(known["controller"], known["gains"], known["policy_kwargs"])
        reference = rows[known["key"]]
        if _reference_key(base) not in reference_validation:
            reference_validation[_reference_key(base)] = validation_score(
                base.controller, base.policy_kwargs, validation_episodes(
                    configs[0].validation_count, configs[0].conditions))["score"]
        budgets = {budget: _on_test([rows[model_keys(c)[budget]] for c in configs], reference)
                   for budget in model_keys(configs[0])}
        final = [rows[model_keys(c)[configs[0].timesteps]] for c in configs]
        out[name] = {
            "config": {k: v for k, v in configs[0].to_dict().items() if k != "seed"},
            "seeds": [c.seed for c in configs],
            **budgets[configs[0].timesteps],
            "budgets": {str(budget): test for budget, test in budgets.items()},
            "reference": {"controller": base.controller, "gains": base.gains,
                          "score": reference["score"]},
            "reference_validation_score": reference_validation[_reference_key(base)],
            "decisions": runs[0]["decisions"],
            "simulation_steps": runs[0]["simulation_steps"],
            "wall_time_s": [r["wall_time_s"] for r in runs],
            "curve": _curve(runs),
            "profile": _profile(final, reference),
        }
    return out


#: Thresholds of the performance profiles: a run's family score over its reference's.
PROFILE_THRESHOLDS = np.geomspace(0.25, 4.0, 33)


def _profile(seeds: Sequence[Mapping[str, Any]], reference: Mapping[str, Any]
             ) -> dict[str, list[float | None]]:
    """The performance profile of the runs' family scores over the reference's
    (:func:`evaluate.scoring.seeds.performance_profile`) at :data:`PROFILE_THRESHOLDS`."""
    families = list(reference["families"])
    ratios = [[s["families"][f] / reference["families"][f] for f in families] for s in seeds]
    fraction, intervals = performance_profile(ratios, PROFILE_THRESHOLDS)
    return {"thresholds": PROFILE_THRESHOLDS.tolist(), "fraction": fraction.tolist(),
            "low": [i.low for i in intervals], "high": [i.high for i in intervals]}


def _curve(runs: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Validation score over seeds at each validation: IQM, 95 % percentile interval over
    seeds (bootstrap), the median wall time."""
    points = []
    for i in range(min(len(r["validation"]) for r in runs)):
        entries = [r["validation"][i] for r in runs]
        logs = np.log([e["score"] for e in entries])
        interval = bootstrap_ci(logs, method="percentile")[0]
        points.append({
            "decisions": entries[0]["decisions"],
            "simulation_steps": entries[0]["simulation_steps"],
            "wall_time_s": float(np.median([e["wall_time_s"] for e in entries])),
            "iqm": float(np.exp(interquartile_mean(logs))),
            "low": None if interval.low is None else float(np.exp(interval.low)),
            "high": None if interval.high is None else float(np.exp(interval.high))})
    return points


def validation_iqm(runs: Sequence[Mapping[str, Any]]) -> float:
    """The IQM over runs of their validation scores (the score of each run's selected
    model): what the hyperparameter pass and the shipped choice compare."""
    return float(np.exp(interquartile_mean(np.log([r["validation_score"] for r in runs]))))


def shipped_choice(results: Sequence[Mapping[str, Any]]) -> Mapping[str, Any]:
    """The run that ships, chosen on validation alone: of the configuration with the lowest
    IQM over its seeds of the validation score, the seed with the lowest validation score."""
    by_name: dict[str, list[Mapping[str, Any]]] = {}
    for result in results:
        by_name.setdefault(result["name"], []).append(result)
    best = min(by_name.values(), key=validation_iqm)
    return min(best, key=lambda r: r["validation_score"])


def hyperparameter_pass(out: str | os.PathLike[str], *, executor: Executor | None = None,
                        progress: bool = False) -> dict[str, Any]:
    """Run (or continue) :data:`HYPERPARAMETER_PASS` for every candidate of
    :data:`HYPERPARAMETER_CANDIDATES` (``out/<candidate>/...``) and choose on validation: per
    candidate, its runs' validation IQM; ``"chosen"``, the candidate with the lowest."""
    out = Path(out)
    designs = {name: replace(HYPERPARAMETER_PASS, hyperparams={"ppo": candidate})
               for name, candidate in HYPERPARAMETER_CANDIDATES.items()}
    jobs = [(name, config, run_directory(out / name, config))
            for name, design in designs.items() for config in configurations(design)]
    if executor is None:
        done = [continue_run(c, d, progress=progress) for _, c, d in jobs]
    else:
        done = [f.result() for f in [executor.submit(continue_run, c, d)
                                     for _, c, d in jobs]]
    by_candidate: dict[str, list[dict[str, Any]]] = {name: [] for name in designs}
    for (name, _, _), result in zip(jobs, done):
        by_candidate[name].append(result)
    summary = {name: {"hyperparams": HYPERPARAMETER_CANDIDATES[name],
                      "seeds": [r["config"]["seed"] for r in runs],
                      "validation_scores": [r["validation_score"] for r in runs],
                      "validation_iqm": validation_iqm(runs),
                      "wall_time_s": [r["wall_time_s"] for r in runs],
                      "curve": _curve(runs)}
               for name, runs in by_candidate.items()}
    chosen = min(summary, key=lambda name: summary[name]["validation_iqm"])
    return {"design": {"budget": HYPERPARAMETER_PASS.budget,
                       "seeds": sorted({s for r in HYPERPARAMETER_PASS.seeds.values()
                                        for s in r}),
                       "configuration": [list(c) for c in HYPERPARAMETER_PASS.seeds],
                       "validation_count": HYPERPARAMETER_PASS.validation_count,
                       "conditions": HYPERPARAMETER_PASS.conditions},
            "candidates": summary, "chosen": chosen}


def most_promising(results: Sequence[Mapping[str, Any]],
                   design: StudyDesign = FTC_V2) -> dict[str, Any]:
    """The PPO configuration of ``design`` that improves most on its reference on validation
    alone: the lowest ratio of its runs' validation IQM (:func:`validation_iqm`) to the
    reference's own validation score (its base alone; the best law for a direct agent), with
    every configuration's ratio. ``results`` must hold every PPO run of the design."""
    by_name: dict[str, list[Mapping[str, Any]]] = {}
    for result in results:
        if result["config"]["algo"] == "ppo":
            by_name.setdefault(result["name"], []).append(result)
    planned = Counter(c.name for c in configurations(design) if c.algo == "ppo")
    if Counter({name: len(runs) for name, runs in by_name.items()}) != planned:
        raise ValueError(f"most_promising needs every PPO run of the design finished: "
                         f"{sum(planned.values())} planned, {sum(map(len, by_name.values()))} "
                         f"given")
    ratios = {}
    for name, runs in by_name.items():
        config = TrainingConfig.from_dict(runs[0]["config"])
        reference = reference_of(config, None, design)
        base = validation_score(reference.controller, reference.policy_kwargs,
                                validation_episodes(config.validation_count, config.conditions))
        ratios[name] = {"validation_iqm": validation_iqm(runs), "reference": reference.controller,
                        "reference_gains": reference.gains,
                        "reference_validation_score": base["score"],
                        "ratio": validation_iqm(runs) / base["score"]}
    chosen = min(ratios, key=lambda name: ratios[name]["ratio"])
    config = TrainingConfig.from_dict(by_name[chosen][0]["config"])
    return {"chosen": chosen, "base": config.base, "base_gains": config.base_gains,
            "ratios": ratios}
