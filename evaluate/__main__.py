"""``python -m evaluate``: the same as ``puma-eval``."""

from evaluate.cli.launch import puma_eval

__all__: list[str] = []  # run as a script only

puma_eval()
