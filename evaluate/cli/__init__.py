"""The command lines: ``puma-eval`` (:mod:`~evaluate.cli.puma_eval`) and ``puma-tune``
(:mod:`~evaluate.cli.puma_tune`)."""
