"""The designs of the RL studies of ``docs/rl.md``: what each trains, on which plant, for how
long, with which seeds and hyperparameters, and what it is compared with.

:data:`FTC_V1` is the small study on the ideal plant, :data:`FTC_V2` the one at a million
decisions on the real arm, whose PPO hyperparameters come from one pass over
:data:`HYPERPARAMETER_CANDIDATES` on validation (:data:`HYPERPARAMETER_PASS`) and whose SAC
runs go to the most promising PPO configuration (:func:`with_sac`). Running and analysing
them: :mod:`evaluate.studies.learning`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

from evaluate.studies.training import TrainingConfig

__all__ = ["FTC_V1", "FTC_V2", "HYPERPARAMETER_CANDIDATES", "HYPERPARAMETER_PASS", "SAC_BUDGET",
           "SAC_SEEDS", "STUDIES", "Configuration", "StudyDesign", "configurations",
           "with_chosen_hyperparameters", "with_sac"]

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

#: SAC in the ftc-v2 study: network-bound (one gradient step per decision; about 85
#: decisions/s on one thread of the 2-core machine of docs/rl.md, 40 min a run), so 200 000
#: decisions and three seeds, on the PPO configuration that is most promising on validation
#: (:func:`most_promising`), with the project's SAC defaults (docs/learned.md).
SAC_BUDGET = 200_000
SAC_SEEDS = range(3)


def configurations(design: StudyDesign = FTC_V1) -> list[TrainingConfig]:
    """Every run of the study, seed by seed (the first seed of every configuration, then the
    second, ...): a study stopped early has as many seeds of each configuration as it could."""
    ordered = [sorted(seeds) for seeds in design.seeds.values()]
    return [design.config(*configuration, seed=seeds[k])
            for k in range(max(len(s) for s in ordered))
            for configuration, seeds in zip(design.seeds, ordered) if k < len(seeds)]


def with_sac(design: StudyDesign, base: str | None, gains: str | None) -> StudyDesign:
    """``design`` with SAC on the configuration ``(base, gains)``: :data:`SAC_SEEDS` runs of
    :data:`SAC_BUDGET` decisions."""
    return replace(design, seeds={**design.seeds, ("sac", base, gains): SAC_SEEDS},
                   sac_budget=SAC_BUDGET)


def with_chosen_hyperparameters(design: StudyDesign, chosen: str) -> StudyDesign:
    """``design`` with the PPO hyperparameters of the candidate ``chosen`` by the pass."""
    if chosen not in HYPERPARAMETER_CANDIDATES:
        raise ValueError(f"no hyperparameter candidate {chosen!r}; the candidates are "
                         f"{sorted(HYPERPARAMETER_CANDIDATES)}")
    return replace(design, hyperparams={**design.hyperparams,
                                        "ppo": HYPERPARAMETER_CANDIDATES[chosen]})
