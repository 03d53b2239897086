"""Reporting: the per-controller summary of a study (:mod:`~evaluate.reporting.summary`), the
results table (:mod:`~evaluate.reporting.tables`, its shared text in
:mod:`~evaluate.reporting.cells`), the paper's figures (:mod:`~evaluate.reporting.figures`),
MATLAB files (:mod:`~evaluate.reporting.matlab`), the paper's own Table 1
(:mod:`~evaluate.reporting.paper_table`), and the leaderboard's web page
(:mod:`~evaluate.reporting.leaderboard_page`, shown in headless Chromium by
:mod:`~evaluate.reporting.browser`)."""
