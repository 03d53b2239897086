"""``puma-tune``'s studies: one optimizer and one budget for every controller (Optuna).

Every controller is tuned alike: Optuna's seeded TPE sampler, the same number of trials, the
same training scenarios, trial 0 its default gains; the search space is declared beside the
gains (:attr:`agents.gains.Gains.search_space`). One module a concern:
:mod:`~evaluate.studies.tuning.objective` (scenario sets, scores),
:mod:`~evaluate.studies.tuning.space` (search spaces), :mod:`~evaluate.studies.tuning.study`
(storage, studies, the batched rounds), :mod:`~evaluate.studies.tuning.selection` (validation
selection, Pareto fronts, test tables) and :mod:`~evaluate.studies.tuning.report`; the command
is :mod:`evaluate.cli.puma_tune`. The objective, penalties, constraint, sets and the shipped
studies: ``docs/tuning.md``.
"""
