"""Running episodes: one on the single env (:mod:`~evaluate.running.episode`), many in lockstep
on the vector env (:mod:`~evaluate.running.lockstep`), a study's batches on an executor
(:mod:`~evaluate.running.dispatch`), the record (:mod:`~evaluate.running.trajectory`) and the
``--out`` journal (:mod:`~evaluate.running.journal`)."""
