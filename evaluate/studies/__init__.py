"""Studies: which episodes to run and what to conclude: Monte Carlo
(:mod:`~evaluate.studies.montecarlo`), the suite leaderboard (:mod:`~evaluate.studies.leaderboard`)
and equal-budget tuning (:mod:`evaluate.studies.tuning`)."""
