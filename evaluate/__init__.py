"""The judge: runs any policy on any scenario and scores what it records.

One folder a stage of an episode's way (``docs/evaluation.md`` walks it):
:mod:`evaluate.cli` (the commands) -> :mod:`evaluate.studies` (which episodes: Monte Carlo,
leaderboard, tuning) -> :mod:`evaluate.running` (run them: one env, the vector env, executors,
the journal) -> :mod:`evaluate.scoring` (metrics, costs, statistics) -> :mod:`evaluate.reporting`
(tables, figures, files). Imports run down that list's reverse only: scoring is the ground.
"""
