"""The ``--out`` directory of a run: one run per directory, its journal, its files written
atomically, and the record that names it.

A run claims its directory before any episode runs (:func:`claim`): the directory must be
writable, not in use by another run (an exclusive lock, held for the life of the run), and
empty or holding the same run (``--resume``) or a run to replace (``--overwrite``, which
removes the files the tool wrote there, listed in its manifest, and nothing else); the claim
is ``run.json``, the run's identity. Every finished episode is streamed to ``episodes.jsonl``
(:func:`evaluate.running.dispatch.run_tasks`' journal), and the tables, figures and record are built
from the results afterwards, each file written to a temporary name and renamed into place
(:meth:`RunDirectory.write_files`), so a killed run never leaves a torn file or files of
two runs side by side.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib.metadata
import json
import os
import platform
import stat
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Self

from tqdm import tqdm

from evaluate.running.episode import EpisodeTask
from evaluate.running.journal_lines import not_regular, plugin_code, run_identity

__all__ = ["JOURNAL", "LOCK_FILE", "MANIFEST_FILE", "RUN_FILE", "RUN_OUTPUTS",
           "VERSIONED_PACKAGES", "NotRegularError", "OutputError", "RunDirectory", "claim",
           "git_commit", "held", "machine", "record", "versions", "write_atomically"]

#: The claim of a run on its directory: the command and the identity of its tasks.
RUN_FILE = "run.json"
#: The journal of finished episodes.
JOURNAL = "episodes.jsonl"
#: The files a run writes at the top of its directory (its trajectories and figures go into
#: the folders ``trajectories`` and ``figures``).
RUN_OUTPUTS = (RUN_FILE, JOURNAL, "table.md", "table.csv", "table.json", "table.tex",
               "table.mat", "compare_paper.md", "record.json", "leaderboard.json",
               "leaderboard.md", "leaderboard.html", "fdi.md", "fdi.json",
               "fdi_delay_vs_false_alarms.png")
#: The lock a run holds on its directory while it runs; it holds the PID of the holder.
LOCK_FILE = ".puma-eval.lock"
#: The manifest of every file the tool wrote into the directory, which --overwrite removes.
MANIFEST_FILE = "written.json"
VERSIONED_PACKAGES = ("puma-faulty", "numpy", "scipy", "gymnasium", "matplotlib", "tqdm",
                      "numba", "pin", "stable-baselines3", "torch", "distributed")


class OutputError(ValueError):
    """The ``--out`` directory cannot take this run; the message says why and what to do."""


class NotRegularError(OutputError):
    """A file of the ``--out`` directory that is not a regular file (a FIFO, a device, a
    directory, a socket, or a symlink to one), found before anything there is read."""


def _refuse_irregular(out: Path, names: Sequence[str]) -> None:
    """Raise :class:`NotRegularError` for the first of ``names`` in ``out`` that is there
    and not a regular file (reading a FIFO waits forever, a device never ends)."""
    for name in names:
        what = not_regular(out / name)
        if what is not None:
            raise NotRegularError(f"--out {out}: {name} is {what}, not a regular file; move "
                                  "it away, or choose another directory")


class RunDirectory:
    """A claimed ``--out`` directory, held under an exclusive lock until :meth:`close`.

    The lock is ``flock`` on :data:`LOCK_FILE` (released by the kernel when the process ends,
    whatever ends it), which names the holder's PID and is removed when the run ends (a
    killed run leaves it behind, unlocked, for the next run to take); the manifest :data:`MANIFEST_FILE`
    lists every file the tool wrote there, so that ``--overwrite`` removes those and nothing
    else.

    Attributes
    ----------
    out : Path
    journal : Path
        The run's journal (:data:`JOURNAL`).
    """

    def __init__(self, out: Path, lock: int) -> None:
        self.out = out
        self.journal = out / JOURNAL
        self._lock = lock
        self._written = _manifest(out)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Remove :data:`LOCK_FILE` and release the lock (the directory may then be claimed
        by another run); a run that waited on the removed file takes a new one
        (:func:`_lock`)."""
        if self._lock >= 0:
            with contextlib.suppress(OSError):  # removed or replaced meanwhile: not ours
                if _same_file(self.out / LOCK_FILE, self._lock):
                    (self.out / LOCK_FILE).unlink()
            os.close(self._lock)
            self._lock = -1

    def own(self, name: str) -> None:
        """Enter ``name`` (relative to :attr:`out`) in the manifest, before it is written: a
        kill between the two leaves a listed file that is missing, never an unlisted one."""
        if name not in self._written:
            self._written.append(name)
            write_atomically(self.out / MANIFEST_FILE, lambda path: path.write_text(
                json.dumps({"files": self._written}, indent=1) + "\n", encoding="utf-8"))

    def write_files(self, writers: dict[str, Callable[[Path], None]], *, quiet: bool) -> None:
        """Write every ``name -> writer(path)`` under :attr:`out` atomically, with a progress
        bar naming each file unless ``quiet``; a file of that name that the tool did not
        write is never replaced (:class:`OutputError`)."""
        foreign = [n for n in writers if (self.out / n).exists() and n not in self._written]
        if foreign:
            raise OutputError(f"--out {self.out}: {', '.join(foreign)} not written by "
                              f"puma-eval (not in {MANIFEST_FILE}); move it away and finish "
                              "with --resume")
        with tqdm(writers.items(), desc="writing --out", unit="file", file=sys.stderr,
                  disable=quiet) as bar:
            for name, write in bar:
                bar.set_postfix_str(name)
                self.own(name)
                write_atomically(self.out / name, write)

    def remove_written(self) -> None:
        """Remove every file of the manifest (and the folders they leave empty), nothing
        else; the manifest is then empty."""
        folders = set()
        for name in self._written:
            path = self.out / name
            for leftover in [path, *path.parent.glob(f".tmp-*-{path.name}")]:
                if leftover.is_file() or leftover.is_symlink():
                    leftover.unlink()
            folders.update(p for p in path.relative_to(self.out).parents if p != Path("."))
        for folder in sorted(folders, key=lambda p: -len(p.parts)):
            with contextlib.suppress(OSError):  # not empty: a user's file is in it
                (self.out / folder).rmdir()
        self._written = []
        (self.out / MANIFEST_FILE).unlink(missing_ok=True)


def _manifest(out: Path) -> list[str]:
    """The files of :data:`MANIFEST_FILE` (none if missing or unreadable)."""
    try:
        files = json.loads((out / MANIFEST_FILE).read_text(encoding="utf-8"))["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return [f for f in files if isinstance(f, str)] if isinstance(files, list) else []


def _same_file(path: Path, fd: int) -> bool:
    """Whether ``path`` is now the file open as ``fd``."""
    try:
        here, held = os.stat(path), os.fstat(fd)
    except FileNotFoundError:
        return False
    return (here.st_dev, here.st_ino) == (held.st_dev, held.st_ino)


@contextlib.contextmanager
def held(out: Path, name: str) -> Iterator[None]:
    """Hold the lock file ``name`` of the directory ``out`` for the block, as a claimed run
    directory holds :data:`LOCK_FILE` (:func:`_lock`: :class:`OutputError` naming the PID of
    a process that holds it), and remove it after (a killed holder leaves it unlocked)."""
    fd = _lock(out, name)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):  # removed or replaced meanwhile: not ours
            if _same_file(out / name, fd):
                (out / name).unlink()
        os.close(fd)


def _lock(out: Path, name: str = LOCK_FILE) -> int:
    """Hold the lock file ``name`` of ``out`` exclusively (its descriptor), or raise
    :class:`OutputError` naming the PID of the process that holds it.

    The holder removes the file when it is done (:meth:`RunDirectory.close`), so the lock
    taken may be on a file no longer at its path (opened just before the holder removed it):
    then it is dropped and the file now at the path is locked instead, so two runs never
    both hold the directory.
    """
    path = out / name
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NONBLOCK, 0o644)
        except OSError as exc:
            raise OutputError(f"--out {out}: {name} cannot be opened as the run's lock "
                              f"({exc.strerror or exc}); remove it") from None
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise OutputError(f"--out {out}: {name} is not a regular file; remove it")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OutputError(f"--out {out} is in use by another run (PID {holder}); wait for "
                              "it to end, or choose another directory") from None
        if _same_file(path, fd):
            break
        os.close(fd)  # the file of a run that just ended, removed: lock the one there now
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def claim(out: Path, tasks: Sequence[EpisodeTask], command: str, *, resume: bool = False,
          overwrite: bool = False) -> RunDirectory:
    """Make ``out`` this run's directory, locked for the life of the run, or raise
    :class:`OutputError`.

    Parameters
    ----------
    out : Path
        The directory (created if missing).
    tasks : sequence of EpisodeTask
        The run's episodes; their identity and their code's
        (:func:`evaluate.running.journal_lines.run_identity`) are the run's.
    command : str
        The command line, stored in ``run.json``.
    resume : bool
        Accept a directory holding the same run: its journal's episodes are not run again.
    overwrite : bool
        Accept a directory holding another run (or other files): the files the tool wrote
        there (its manifest, :data:`MANIFEST_FILE`) are removed first; other files are left
        alone, and one of them in the way of a file of the run (:data:`RUN_OUTPUTS`) is
        refused.

    Returns
    -------
    RunDirectory
        Close it (or use it as a context manager) when the run is over. Another process
        claiming the directory meanwhile, even with ``resume`` or ``overwrite``, is refused
        with the PID of this one.
    """
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file, not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".puma-eval-probe-"):
            pass
    except OSError as exc:
        raise OutputError(f"--out {out} is not writable: {exc.strerror or exc}") from None
    _refuse_irregular(out, (LOCK_FILE, MANIFEST_FILE, *RUN_OUTPUTS))  # before any read
    ours = run_identity(tasks)
    code = plugin_code(sorted({s for t in tasks for s in t.imports}), own=True)
    _check(out, ours, code, resume=resume, overwrite=overwrite)  # before a lock file is made
    directory = RunDirectory(out, _lock(out))
    try:
        _check(out, ours, code, resume=resume, overwrite=overwrite)  # as it is now, locked
        if resume:
            return directory
        directory.remove_written()
        foreign = [n for n in RUN_OUTPUTS if (out / n).is_file()]
        if foreign:
            raise OutputError(f"--overwrite: {', '.join(foreign)} in {out} not written by "
                              f"puma-eval (not in {MANIFEST_FILE}); move them away or choose "
                              "another directory")
        for name in (RUN_FILE, JOURNAL):
            directory.own(name)
        write_atomically(out / RUN_FILE, lambda path: path.write_text(json.dumps(
            {"command": command, "identity": ours, "episodes": len(tasks),
             "plugin_code": code}, indent=2) + "\n",
            encoding="utf-8"))
    except BaseException:
        directory.close()
        raise
    return directory


def _check(out: Path, ours: str, code: dict[str, str], *, resume: bool,
           overwrite: bool) -> None:
    """Raise :class:`OutputError` unless ``out`` can take the run of identity ``ours``
    (whose plugins' code is ``code``, file -> SHA-256: a resume across a change of one of
    those files names it)."""
    run_file = out / RUN_FILE
    present = sorted(p.name for p in out.iterdir() if p.name not in (LOCK_FILE, MANIFEST_FILE)
                     and not p.name.startswith(".puma-eval-probe-"))
    if run_file.is_file():
        try:
            claimed = json.loads(run_file.read_text(encoding="utf-8"))
            previous, before = claimed["identity"], claimed.get("plugin_code")
        except (OSError, ValueError, KeyError, TypeError, AttributeError):
            previous, before = None, None
        changed = sorted(f for f in {**before, **code} if before.get(f) != code.get(f)
                         ) if isinstance(before, dict) else []
        if resume and previous != ours and changed:
            raise OutputError(f"--resume: {out} holds a different run, of other plugin code: "
                              f"{changed[0]} is not as it was when the run began"
                              f"{' (nor are others)' if changed[1:] else ''}; restore it to "
                              "resume, or use --overwrite")
        if resume and previous != ours:
            raise OutputError(f"--resume: {out} holds a different run ({RUN_FILE} of "
                              "other episodes, controllers, gains or code); resume it with its "
                              "own command, or use --overwrite")
        if not resume and not overwrite:
            raise OutputError(f"--out {out} holds another run ({RUN_FILE}); pass --resume to "
                              "finish it or --overwrite to replace it")
    elif resume:
        raise OutputError(f"--resume: {out} holds no run to resume (no {RUN_FILE})")
    elif present and not overwrite:
        raise OutputError(f"--out {out} is not empty ({', '.join(present[:3])}"
                          f"{', ...' if len(present) > 3 else ''}) and holds no puma-eval run; "
                          "choose an empty directory or pass --overwrite")


def write_atomically(path: Path, write: Callable[[Path], None]) -> None:
    """``write(temporary)`` beside ``path``, then rename it to ``path`` (same suffix, so
    writers that pick a format from it, or append one, are satisfied); a ``path`` that is
    there and not a regular file (a directory, a FIFO...) is refused
    (:class:`NotRegularError`)."""
    _refuse_irregular(path.parent, (path.name,))
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    try:
        write(temporary)
        os.replace(temporary, path)
    finally:
        if temporary.exists():
            temporary.unlink()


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
