"""Scoring one episode: what the metrics are (:mod:`~evaluate.scoring.metrics`), computed from
a record (:mod:`~evaluate.scoring.offline`) or step by step (:mod:`~evaluate.scoring.online`),
and its cost (:mod:`~evaluate.scoring.cost`); the statistics of many, intervals
(:mod:`~evaluate.scoring.bootstrap`) and paired tests (:mod:`~evaluate.scoring.significance`)."""
