"""``python -m evaluate``: the same as ``puma-eval``."""

from evaluate.cli.puma_eval import main

__all__: list[str] = []  # run as a script only

raise SystemExit(main())
