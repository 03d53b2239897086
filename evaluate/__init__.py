"""The judge: runs any policy on any scenario and scores the trajectories it records.

``run_episode`` records a :class:`Trajectory`, ``episode_metrics`` scores it (eq. 50-53 and the
rest, :mod:`evaluate.metrics`), ``run_batch`` runs many episodes of one controller in lockstep
on the vector env with the metrics accumulated online (:mod:`evaluate.rollout`), ``run_tasks``
runs a study's episodes in such batches (in parallel processes if asked),
:mod:`evaluate.montecarlo` draws Monte Carlo studies and summarises them (with the confidence
intervals of :mod:`evaluate.bootstrap` and the paired tests of :mod:`evaluate.stats`),
:mod:`evaluate.tables` and :mod:`evaluate.figures` present the results, :mod:`evaluate.paper`
holds the paper's Table 1 and what differs from it, and
:mod:`evaluate.cli` is ``puma-eval``. See ``docs/evaluation.md``.
"""

from evaluate.harness import EpisodeResult, EpisodeTask, episode_metrics, run_episode, run_task
from evaluate.metric_types import METRICS, EpisodeMetrics
from evaluate.metrics import compute_metrics
from evaluate.montecarlo import ControllerSummary, sample_scenarios, summarize
from evaluate.rollout import run_batch
from evaluate.runner import run_tasks
from evaluate.trajectory import Trajectory

__all__ = ["METRICS", "ControllerSummary", "EpisodeMetrics", "EpisodeResult", "EpisodeTask",
           "Trajectory", "compute_metrics", "episode_metrics",
           "run_batch", "run_episode", "run_task", "run_tasks", "sample_scenarios",
           "summarize"]
