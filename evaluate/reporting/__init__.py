"""Reporting: the per-controller summary of a study (:mod:`~evaluate.reporting.summary`), the
results table (:mod:`~evaluate.reporting.tables`, its shared text in
:mod:`~evaluate.reporting.cells`), the paper's figures (:mod:`~evaluate.reporting.figures`),
MATLAB files (:mod:`~evaluate.reporting.matlab`) and the paper's own Table 1
(:mod:`~evaluate.reporting.paper_table`)."""
