"""Where a command's work runs: this machine's processes or a Dask cluster (``--executor``).

``puma-eval`` hands batches of episodes to the executor, ``puma-train`` whole training runs;
both take the same three choices, checked the same way.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import sys
from collections.abc import Iterator
from concurrent.futures import Executor

__all__ = ["EXECUTORS", "add_executor_options", "check_executor_options", "missing_dask",
           "open_executor"]

#: ``local``: this machine's processes; ``dask``: the cluster of ``--scheduler``;
#: ``dask-local``: a Dask LocalCluster of ``--workers`` processes, one thread each.
EXECUTORS = ("local", "dask", "dask-local")


def add_executor_options(parser: argparse.ArgumentParser, what: str) -> None:
    """``--executor`` and ``--scheduler``; ``what`` names the units that run there."""
    parser.add_argument("--executor", choices=EXECUTORS, default="local",
                        help=f"where {what} run: local processes (--workers), a Dask cluster "
                             "(--scheduler), or a Dask LocalCluster of --workers processes "
                             "(the dist extra)")
    parser.add_argument("--scheduler", metavar="ADDRESS",
                        help="the Dask scheduler of --executor dask, e.g. tcp://host:8786")


def missing_dask(kind: str) -> str:
    """The one line that says ``--executor kind`` needs Dask, with its install command in the
    form of every other missing extra (``pip install -e ".[dist]"``)."""
    return f'--executor {kind} needs Dask distributed: pip install -e ".[dist]"'


def check_executor_options(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """A usage error (exit status 2) for a scheduler without ``dask`` or ``dask`` without one,
    and for a Dask executor without Dask installed."""
    if args.executor == "dask" and not args.scheduler:
        parser.error("--executor dask needs --scheduler ADDRESS (e.g. tcp://host:8786)")
    if args.scheduler and args.executor != "dask":
        parser.error("--scheduler goes with --executor dask")
    if args.executor != "local" and importlib.util.find_spec("distributed") is None:
        parser.error(missing_dask(args.executor))


@contextlib.contextmanager
def open_executor(kind: str, scheduler: str | None, workers: int,
                  command: str) -> Iterator[Executor | None]:
    """The executor of ``kind``: None for ``local`` (the caller's own processes), else a Dask
    client's ``get_executor()``, closed (and a LocalCluster stopped) on exit."""
    if kind == "local":
        yield None
        return
    try:
        import distributed
    except ImportError:  # a caller without check_executor_options: the same line and status
        print(f"{command}: error: {missing_dask(kind)}", file=sys.stderr)
        raise SystemExit(2) from None
    if kind == "dask":
        with distributed.Client(scheduler) as client:
            yield client.get_executor()
        return
    with distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        yield client.get_executor()
