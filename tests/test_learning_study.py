"""The RL study's bookkeeping on synthetic runs: the design, the analysis over seeds, the
report, and the run that ships (chosen on validation alone)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from evaluate.reporting.learning import (curves_figure, hyperparameter_markdown,
                                         profiles_figure, study_markdown)
from evaluate.studies import learning, learning_designs
from evaluate.studies.training import TrainingConfig, run_directory


@pytest.mark.parametrize("design, counts", [
    (learning_designs.FTC_V1, {"sac-pid_smc-tuned": 10, "ppo-pid_smc-tuned": 10, "sac-ctc": 5,
                       "ppo-ctc": 5, "sac-direct": 5, "ppo-direct": 5}),
    (learning_designs.FTC_V2, {"ppo-pid_smc-tuned-robust": 10, "ppo-aft2ftsmc-tuned-robust": 10,
                       "ppo-ctc-tuned-real": 10, "ppo-direct": 10})], ids=["ftc-v1", "ftc-v2"])
def test_the_design_gives_every_configuration_its_seeds_and_one_budget(design, counts):
    runs = learning_designs.configurations(design)
    found = {}
    for c in runs:
        found[c.name] = found.get(c.name, 0) + 1
    assert found == counts
    assert {c.timesteps for c in runs} == {design.budget}
    assert {c.conditions for c in runs} == {design.conditions}
    assert [c.seed for c in runs[:len(counts)]] == [0] * len(counts)  # a cut study keeps balance
    for c in runs:  # the learning curve's budgets end at the run's own
        assert c.milestones == (() if not design.milestones else (*design.milestones[:-1],
                                                                   design.budget))


def test_the_hyperparameter_pass_trains_on_seeds_no_study_run_has():
    """The pass chooses on validation with runs of its own: no seed of the study's runs."""
    passed = learning_designs.configurations(learning_designs.HYPERPARAMETER_PASS)
    study = learning_designs.configurations(learning_designs.FTC_V2)
    assert {c.seed for c in passed}.isdisjoint({c.seed for c in study})
    assert {c.conditions for c in passed} == {"real-arm"}
    chosen = learning_designs.with_chosen_hyperparameters(learning_designs.FTC_V2,
                                                          "zoo-reacher-bullet")
    assert learning_designs.configurations(chosen)[0].hyperparams["learning_rate"] == 3e-5
    with pytest.raises(ValueError, match="no hyperparameter candidate 'zoo'"):
        learning_designs.with_chosen_hyperparameters(learning_designs.FTC_V2, "zoo")


def _result(config: TrainingConfig, validation: list[float]) -> dict:
    log = [{"decisions": 4096 * (k + 1), "simulation_steps": 40960 * (k + 1),
            "wall_time_s": 10.0 * (k + 1), "score": s, "lost": 0}
           for k, s in enumerate(validation)]
    return {"config": config.to_dict(), "name": config.name, "decisions": 8192,
            "simulation_steps": 81920, "wall_time_s": 20.0, "validation": log,
            "validation_score": min(validation),
            "selected_decisions": log[validation.index(min(validation))]["decisions"]}


@pytest.fixture(scope="module")
def synthetic():
    """Three seeds of a PPO residual on CTC: better than CTC alone on family a, worse on b."""
    configs = [TrainingConfig(algo="ppo", base="ctc", base_gains=None, seed=k) for k in range(3)]
    results = [_result(c, [0.5 - 0.1 * k, 0.45]) for k, c in enumerate(configs)]
    rows = {str(run_directory(Path(""), c)): {"score": 1.0 + 0.1 * c.seed, "lost": c.seed,
                                              "families": {"a": 0.5, "b": 3.0}}
            for c in configs}
    rows["ctc:default:x"] = {"score": math.sqrt(2.0), "lost": 0,
                             "families": {"a": 1.0, "b": 2.0}}
    references = {"ppo-ctc": {"key": "ctc:default:x", "controller": "ctc", "gains": "default",
                              "policy_kwargs": {}}}
    return results, {"suite": "ftc-v1", "checksum": "x", "rows": rows,
                     "references": references}


def test_a_residual_is_compared_with_the_base_gains_it_trained_with(tmp_path):
    """A named gain set may be retuned after training: the reference is the recorded base."""
    config = TrainingConfig(algo="ppo", base="pid_smc", base_gains="tuned", seed=0)
    run = run_directory(tmp_path, config)
    run.mkdir(parents=True)
    values = {"kp": [1.0, 2.0, 3.0]}
    (run / "selected.json").write_text('{"base_gains_values": {"kp": [1.0, 2.0, 3.0]}}')
    assert learning.trained_base_gains(tmp_path, config) == values
    row = learning.reference_of(config, values)
    assert (row.controller, row.gains, row.policy_kwargs) == (
        "pid_smc", "tuned (as trained)", values)
    assert learning.reference_of(config).policy_kwargs == {"gains": "tuned"}
    direct = TrainingConfig(algo="ppo", base=None, base_gains=None, seed=0)
    assert learning.trained_base_gains(tmp_path, direct) is None


def test_the_analysis_over_seeds(synthetic):
    results, scores = synthetic
    analysis = learning.analyse(results, scores)["ppo-ctc"]
    assert analysis["seeds"] == [0, 1, 2] and analysis["lost"] == [0, 1, 2]
    assert analysis["scores"] == [1.0, 1.1, 1.2]
    assert analysis["iqm"] == pytest.approx(math.exp(sum(math.log(x) for x in (1.0, 1.1, 1.2))
                                                     / 3))  # under 4 seeds the IQM is the mean
    assert analysis["iqm_ci"][0] <= analysis["iqm"] <= analysis["iqm_ci"][1]
    # every seed beats CTC on family a and loses on b: P(improvement) = (1 + 0) / 2
    assert analysis["improvement_probability"] == 0.5
    assert analysis["reference"] == {"controller": "ctc", "gains": "default",
                                     "score": math.sqrt(2.0)}
    assert analysis["reference_validation_score"] > 0.0
    assert [p["simulation_steps"] for p in analysis["curve"]] == [40960, 81920]
    assert analysis["curve"][1]["iqm"] == pytest.approx(0.45)


def test_the_report_and_its_figure(synthetic, tmp_path):
    results, scores = synthetic
    analysis = learning.analyse(results, scores)
    text = study_markdown(analysis)
    assert "| ppo-ctc | 3 | 1.097" in text and "| ctc (default) | 1.414 | 0.50" in text
    curves_figure(analysis).savefig(tmp_path / "curves.png")
    assert (tmp_path / "curves.png").stat().st_size > 10_000
    profile = analysis["ppo-ctc"]["profile"]
    # every seed: family a at half CTC's, b at 1.5 times: at or below 1 on one family in two
    at_one = profile["thresholds"].index(1.0)
    assert profile["fraction"][at_one] == 0.5 and profile["fraction"][0] == 0.0
    assert profile["fraction"][-1] == 1.0
    profiles_figure(analysis).savefig(tmp_path / "profiles.png")
    assert (tmp_path / "profiles.png").stat().st_size > 10_000


def test_the_hyperparameter_pass_report_names_the_choice():
    summary = {"design": {"budget": 300000, "conditions": "real-arm", "seeds": [100, 101],
                          "validation_count": 16},
               "candidates": {"a": {"validation_scores": [0.03, 0.031], "validation_iqm": 0.0305,
                                    "wall_time_s": [90.0, 95.0]},
                              "b": {"validation_scores": [0.02, 0.04], "validation_iqm": 0.0283,
                                    "wall_time_s": [300.0, 310.0]}}, "chosen": "b"}
    text = hyperparameter_markdown(summary)
    assert "| b | 0.02, 0.04 | 0.0283 | 300, 310 | yes |" in text
    assert "| a | 0.03, 0.031 | 0.0305 | 90, 95 |  |" in text


def test_the_shipped_run_is_chosen_on_validation_alone(synthetic):
    results, _ = synthetic
    other = [_result(TrainingConfig(algo="sac", base="ctc", base_gains=None, seed=k), [0.6])
             for k in range(2)]
    chosen = learning.shipped_choice([*other, *results])
    assert chosen["name"] == "ppo-ctc" and chosen["config"]["seed"] == 2


def test_sac_goes_to_the_ppo_configuration_most_promising_on_validation(monkeypatch):
    """The ratio of a configuration's validation IQM to its base's own validation score picks
    the configuration SAC trains on; the study then holds SAC's three seeds at its budget."""
    design = learning_designs.FTC_V2
    scores = {"ppo-pid_smc-tuned-robust": 0.029, "ppo-aft2ftsmc-tuned-robust": 0.031,
              "ppo-ctc-tuned-real": 0.06, "ppo-direct": 3.0}
    bases = {"pid_smc": 0.028, "aft2ftsmc": 0.030, "ctc": 0.085}
    monkeypatch.setattr(learning, "validation_score",
                        lambda controller, kwargs, episodes: {"score": bases[controller]})
    results = [_result(c, [scores[c.name]]) for c in learning_designs.configurations(design)]
    with pytest.raises(ValueError, match="every PPO run"):
        learning.most_promising(results[:-1], design)
    choice = learning.most_promising(results, design)
    assert (choice["chosen"], choice["base"], choice["base_gains"]) == (
        "ppo-ctc-tuned-real", "ctc", "tuned-real")
    assert choice["ratios"]["ppo-direct"]["reference"] == "pid_smc"  # the best law
    with_sac = learning_designs.with_sac(design, "ctc", "tuned-real")
    sac = [c for c in learning_designs.configurations(with_sac) if c.algo == "sac"]
    assert [c.seed for c in sac] == [0, 1, 2] and {c.timesteps for c in sac} == {200_000}
    assert sac[0].milestones == (20_000, 100_000, 200_000)


def test_a_run_is_scored_at_each_milestone_under_its_own_key():
    """ftc-v1's runs keep their one selected model (the keys of the scores already kept);
    a run with milestones is scored at each, the last its whole budget."""
    first = learning_designs.configurations(learning_designs.FTC_V1)[0]
    assert learning.model_keys(first) == {20_480: "sac-pid_smc-tuned/seed-0"}
    real = learning_designs.configurations(learning_designs.FTC_V2)[0]
    assert learning.model_keys(real) == {
        budget: f"ppo-pid_smc-tuned-robust/seed-0@{budget}"
        for budget in (20_000, 100_000, 300_000, 1_000_000)}
