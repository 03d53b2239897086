"""Statistics over seeds (IQM, probability of improvement) against scipy, and the training
streams shown disjoint from every other set of scenarios the project draws."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

import puma_env
from evaluate.cli.puma_train import parse_seeds
from evaluate.scoring.seeds import (improvement_probability, iqm_interval, performance_profile,
                                    stratified_run_bootstrap)
from evaluate.studies.training import (CONDITIONS, scenario_sampler, training_env_seed,
                                       validation_episodes)
from evaluate.studies.tuning.objective import scenario_sets
from puma_env import PumaFaultyVectorEnv


def test_the_improvement_probability_is_mann_whitneys_u_over_the_pairs():
    rng = np.random.default_rng(3)
    x = rng.integers(0, 6, size=(7, 4)).astype(float)  # integers: ties happen
    y = rng.integers(1, 7, size=(5, 4)).astype(float)
    p, interval = improvement_probability(x, y)
    # U of (y, x) counts the pairs where y > x, ties a half: X is the lower (better) cost.
    per_task = [stats.mannwhitneyu(y[:, t], x[:, t]).statistic / (7 * 5) for t in range(4)]
    assert p == pytest.approx(np.mean(per_task), abs=1e-12)
    assert interval.low <= p <= interval.high


def test_the_improvement_probability_is_one_when_every_run_is_better_and_a_half_alike():
    better, _ = improvement_probability([[1.0, 1.0], [2.0, 2.0]], [[3.0, 3.0]])
    same, _ = improvement_probability([[1.0, 2.0]], [[1.0, 2.0]])
    assert (better, same) == (1.0, 0.5)


def test_iqm_is_scipys_trimmed_mean_and_its_interval_holds_it():
    values = np.random.default_rng(0).lognormal(size=(12, 1))
    iqm, interval = iqm_interval(values)
    assert iqm == pytest.approx(stats.trim_mean(values.ravel(), 0.25), abs=1e-12)
    assert interval.low < iqm < interval.high


def test_the_performance_profile_is_the_mean_over_tasks_of_scipys_empirical_cdf():
    """rliable's run-score distribution, for costs: the fraction at or below a threshold."""
    costs = np.random.default_rng(5).lognormal(size=(9, 3)).round(1)  # rounded: ties happen
    thresholds = np.array([0.3, 0.8, 1.0, 2.5, 9.0])
    fraction, intervals = performance_profile(costs, thresholds)
    expected = np.mean([stats.ecdf(costs[:, t]).cdf.evaluate(thresholds) for t in range(3)],
                       axis=0)
    np.testing.assert_allclose(fraction, expected, rtol=0, atol=1e-12)
    assert all(i.low <= f <= i.high for f, i in zip(fraction, intervals))
    assert np.all(np.diff(fraction) >= 0)


def test_the_bootstrap_resamples_runs_within_each_task_only():
    """Columns of wholly different scales never mix: a resample of task 0 holds task 0's runs."""
    x = np.array([[1.0, 100.0], [2.0, 200.0], [3.0, 300.0]])
    interval = stratified_run_bootstrap(lambda s: float(s[:, 0].max()), [x], n_resamples=500)
    assert 1.0 <= interval.low and interval.high <= 3.0
    assert stratified_run_bootstrap(lambda s: 0.0, [x[:1]]).low is None  # one run: no interval


@pytest.mark.parametrize("text, seeds", [("0-9", list(range(10))), ("3", [3]),
                                         ("0,2,5", [0, 2, 5]), ("0-2,7", [0, 1, 2, 7])])
def test_seed_ranges(text, seeds):
    assert parse_seeds(text) == seeds


@pytest.mark.parametrize("text", ["", "a", "3-", "1,1", "-2"])
def test_bad_seed_ranges_are_refused(text):
    with pytest.raises(ValueError, match="seeds"):
        parse_seeds(text)


def _key(scenario) -> str:
    content = scenario.to_dict()
    content.pop("name")
    return json.dumps(content, sort_keys=True)


@pytest.mark.parametrize("conditions", CONDITIONS)
def test_training_scenarios_meet_no_tuning_validation_or_suite_episode(conditions):
    """The first three draws of every arm of the training envs of seeds 0-9 (8 arms) on each
    plant, against puma-tune's default sets on that plant, the held-out validation sets
    and every episode of ftc-v1 and ftc-v2."""
    training = set()
    for seed in range(10):
        envs = PumaFaultyVectorEnv(8, scenario=scenario_sampler(conditions),
                                   autoreset_mode="Disabled")
        envs.reset(seed=training_env_seed(seed))
        for _ in range(3):
            training |= {_key(s) for s in envs.get_attr("scenario")}
            envs.reset(options={"reset_mask": np.ones(8, dtype=bool)})
    assert len(training) == 240  # every draw new
    sets = scenario_sets(0, 16, 32, 64, conditions=conditions)
    others = {_key(s) for s, _ in [*sets.train, *sets.validation, *sets.tests["A"],
                                   *sets.tests["B"]]}
    others |= {_key(s) for c in CONDITIONS for s, _ in validation_episodes(16, c)}
    others |= {_key(s) for name in ("ftc-v1", "ftc-v2")
               for _, s, _ in puma_env.load(name).episodes()}
    assert training.isdisjoint(others)
