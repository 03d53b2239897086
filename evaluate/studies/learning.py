"""The RL studies of ``docs/rl.md``: learned residuals and direct agents, every seed on a suite.

A study (:class:`StudyDesign`) trains SAC and PPO as residuals on chosen base laws and as
direct torque, every run of a configuration with the same budget of decisions; every run's
selected model (chosen on validation alone, :mod:`evaluate.studies.training`) is scored on the
frozen suite, and so is each base controller alone. :data:`FTC_V1` is the small study on the
ideal plant, :data:`FTC_V2` the one at a million decisions on the real arm, whose PPO
hyperparameters come from one pass over :data:`HYPERPARAMETER_CANDIDATES` on validation
(:data:`HYPERPARAMETER_PASS`). A run that finished is never redone, and a scored model never
scored again (``suite_scores.json`` beside the runs).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from agents import registry
from evaluate.running.dispatch import run_tasks
from evaluate.scoring.bootstrap import bootstrap_ci, interquartile_mean
from evaluate.scoring.seeds import improvement_probability, iqm_interval, performance_profile
from evaluate.studies import leaderboard
from evaluate.studies.training import (LEARNED_CONTROLLER, TrainingConfig, milestone_path,
                                       run_directory, train_run, validation_episodes,
                                       validation_score)
from puma_env.episodes import suites

__all__ = ["FTC_V1", "FTC_V2", "HYPERPARAMETER_CANDIDATES", "HYPERPARAMETER_PASS", "STUDIES",
           "StudyDesign", "analyse", "configurations", "hyperparameter_pass", "model_keys",
           "reference_of", "run_study", "shipped_choice", "suite_scores", "trained_base_gains",
           "validation_iqm", "with_chosen_hyperparameters"]

#: A configuration of a study: (algo, base or None for direct torque, base gains or None).
Configuration = tuple[str, str | None, str | None]


@dataclass(frozen=True)
class StudyDesign:
    """Everything that fixes a study's runs and what they are compared with.

    Attributes
    ----------
    name : str
        The study's name (its suite's, but for the hyperparameter pass).
    suite : str
        The frozen suite every selected model is scored on (test episodes).
    conditions : {"ideal", "real-arm"}
        The plant of training and validation (:data:`evaluate.studies.training.CONDITIONS`).
    budget : int
        Decisions per run, the same for every PPO run (SAC's in ``sac_budget``).
    validation_every : int
        Decisions between validations.
    validation_count : int
        Episodes of the validation set.
    milestones : tuple of int
        Budgets at which the selected-so-far model is kept and scored: the learning curve.
    seeds : dict
        Configuration -> seeds.
    best_law : (str, str)
        The reference of the direct agents: the suite's best law with its gain set.
    hyperparams : dict
        algo -> overrides of :data:`agents.learned.spec.DEFAULT_HYPERPARAMS`.
    sac_budget : int or None
        Decisions of a SAC run (network-bound), ``budget`` when None.
    """

    name: str
    suite: str
    conditions: str
    budget: int
    validation_every: int
    validation_count: int
    seeds: Mapping[Configuration, range]
    best_law: tuple[str, str]
    milestones: tuple[int, ...] = ()
    hyperparams: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    sac_budget: int | None = None

    def milestones_of(self, budget: int) -> tuple[int, ...]:
        """The milestones of a run of ``budget`` decisions: those below it, and the budget."""
        if not self.milestones:
            return ()
        return (*(m for m in self.milestones if m < budget), budget)

    def config(self, algo: str, base: str | None, gains: str | None,
               seed: int) -> TrainingConfig:
        """The training configuration of one run."""
        budget = self.sac_budget if algo == "sac" and self.sac_budget else self.budget
        return TrainingConfig(algo=algo, base=base, base_gains=gains, seed=seed,
                              timesteps=budget, validation_every=self.validation_every,
                              validation_count=self.validation_count,
                              conditions=self.conditions,
                              milestones=self.milestones_of(budget),
                              hyperparams=dict(self.hyperparams.get(algo, {})))


#: The first study (40 runs): on the ideal plant, 20 480 decisions each (10 PPO rollouts of 256
#: steps on 8 arms, 204 800 simulation steps at 1 ms and 10 ms decisions, 20 paper-length
#: episodes); a validation every 4 096 decisions. Residuals on ftc-v1's rank 1 of the time,
#: PID-SMC with the tuned gains (ten seeds), and on computed torque (five), direct (five).
FTC_V1 = StudyDesign(
    name="ftc-v1", suite="ftc-v1", conditions="ideal", budget=20_480, validation_every=4_096,
    validation_count=8, best_law=("pid_smc", "tuned"),
    seeds={**{(algo, "pid_smc", "tuned"): range(10) for algo in ("sac", "ppo")},
           **{(algo, "ctc", None): range(5) for algo in ("sac", "ppo")},
           **{(algo, None, None): range(5) for algo in ("sac", "ppo")}})

#: The candidates of the hyperparameter pass: the project's PPO defaults, and the SB3 zoo's
#: tuned PPO for ReacherBulletEnv-v0 (rl-baselines3-zoo, hyperparams/ppo.yml: a robot arm
#: reaching targets, 1e6 steps on 8 envs, as here; its ``normalize: true`` is left out: the
#: agent's features and reward are scaled by fixed, documented factors, docs/learned.md).
HYPERPARAMETER_CANDIDATES: dict[str, dict[str, Any]] = {
    "project": {},
    "zoo-reacher-bullet": {
        "n_steps": 512, "batch_size": 64, "gamma": 0.99, "gae_lambda": 0.9, "n_epochs": 20,
        "ent_coef": 0.0, "use_sde": True, "sde_sample_freq": 4, "max_grad_norm": 0.5,
        "vf_coef": 0.5, "learning_rate": 3e-5, "clip_range": 0.4,  # the zoo's lin_0.4: 0.4
        "policy_kwargs": {"log_std_init": -2.7, "ortho_init": False, "activation_fn": "ReLU",
                          "net_arch": {"pi": [256, 256], "vf": [256, 256]}}},
}

#: The study at a real budget, on the real arm (PumaFaulty-v1, ftc-v2's plant): PPO at a
#: million decisions, ten seeds, as residuals on ftc-v2's two strongest tuned laws (PID-SMC
#: and AFT2FTSMC with the tuned-robust gains), on computed torque (the model-based law that
#: friction and model error hurt most, with its best gains there, tuned-real), and direct. Its
#: PPO hyperparameters: the pass's choice (:func:`with_chosen_hyperparameters`).
FTC_V2 = StudyDesign(
    name="ftc-v2", suite="ftc-v2", conditions="real-arm", budget=1_000_000,
    validation_every=50_000, validation_count=16,
    milestones=(20_000, 100_000, 300_000, 1_000_000), best_law=("pid_smc", "tuned-robust"),
    seeds={("ppo", "pid_smc", "tuned-robust"): range(10),
           ("ppo", "aft2ftsmc", "tuned-robust"): range(10),
           ("ppo", "ctc", "tuned-real"): range(10),
           ("ppo", None, None): range(10)})

#: The one hyperparameter pass of FTC_V2, on validation alone: each candidate trains the
#: residual on the best law for 300 000 decisions with three seeds of their own (100-102, no
#: study run's); the candidate with the lower validation IQM over its seeds is the study's.
HYPERPARAMETER_PASS = replace(FTC_V2, name="ftc-v2-hyperparameters", budget=300_000,
                              milestones=(20_000, 100_000, 300_000),
                              seeds={("ppo", "pid_smc", "tuned-robust"): range(100, 103)})

STUDIES = {design.name: design for design in (FTC_V1, FTC_V2)}


def configurations(design: StudyDesign = FTC_V1) -> list[TrainingConfig]:
    """Every run of the study, seed by seed (the first seed of every configuration, then the
    second, ...): a study stopped early has as many seeds of each configuration as it could."""
    ordered = [sorted(seeds) for seeds in design.seeds.values()]
    return [design.config(*configuration, seed=seeds[k])
            for k in range(max(len(s) for s in ordered))
            for configuration, seeds in zip(design.seeds, ordered) if k < len(seeds)]


def run_study(out: str | os.PathLike[str], design: StudyDesign = FTC_V1, *,
              executor: Executor | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Train every run of ``design`` that has not finished (continuing interrupted ones);
    their results."""
    out = Path(out)
    runs = [(config, run_directory(out, config)) for config in configurations(design)]
    if executor is None:
        return [train_run(c, d, resume=True, progress=progress) for c, d in runs]
    futures = [executor.submit(train_run, c, d, resume=True) for c, d in runs]
    return [future.result() for future in futures]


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
        done = [train_run(c, d, resume=True, progress=progress) for _, c, d in jobs]
    else:
        done = [f.result() for f in [executor.submit(train_run, c, d, resume=True)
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


def with_chosen_hyperparameters(design: StudyDesign, chosen: str) -> StudyDesign:
    """``design`` with the PPO hyperparameters of the candidate ``chosen`` by the pass."""
    if chosen not in HYPERPARAMETER_CANDIDATES:
        raise ValueError(f"no hyperparameter candidate {chosen!r}; the candidates are "
                         f"{sorted(HYPERPARAMETER_CANDIDATES)}")
    return replace(design, hyperparams={**design.hyperparams,
                                        "ppo": HYPERPARAMETER_CANDIDATES[chosen]})
