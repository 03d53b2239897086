"""The RL study's bookkeeping on synthetic runs: the design, the analysis over seeds, the
report, and the run that ships (chosen on validation alone)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from evaluate.reporting.learning import curves_figure, study_markdown
from evaluate.studies import learning
from evaluate.studies.training import TrainingConfig, run_directory


def test_the_design_gives_every_configuration_its_seeds_and_one_budget():
    runs = learning.configurations()
    counts = {}
    for c in runs:
        counts[c.name] = counts.get(c.name, 0) + 1
    assert counts == {"sac-pid_smc-tuned": 10, "ppo-pid_smc-tuned": 10, "sac-ctc": 5,
                      "ppo-ctc": 5, "sac-direct": 5, "ppo-direct": 5}
    assert {c.timesteps for c in runs} == {learning.BUDGET}
    assert [c.seed for c in runs[:6]] == [0] * 6  # seed by seed: a cut study keeps balance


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


def test_the_shipped_run_is_chosen_on_validation_alone(synthetic):
    results, _ = synthetic
    other = [_result(TrainingConfig(algo="sac", base="ctc", base_gains=None, seed=k), [0.6])
             for k in range(2)]
    chosen = learning.shipped_choice([*other, *results])
    assert chosen["name"] == "ppo-ctc" and chosen["config"]["seed"] == 2
