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
nominal episodes as the arms of one vector env (:func:`evaluate.running.dispatch.run_tasks`, which may
mix controllers and gains in one batch); then it tells every study its results.

Studies persist in an Optuna storage, a journal file by default (an RDB URL such as
``sqlite:///studies.db`` is accepted too): a study resumes where it stopped, and several
``puma-tune`` processes on one storage share its trials (each stops when the study has its
budget of trials).

The package, one module a concern: :mod:`~evaluate.studies.tuning.objective` (scenario sets, episode
cost, scores), :mod:`~evaluate.studies.tuning.space` (search spaces), :mod:`~evaluate.studies.tuning.study`
(storage, studies, the batched rounds), :mod:`~evaluate.studies.tuning.selection` (validation
selection, Pareto fronts, test tables), :mod:`~evaluate.studies.tuning.report` (markdown and figure)
and :mod:`~evaluate.cli.puma_tune` (``puma-tune``). The reasoning: ``docs/tuning.md``.

Examples
--------
::

    puma-tune --controllers pid,ctc --trials 40 --train-episodes 8 --out runs/quick
    puma-tune --trials 100 --train-episodes 16 --out runs/tuned      # the shipped study
    puma-tune --trials 100 --train-episodes 16 --noise --out runs/noisy
    puma-tune --trials 100 --train-episodes 16 --multi-objective --out runs/pareto
"""
