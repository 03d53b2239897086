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

The package, one module a concern: :mod:`~evaluate.tuning.objective` (scenario sets, episode
cost, scores), :mod:`~evaluate.tuning.space` (search spaces), :mod:`~evaluate.tuning.study`
(storage, studies, the batched rounds), :mod:`~evaluate.tuning.selection` (validation
selection, Pareto fronts, test tables), :mod:`~evaluate.tuning.report` (markdown and figure)
and :mod:`~evaluate.tuning.cli` (``puma-tune``); every public name is importable from
``evaluate.tuning``.

Examples
--------
::

    puma-tune --controllers pid,ctc --trials 40 --train-episodes 8 --out runs/quick
    puma-tune --trials 100 --train-episodes 16 --out runs/tuned      # the shipped study
    puma-tune --trials 100 --train-episodes 16 --noise --out runs/noisy
    puma-tune --trials 100 --train-episodes 16 --multi-objective --out runs/pareto
"""

from evaluate.tuning.cli import DEFAULT_CONTROLLERS, build_parser, main
from evaluate.tuning.objective import (EFFORT_DESCRIPTION, ENCODER_NOISE, LOST_ERROR,
                                       LOST_MARGIN, NOMINAL_BOUND, NOMINAL_SETTLE_TIME,
                                       OBJECTIVE_DESCRIPTION, ScenarioSets, Score, episode_cost,
                                       episode_effort, episodes_digest, geometric_mean,
                                       nominal_error, scenario_sets, score_candidates,
                                       set_seeds, with_noise)
from evaluate.tuning.report import gains_markdown, pareto_figure, report_markdown, table_markdown
from evaluate.tuning.selection import (VALIDATION_CANDIDATES, ResultTable, Selection,
                                       pareto_front, publication_tables, select)
from evaluate.tuning.space import EDGE_FRACTION, default_point, edge_warnings, search_space, suggest
from evaluate.tuning.study import (DEFAULT_BATCH_TRIALS, OptimizationLog, completed, is_feasible,
                                   open_storage, open_study, optimize, study_config)

__all__ = ["DEFAULT_BATCH_TRIALS", "DEFAULT_CONTROLLERS", "EDGE_FRACTION", "EFFORT_DESCRIPTION",
           "ENCODER_NOISE", "LOST_ERROR", "LOST_MARGIN", "NOMINAL_BOUND", "NOMINAL_SETTLE_TIME",
           "OBJECTIVE_DESCRIPTION", "VALIDATION_CANDIDATES", "OptimizationLog", "ResultTable",
           "ScenarioSets", "Score", "Selection", "build_parser", "completed", "default_point",
           "edge_warnings", "episode_cost", "episode_effort", "episodes_digest",
           "gains_markdown", "geometric_mean", "is_feasible", "main", "nominal_error",
           "open_storage", "open_study", "optimize", "pareto_figure", "pareto_front",
           "publication_tables", "report_markdown", "scenario_sets", "score_candidates",
           "search_space", "select", "set_seeds", "study_config", "suggest", "table_markdown",
           "with_noise"]
