"""Scoring: what the metrics are (:mod:`~evaluate.scoring.metrics`), computed from a record
(:mod:`~evaluate.scoring.offline`) or step by step (:mod:`~evaluate.scoring.online`), the cost
of an episode (:mod:`~evaluate.scoring.cost`), the per-controller summary
(:mod:`~evaluate.scoring.summary`), intervals (:mod:`~evaluate.scoring.bootstrap`) and paired
tests (:mod:`~evaluate.scoring.significance`)."""
