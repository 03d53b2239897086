"""``puma-eval``: every controller on one scenario (the paper's Table 1 and Figures 3-8), a
Monte Carlo study over randomized scenarios, or the leaderboard of a benchmark suite.

Examples
--------
::

    puma-eval                                      # paper scenario, every shipped law
    puma-eval --format json > table.json
    puma-eval --out results/paper --compare-paper  # tables, figures, trajectories, record
    puma-eval --episodes 20 --workers 2            # Monte Carlo over scenarios.randomized
    puma-eval --controllers ctc,aft2ftsmc,aft1ftsmc --scenario my.json --duration 4
    puma-eval --suite ftc-v1 --gains default,tuned --out results/ftc-v1   # leaderboard
    puma-eval --detectors momentum,cusum,torque --suite ftc-v1 --out docs/results/fdi  # FDI

See ``docs/evaluation.md`` for the outputs and conventions, ``docs/leaderboard.md`` for the
suites and their score. The options are resolved and checked in :mod:`evaluate.cli.eval_options`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any, TextIO

from evaluate.cli import eval_options
from evaluate.cli.eval_compile import compile_kernels
from evaluate.cli.eval_options import build_parser
from evaluate.cli.launch import guarded
from evaluate.reporting import leaderboard_page, matlab, summary, tables
from evaluate.running import journal
from evaluate.running.diagnosis import DIAGNOSIS_BATCH_SIZE
from evaluate.running.dispatch import run_tasks
from evaluate.running.episode import EpisodeResult
from evaluate.running.executors import ExecutorError, open_executor
from evaluate.running.journal_lines import JournalError
from evaluate.running.lockstep import DEFAULT_BATCH_SIZE
from evaluate.running.workers import StudyInterrupted
from evaluate.scoring.metrics import METRICS
from evaluate.studies import leaderboard, montecarlo
from puma_env.episodes import scenarios, suites
from puma_env.episodes.scenario import Scenario

__all__ = ["DETECTOR_DRIVER", "PAPER_SCENARIOS", "PROPOSED", "TABLE_SUFFIXES", "main"]

#: The table's formats (``--format``) and the suffix of each one's file in ``--out DIR``.
TABLE_SUFFIXES = {"markdown": "md", "csv": "csv", "json": "json", "latex": "tex"}
PROPOSED = "aft2ftsmc"
#: Named scenarios that are the paper's (its reading and the literal one) for --compare-paper.
PAPER_SCENARIOS = ("paper", "paper-literal")
#: The controller that drives the arm of an FDI study without --controllers (the detectors'
#: thresholds were calibrated under it, tools/calibrate_detectors.py).
DETECTOR_DRIVER = "pid_smc"


def _unlike_paper(study: Sequence[tuple[Scenario, int]], monte_carlo: bool) -> str | None:
    """What the run was if not one of the paper's scenarios (for :func:`tables.compare_paper`)."""
    if monte_carlo:
        return f"a Monte Carlo study of {len(study)} randomized scenarios"
    scenario = study[0][0]
    if any(scenario == scenarios.get(name) for name in PAPER_SCENARIOS):
        return None
    faults = len(scenario.faults)
    return (f"scenario {scenario.name!r}, {scenario.duration:g} s, "
            f"{faults or 'no'} fault{'' if faults == 1 else 's'}")


def _compare_paper(summaries: Sequence[summary.ControllerSummary], metrics: Sequence[str],
                   study: Sequence[tuple[Scenario, int]], args: argparse.Namespace) -> str:
    """The ``--compare-paper`` text, with a warning when the run is not the paper's scenario."""
    return tables.compare_paper(summaries, metrics,
                                _unlike_paper(study, args.episodes is not None))


def _record(argv: Sequence[str], args: argparse.Namespace, study: Sequence[tuple[Scenario, int]],
            results: Sequence[EpisodeResult], summaries: Sequence[summary.ControllerSummary],
            wall_time: float, interrupted: str | None) -> dict[str, Any]:
    """Everything needed to reproduce and audit the run."""
    return journal.record({
        "command": shlex.join(["puma-eval", *argv]),
        "seed": args.seed,
        "episodes": len(study),
        "workers": args.workers,
        "executor": args.executor,
        "monte_carlo": args.episodes is not None,
        "interrupted": interrupted,
        "controllers": [{"name": s.controller, "config": s.config} for s in summaries],
        "scenarios": [{"episode": i, "env_seed": seed, "scenario": scenario.to_dict()}
                      for i, (scenario, seed) in enumerate(study)],
        "results": [{**r.to_dict(), "note": r.note} for r in results],
        "summary": tables.to_dict(summaries, tuple(METRICS)),
        "wall_time_s": wall_time,
    })


def _write_outputs(directory: journal.RunDirectory, figures: bool, argv: Sequence[str],
                   args: argparse.Namespace, study: Sequence[tuple[Scenario, int]], results: Sequence[EpisodeResult],
                   summaries: Sequence[summary.ControllerSummary], metrics: Sequence[str],
                   context: dict[str, Any], wall_time: float, interrupted: str | None) -> None:
    """Write every file of ``--out DIR`` atomically, with a progress bar unless quiet."""
    from evaluate.reporting.figures import (
        figure_writers,  # matplotlib only when figures are written
    )

    def text(content: str) -> Callable[[Path], None]:
        return lambda path: path.write_text(content, encoding="utf-8")

    writers: dict[str, Callable[[Path], None]] = {
        f"table.{suffix}": text(tables.render(summaries, fmt, metrics, context))
        for fmt, suffix in TABLE_SUFFIXES.items()}
    writers["table.mat"] = lambda path: matlab.save_table(summaries, path, metrics, context)
    if args.compare_paper:
        writers["compare_paper.md"] = text(_compare_paper(summaries, metrics, study, args))
    trajectories = {r.controller: r.trajectory for r in results if r.trajectory is not None}
    for name, trajectory in trajectories.items():
        writers[f"trajectories/{name}.npz"] = trajectory.save
        writers[f"trajectories/{name}.mat"] = partial(matlab.save_trajectory, trajectory)
    if figures:
        writers.update({f"figures/{name}": write for name, write in
                        figure_writers(trajectories, summaries, metrics).items()})
    writers["record.json"] = text(json.dumps(
        _record(argv, args, study, results, summaries, wall_time, interrupted), indent=2,
        allow_nan=False) + "\n")
    directory.write_files(writers, quiet=args.quiet)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``puma-eval`` with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    Diverged and failed runs are reported in their rows; they do not change the status. An
    interrupted study writes what it has and returns 130 (SIGINT) or 143 (SIGTERM); an
    interrupt at any other moment stops at once with the same codes and no traceback
    (:func:`evaluate.cli.launch.guarded`; every file of ``--out`` is written under a
    temporary name first, so none is left torn). An executor that cannot be opened is one
    line and status 1.
    """
    try:
        return guarded("puma-eval", lambda: _main(argv))
    except ExecutorError as exc:
        print(f"puma-eval: error: {exc}", file=sys.stderr)
        return 1
    except (journal.OutputError, JournalError) as exc:  # a file of --out in the way, found
        print(f"puma-eval: error: {exc}", file=sys.stderr)  # when writing it; a bad journal
        return 2
    except StudyInterrupted as stop:  # while compiling, before the study and its --out began
        print("puma-eval: interrupted before the study started", file=sys.stderr)
        return 128 + stop.signal_number


def _main(argv: Sequence[str] | None) -> int:
    """:func:`main` itself: the ``--out`` directory, if any, stays locked until it returns."""
    with contextlib.ExitStack() as held:
        return _evaluate(argv, held)


def _evaluate(argv: Sequence[str] | None, held: contextlib.ExitStack) -> int:
    """:func:`_main` with ``held``, which takes the claim on ``--out``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)
    say = None if args.quiet else sys.stderr
    for spec in args.imports:
        eval_options.import_plugin(spec, parser)
    metrics = tuple(METRICS) if args.metrics == "all" else tuple(eval_options.split(args.metrics))
    if not metrics or set(metrics) - set(METRICS):
        parser.error(f"--metrics {args.metrics!r}: choose from {list(METRICS)} or 'all'")
    eval_options.check_arguments(args, parser, say)
    if args.detectors is not None:
        return _run_fdi(args, parser, argv, say, held)
    if args.suite is not None:
        return _run_suite(args, parser, argv, say, held)
    figures = args.out is not None if args.figures is None else args.figures
    if figures and args.out is None:
        parser.error("--figures needs --out DIR")
    if args.episodes is not None:
        if args.scenario is not None:
            parser.error("--episodes draws its scenarios from scenarios.randomized; "
                         "leave out --scenario")
        with eval_options.usage_errors(parser, "--duration"):
            study = montecarlo.sample_scenarios(args.seed, args.episodes,
                                                duration=args.duration)
        scenario_label = "randomized"
    else:
        scenario = eval_options.load_scenario(args.scenario or "paper", parser)
        if args.duration is not None:
            with eval_options.usage_errors(parser, "--duration"):
                scenario = scenario.truncated(args.duration)
        study = [(scenario, args.seed)]
        scenario_label = scenario.name
    controllers, policy_kwargs = eval_options.controllers(args, parser, say)
    gains, _, _ = eval_options.gain_kwargs(args.gains, args.overrides, parser, controllers, say)
    for name, own in gains.items():
        policy_kwargs[name] = {**policy_kwargs.get(name, {}), **own}
    compile_kernels(study, controllers, policy_kwargs, say)

    tasks = montecarlo.tasks(controllers, study, policy_kwargs=policy_kwargs,
                             keep_trajectories=args.out is not None and args.episodes is None,
                             imports=args.imports)
    results, wall_time, interrupted, status, directory = _run_study(tasks, args, parser, argv,
                                                                     held)
    if interrupted is not None:
        figures = False  # out fast: the tables and the record only; --resume draws them
        if not results:
            return status
    summaries = summary.summarize(results, controllers)
    # a learned row's gains are its base's, as trained: the caption says so beside the set's
    own = "".join(f"; {s.label}: {s.own_gains}" for s in summaries if s.own_gains)
    context = {"scenario": scenario_label, "seed": args.seed, "episodes": len(study),
               "gains": eval_options.gain_set_caption(args.gains, args.overrides) + own}
    if interrupted is not None:
        context["interrupted"] = interrupted

    print(tables.render(summaries, args.format, metrics, context), end="")
    # Prose goes to stdout beside a markdown table, to stderr beside a machine format.
    prose = sys.stdout if args.format == "markdown" else say
    if prose is not None:
        if PROPOSED in controllers:
            print("\n" + tables.rank_statement(summaries, PROPOSED, metrics), file=prose)
        if args.compare_paper:
            print("\n" + _compare_paper(summaries, metrics, study, args), end="", file=prose)
    if directory is not None:
        _write_outputs(directory, figures, argv, args, study, results, summaries, metrics,
                       context, wall_time, interrupted)
    _say_done(say, args, f"{len(controllers)} controller(s) x {len(study)} episode(s)",
              wall_time)
    return status


def _run_study(tasks: Sequence[Any], args: argparse.Namespace, parser: argparse.ArgumentParser,
               argv: Sequence[str], held: contextlib.ExitStack,
               batch_size: int = DEFAULT_BATCH_SIZE
               ) -> tuple[list[EpisodeResult], float, str | None, int,
                          journal.RunDirectory | None]:
    """Claim ``--out DIR`` (held by ``held``), run the tasks into its journal; returns the
    results (those finished, if interrupted), the wall time, what was interrupted (or None),
    the exit status and the claimed directory (None without ``--out``)."""
    directory = None
    if args.out is not None:
        try:
            directory = held.enter_context(journal.claim(
                args.out, tasks, shlex.join(["puma-eval", *argv]), resume=args.resume,
                overwrite=args.overwrite))
        except journal.NotRegularError:
            raise  # one line, no usage: nothing is wrong with the command (main)
        except journal.OutputError as exc:
            parser.error(str(exc))
    claimed = directory.journal if directory is not None else None
    start = time.perf_counter()
    try:
        with open_executor(args.executor, args.scheduler, args.workers,
                           "puma-eval") as executor:
            results = run_tasks(tasks, workers=args.workers, progress=not args.quiet,
                                executor=executor, journal=claimed, batch_size=batch_size)
    except StudyInterrupted as stop:
        results = [r for r in stop.results if r is not None]
        print(f"puma-eval: {stop}" + ("; finish it with --resume" if args.out else ""),
              file=sys.stderr)
        return (results, time.perf_counter() - start,
                f"after {len(results)} of {len(tasks)} episodes", 128 + stop.signal_number,
                directory)
    return results, time.perf_counter() - start, None, 0, directory


def _say_done(say: TextIO | None, args: argparse.Namespace, what: str, wall_time: float) -> None:
    if say is not None:
        where = f"; outputs in {args.out}" if args.out is not None else ""
        print(f"puma-eval: {what} in {wall_time:.1f} s{where}", file=say)


def _run_suite(args: argparse.Namespace, parser: argparse.ArgumentParser, argv: Sequence[str],
               say: TextIO | None, held: contextlib.ExitStack) -> int:
    """``--suite NAME``: every episode of the suite for every row (controller x gain set),
    scored and printed as one leaderboard (:mod:`evaluate.studies.leaderboard`); ``--out DIR`` adds
    ``leaderboard.json``, ``leaderboard.md`` and the web page ``leaderboard.html``
    (:mod:`evaluate.reporting.leaderboard_page`). An interrupted run writes no leaderboard
    (every score needs every episode): ``--resume`` finishes it."""
    try:
        suite = suites.load(args.suite)
    except ValueError as exc:
        parser.error(str(exc))
    episodes = suite.episodes()
    if args.duration is not None:
        with eval_options.usage_errors(parser, "--duration"):
            episodes = [(f, s.truncated(args.duration), seed) for f, s, seed in episodes]
    controllers, policy_kwargs = eval_options.controllers(args, parser, say)
    rows = eval_options.gain_rows(args, parser, controllers, policy_kwargs, say)
    compile_kernels([(s, seed) for _, s, seed in episodes[:1]], controllers, policy_kwargs,
                     say)
    tasks = leaderboard.suite_tasks(episodes, rows, imports=args.imports)
    results, wall_time, interrupted, status, directory = _run_study(tasks, args, parser, argv,
                                                                     held)
    if interrupted is not None:
        return status
    versions = journal.versions()
    run = {"command": shlex.join(["puma-eval", *argv]),
           "package": {"name": "puma-faulty", "version": versions.get("puma-faulty", "unknown"),
                       "git_commit": journal.git_commit(), "versions": versions},
           "wall_time_s": wall_time}
    info = {"name": suite.name, "version": suite.version, "sha256": suite.checksum(),
            "complete": args.duration is None, "duration_s": args.duration}
    configs = [results[r].config for r in range(len(rows))]
    board = leaderboard.document(info, rows, configs, episodes, results, run=run)
    text = leaderboard.markdown(board)
    as_json = json.dumps(board, indent=1, allow_nan=False) + "\n"
    print(text if args.format == "markdown" else as_json, end="")
    if directory is not None:
        directory.write_files({
            "leaderboard.json": lambda path: path.write_text(as_json, encoding="utf-8"),
            "leaderboard.md": lambda path: path.write_text(text, encoding="utf-8"),
            "leaderboard.html": lambda path: path.write_text(leaderboard_page.page(board),
                                                             encoding="utf-8")},
            quiet=args.quiet)
    _say_done(say, args, f"{len(rows)} row(s) x {len(episodes)} episode(s) of {suite.name}",
              wall_time)
    return status


def _run_fdi(args: argparse.Namespace, parser: argparse.ArgumentParser, argv: Sequence[str],
             say: TextIO | None, held: contextlib.ExitStack) -> int:
    """``--detectors LIST``: the detectors in the loop of one controller (the first of
    ``--controllers``, else :data:`DETECTOR_DRIVER`) on the scenario, the Monte Carlo
    scenarios or the suite; prints the FDI table (:mod:`evaluate.reporting.fdi`), and with
    ``--out DIR`` writes ``fdi.md``, ``fdi.json`` and the figure. The same streaming, resume
    and executors as every study; an interrupted run writes no table (``--resume``)."""
    import agents.detectors  # registers the shipped detectors
    from agents.detectors.registry import available, label_of
    from evaluate.reporting import fdi

    names = eval_options.split(args.detectors)
    unknown = [n for n in names if n not in available()]
    if not names or unknown:
        parser.error(f"--detectors {args.detectors!r}: choose from {available()}")
    groups = None
    if args.suite is not None:
        episodes = suites.load(args.suite).episodes()
        study = [(s, seed) for _, s, seed in episodes]
        label, groups = args.suite, [family for family, _, _ in episodes]
    elif args.episodes is not None:
        if args.scenario is not None:
            parser.error("--episodes draws its scenarios from scenarios.randomized; "
                         "leave out --scenario")
        study = montecarlo.sample_scenarios(args.seed, args.episodes)
        label = "randomized"
    else:
        scenario = eval_options.load_scenario(args.scenario or "paper", parser)
        study, label = [(scenario, args.seed)], scenario.name
    if args.duration is not None:
        study = [(s.truncated(args.duration), seed) for s, seed in study]
    named = eval_options.split(args.controllers) if args.controllers else [DETECTOR_DRIVER]
    driver = named[0]
    if driver not in agents.registry.available():
        parser.error(f"unknown controller {driver!r}; registered: {agents.registry.available()}")
    gains, _, _ = eval_options.gain_kwargs(args.gains, args.overrides, parser, [driver], say)
    watching = {driver: tuple(names)}
    compile_kernels(study, [driver], gains, say, detectors=watching)
    tasks = montecarlo.tasks([driver], study, policy_kwargs=gains, imports=args.imports,
                             detectors=watching)
    results, wall_time, interrupted, status, directory = _run_study(
        tasks, args, parser, argv, held, batch_size=DIAGNOSIS_BATCH_SIZE)
    if interrupted is not None:
        return status
    records = {n: [r.fdi[n] for r in results if r.fdi is not None] for n in names}
    if groups is not None:
        groups = [groups[r.episode] for r in results if r.fdi is not None]
    if not all(records.values()):
        parser.error("no episode gave an FDI record (every run failed at its start)")
    labels = {n: label_of(n) for n in names}
    context = {"scenario": label, "controller": driver, "episodes": len(study),
               "command": shlex.join(["puma-eval", *argv]),
               "statuses": {s: sum(r.status == s for r in results)
                            for s in ("ok", "diverged", "failed")},
               "wall_time_s": round(wall_time, 1)}
    document = fdi.fdi_document(records, labels, context, groups)
    text = fdi.fdi_markdown(document)
    as_json = json.dumps(document, indent=1, allow_nan=False) + "\n"
    print(as_json if args.format == "json" else text, end="")
    if directory is not None:
        writers: dict[str, Callable[[Path], None]] = {
            "fdi.md": lambda path: path.write_text(text, encoding="utf-8"),
            "fdi.json": lambda path: path.write_text(as_json, encoding="utf-8")}
        if args.figures is not False:
            writers[fdi.FDI_FIGURE] = partial(fdi.save_curve_figure, document)
        directory.write_files(writers, quiet=args.quiet)
    _say_done(say, args, f"{', '.join(names)} on {driver} x {len(study)} episode(s)", wall_time)
    return status
