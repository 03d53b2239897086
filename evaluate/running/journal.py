"""The ``--out`` directory of a run: one run per directory, its journal, its files written
atomically, and the record that names it.

A run claims its directory before any episode runs (:func:`claim`): the directory must be
writable, and empty or holding the same run (``--resume``) or a run to replace
(``--overwrite``, which removes that run's files first); the claim is ``run.json``, the run's
identity. Every finished episode is streamed to ``episodes.jsonl``
(:func:`evaluate.running.dispatch.run_tasks`' journal), and the tables, figures and record are built
from the results afterwards, each file written to a temporary name and renamed into place
(:func:`write_files`), so a killed run never leaves a torn file or files of two runs side by
side.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from evaluate.running.dispatch import task_key
from evaluate.running.episode import EpisodeTask

__all__ = ["JOURNAL", "RUN_FILE", "RUN_OUTPUTS", "VERSIONED_PACKAGES", "OutputError", "claim",
           "git_commit", "identity", "machine", "record", "versions", "write_atomically",
           "write_files"]

#: The claim of a run on its directory: the command and the identity of its tasks.
RUN_FILE = "run.json"
#: The journal of finished episodes.
JOURNAL = "episodes.jsonl"
#: Everything a run writes into its directory (files and folders), removed by --overwrite.
RUN_OUTPUTS = (RUN_FILE, JOURNAL, "table.md", "table.csv", "table.json", "table.tex",
               "table.mat", "compare_paper.md", "record.json", "trajectories", "figures",
               "leaderboard.json", "leaderboard.md", "fdi.md", "fdi.json",
               "fdi_delay_vs_false_alarms.png")
VERSIONED_PACKAGES = ("puma-faulty", "numpy", "scipy", "gymnasium", "matplotlib", "tqdm",
                      "numba", "pin", "stable-baselines3", "torch", "distributed")


class OutputError(ValueError):
    """The ``--out`` directory cannot take this run; the message says why and what to do."""


def identity(tasks: Sequence[EpisodeTask]) -> str:
    """Digest of every task (controller, policy arguments, episode, seed, scenario)."""
    digest = hashlib.sha256()
    for task in tasks:
        digest.update(task_key(task).encode())
    return digest.hexdigest()


def claim(out: Path, tasks: Sequence[EpisodeTask], command: str, *, resume: bool = False,
          overwrite: bool = False) -> Path:
    """Make ``out`` this run's directory, or raise :class:`OutputError`; returns the journal.

    Parameters
    ----------
    out : Path
        The directory (created if missing).
    tasks : sequence of EpisodeTask
        The run's episodes; their :func:`identity` is the run's.
    command : str
        The command line, stored in ``run.json``.
    resume : bool
        Accept a directory holding the same run: its journal's episodes are not run again.
    overwrite : bool
        Accept a directory holding another run (or other files): the run's files
        (:data:`RUN_OUTPUTS`) are removed first; other files are left alone.
    """
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".puma-eval-probe-"):
            pass
    except OSError as exc:
        raise OutputError(f"--out {out} is not writable: {exc.strerror or exc}") from None
    ours = identity(tasks)
    run_file = out / RUN_FILE
    present = sorted(p.name for p in out.iterdir())
    if run_file.is_file():
        try:
            previous = json.loads(run_file.read_text(encoding="utf-8"))["identity"]
        except (OSError, ValueError, KeyError, TypeError):
            previous = None
        if resume:
            if previous != ours:
                raise OutputError(f"--resume: {out} holds a different run ({RUN_FILE} of "
                                  "other episodes, controllers or gains); resume it with its "
                                  "own command, or use --overwrite")
            return out / JOURNAL
        if not overwrite:
            raise OutputError(f"--out {out} holds another run ({RUN_FILE}); pass --resume to "
                              "finish it or --overwrite to replace it")
    elif resume:
        raise OutputError(f"--resume: {out} holds no run to resume (no {RUN_FILE})")
    elif present and not overwrite:
        raise OutputError(f"--out {out} is not empty ({', '.join(present[:3])}"
                          f"{', ...' if len(present) > 3 else ''}) and holds no puma-eval run; "
                          "choose an empty directory or pass --overwrite")
    for name in RUN_OUTPUTS:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
    write_atomically(run_file, lambda path: path.write_text(json.dumps(
        {"command": command, "identity": ours, "episodes": len(tasks)}, indent=2) + "\n",
        encoding="utf-8"))
    return out / JOURNAL


def write_atomically(path: Path, write: Callable[[Path], None]) -> None:
    """``write(temporary)`` beside ``path``, then rename it to ``path`` (same suffix, so
    writers that pick a format from it, or append one, are satisfied)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()


def write_files(out: Path, writers: dict[str, Callable[[Path], None]], *,
                quiet: bool) -> None:
    """Write every ``name -> writer(path)`` under ``out`` atomically, with a progress bar
    naming each file unless ``quiet``."""
    with tqdm(writers.items(), desc="writing --out", unit="file", file=sys.stderr,
              disable=quiet) as bar:
        for name, write in bar:
            bar.set_postfix_str(name)
            write_atomically(out / name, write)


def versions() -> dict[str, str]:
    """Python, platform and the versions of the packages that shape the results."""
    found = {"python": platform.python_version(), "platform": platform.platform()}
    for package in VERSIONED_PACKAGES:
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            continue
    return found


def machine() -> str:
    """The CPU, its cores and the load now, for a record of where a run took its time."""
    model = platform.processor() or "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return (f"{model}, {os.cpu_count()} cores, load average {load:.1f} at the start (the "
            f"machine is shared), {platform.system()}, Python {platform.python_version()}")


def git_commit() -> str | None:
    """The checkout's commit (``-dirty`` with modified tracked files), None outside git."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return head + ("-dirty" if dirty else "")


def record(run: dict[str, Any]) -> dict[str, Any]:
    """The run's record: ``run`` (command, seed, scenarios, results, summary...) with the
    versions and the commit."""
    return {**run, "versions": versions(), "git_commit": git_commit()}
