"""The commands' entry points: a signal at any moment, from the first line, ends a command
with one line and the status of the signal, never a traceback.

A command's module imports numpy, numba, the controllers and more, which takes seconds; an
entry point here installs the handling first and imports the command's module after, so an
interrupt during those imports ends the command as it would later: ``<command>:
interrupted`` on stderr, status 130 (SIGINT) or 143 (SIGTERM). Only the interpreter's own
start, before this module runs (a few tens of milliseconds), is left to Python's defaults.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
from collections.abc import Callable
from typing import Any, NoReturn

__all__ = ["COMMANDS", "Terminated", "guarded", "puma_eval", "puma_train", "puma_tune"]

#: Each command's module, whose ``main()`` returns its exit status.
COMMANDS = {"puma-eval": "evaluate.cli.puma_eval", "puma-tune": "evaluate.cli.puma_tune",
            "puma-train": "evaluate.cli.puma_train"}


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the command is, as SIGINT raises :class:`KeyboardInterrupt`."""


def guarded(command: str, run: Callable[[], int]) -> int:
    """``run()``'s status, or 130 (SIGINT) or 143 (SIGTERM) with the one line ``command:
    interrupted`` when a signal stops it at a moment the command does not handle itself."""
    def terminate(signum: int, frame: Any) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        return run()
    except KeyboardInterrupt as exc:
        print(f"{command}: interrupted", file=sys.stderr)
        return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _launch(command: str) -> NoReturn:
    """Import ``command``'s module with SIGINT and SIGTERM ending the process at once (a
    signal raised into an extension module's initialization would come out as another
    error, and nothing has started that needs stopping), then run its ``main()``
    :func:`guarded`."""
    def leave(signum: int, frame: Any) -> None:
        print(f"{command}: interrupted", file=sys.stderr, flush=True)
        os._exit(128 + signum)

    previous = {s: signal.signal(s, leave) for s in (signal.SIGINT, signal.SIGTERM)}
    main = importlib.import_module(COMMANDS[command]).main
    for s, handler in previous.items():
        signal.signal(s, handler)
    raise SystemExit(guarded(command, main))


def puma_eval() -> NoReturn:
    """``puma-eval`` (:mod:`evaluate.cli.puma_eval`)."""
    _launch("puma-eval")


def puma_tune() -> NoReturn:
    """``puma-tune`` (:mod:`evaluate.cli.puma_tune`)."""
    _launch("puma-tune")


def puma_train() -> NoReturn:
    """``puma-train`` (:mod:`evaluate.cli.puma_train`)."""
    _launch("puma-train")
