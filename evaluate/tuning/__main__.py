"""``python -m evaluate.tuning``: the same as ``puma-tune``."""

from evaluate.tuning.cli import main

__all__: list[str] = []  # run as a script only

raise SystemExit(main())
