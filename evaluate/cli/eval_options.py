"""``puma-eval``'s options: its command line (:func:`build_parser`) and the options resolved and
checked: the controllers, their gains, the plugins, the scenario, and every value that is
refused before anything runs.

Every function here either returns what an option means or stops with a one-line usage error
(``parser.error``: exit status 2) naming the option; :func:`check_arguments` checks the plain
values (docs/evaluation.md, "Command line").
"""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, TextIO

import agents
from agents.learned.policy import DEFAULT_MODEL_PATH
from evaluate.reporting import tables
from evaluate.running.executors import add_executor_options, check_executor_options
from evaluate.scoring.metrics import METRICS
from evaluate.studies.leaderboard import Row
from puma_env.episodes import scenarios, suites
from puma_env.episodes.scenario import Scenario

__all__ = ["DEFAULT_GAINS", "DEFAULT_GROUPS", "MAX_EPISODES", "add_gain_options",
           "build_parser", "check_arguments", "controllers", "default_controllers", "gain_kwargs",
           "gain_rows", "gain_set_caption", "import_plugin", "load_scenario", "split",
           "usage_errors"]

#: Most episodes of a Monte Carlo study: their results (a few kB each, per controller) are
#: held in memory for the tables.
MAX_EPISODES = 1_000_000
#: The ``--gains`` name of every controller's default gains.
DEFAULT_GAINS = "default"


#: The groups whose controllers ``puma-eval`` runs unnamed: every shipped law (the paper's
#: baselines and controller, the active DOB, the industrial CTC+FF) and a user's; not the
#: ablations, and the learned models by their own rule (``--sac-model``).
DEFAULT_GROUPS = ("classical", "active", "industrial")


def default_controllers() -> list[str]:
    """Every registered controller of :data:`DEFAULT_GROUPS`, in registration order (the
    paper's baselines, its controller, the other shipped laws, then a user's)."""
    return agents.registry.in_group(*DEFAULT_GROUPS)


def split(text: str) -> list[str]:
    """The items of a comma-separated list, stripped, empty ones left out."""
    return [item.strip() for item in text.split(",") if item.strip()]


@contextlib.contextmanager
def usage_errors(parser: argparse.ArgumentParser, option: str) -> Iterator[None]:
    """Within the block, a ValueError (a scenario's field refused, say, for a
    ``--duration`` below the control step) is the usage error ``option: message``."""
    try:
        yield
    except ValueError as exc:
        parser.error(f"{option}: {exc}")


# --- gains: shipped or file gain sets, and one-off overrides ----------------------------------


def add_gain_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--gains", metavar="NAME|FILE.json",
        help="a gain set (agents.gain_sets): default, a shipped one (e.g. tuned, tuned-noisy) "
             "or a JSON file; controllers it has no gains for keep their defaults. With "
             "--suite, a comma-separated list: one leaderboard row per controller and set")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[],
        metavar="CONTROLLER.GAIN=V[,V,V]",
        help="override one gain, e.g. pid.kp=100,200,300 (one value for every joint, or "
             "three); repeatable, applied after --gains")


def gain_kwargs(spec: str | None, overrides: Sequence[str], parser: argparse.ArgumentParser,
                controllers: Sequence[str], say: TextIO | None
                ) -> tuple[dict[str, dict[str, Any]], str, list[str]]:
    """The gains of the gain set ``spec`` (None or ``"default"``: the defaults) and of the
    ``--set`` overrides, per controller (empty for the defaults); the set's name; the
    controllers it has no gains for."""
    from agents.gain_sets import load_gain_set

    kwargs: dict[str, dict[str, Any]] = {name: {} for name in controllers}
    name_of_set, missing = DEFAULT_GAINS, []
    if spec not in (None, DEFAULT_GAINS):
        try:
            gain_set = load_gain_set(spec)
        except ValueError as exc:
            parser.error(f"--gains: {exc}")
        name_of_set = gain_set.name
        for name in controllers:
            if name in gain_set.controllers:
                kwargs[name] = gain_set.gains_for(name)
        missing = [n for n in controllers if n not in gain_set.controllers]
        if missing and say is not None:
            print(f"puma-eval: gain set {gain_set.name!r} has no gains for {missing}: "
                  "defaults used", file=say)
    for override in overrides:
        target, _, values = override.partition("=")
        name, _, gain = target.partition(".")
        if name not in kwargs or not gain or not values:
            parser.error(f"--set {override!r}: expected CONTROLLER.GAIN=V[,V,V] with a "
                         f"controller of this run ({', '.join(controllers)})")
        try:
            numbers = [float(v) for v in values.split(",")]
        except ValueError:
            parser.error(f"--set {override!r}: the values must be numbers")
        kwargs[name][gain] = numbers if len(numbers) > 1 else numbers[0]
    for name, gains in kwargs.items():
        if agents.registry.plugin_of(name) is not None:
            continue  # a plugin's code runs in worker processes only: bad gains fail its rows
        try:
            agents.registry.make(name, **gains)
        except (TypeError, ValueError) as exc:
            parser.error(f"gains of {name}: {exc}")
        except SystemExit as exc:
            parser.error(f"controller {name} called sys.exit({exc.code!r}) when built")
    return {name: gains for name, gains in kwargs.items() if gains}, name_of_set, missing


def gain_set_caption(spec: str | None, overrides: Sequence[str]) -> str:
    """The gain set of ``--gains spec`` as a table's caption names it: ``default``, a shipped
    set with its file (``tuned from agents/gains/tuned.json``) or the JSON file given,
    then the ``--set`` overrides. A study's own output is a file (``--gains
    runs/tuned/tuned.json``); the bare name ``tuned`` is the shipped set, whatever a study
    wrote."""
    from agents.gain_sets import GAINS_DIR

    name = DEFAULT_GAINS if spec is None else spec
    if name != DEFAULT_GAINS and Path(name).suffix != ".json" and not Path(name).is_file():
        name = f"{name} from {GAINS_DIR.parent.name}/{GAINS_DIR.name}/{name}.json"
    return name + "".join(f" --set {override}" for override in overrides)


def gain_rows(args: argparse.Namespace, parser: argparse.ArgumentParser,
              controllers: Sequence[str], policy_kwargs: dict[str, dict[str, Any]],
              say: TextIO | None) -> list[Row]:
    """The leaderboard rows of ``--suite``: every controller with every gain set of
    ``--gains`` (default: the defaults), controller by controller. A controller a set has no
    gains for runs with its defaults, in one row labelled ``default``."""
    specs = split(args.gains) if args.gains else [DEFAULT_GAINS]
    per_set = [gain_kwargs(spec, args.overrides, parser, controllers, say) for spec in specs]
    rows: list[Row] = []
    for controller in controllers:
        for gains, set_name, missing in per_set:
            name = DEFAULT_GAINS if controller in missing else set_name
            if any(o.startswith(f"{controller}.") for o in args.overrides):
                name += "+set"
            row = Row(controller, name, {**policy_kwargs.get(controller, {}),
                                         **gains.get(controller, {})})
            if row not in rows:
                rows.append(row)
    return rows


# --- controllers, plugins, the scenario -------------------------------------------------------


def import_plugin(spec: str, parser: argparse.ArgumentParser) -> None:
    """Import a module by name, or a ``.py`` file by path (its controllers then register);
    the tasks carry ``spec`` too, so worker processes import it the same way."""
    try:
        agents.registry.import_plugins([spec])
    except Exception as exc:  # noqa: BLE001 - any failure of the user's code is a usage error
        parser.error(f"--import {spec}: {type(exc).__name__}: {exc}")  # sys.exit: ImportError


def load_scenario(spec: str, parser: argparse.ArgumentParser) -> Scenario:
    """The scenario of ``--scenario`` (:func:`puma_env.episodes.scenarios.resolve`); a sampler, or
    anything that cannot be read, is a usage error."""
    try:
        scenario = scenarios.resolve(spec)
    except (OSError, ValueError, TypeError) as exc:
        parser.error(f"--scenario {spec}: {exc}")
    if not isinstance(scenario, Scenario):
        parser.error(f"--scenario {spec!r} draws a scenario at random: for randomized "
                     "scenarios use --episodes N")
    return scenario


def _sac_unusable(model: Path | None) -> str | None:
    """Why SAC cannot be evaluated with ``model`` (a zip path), or None if it can."""
    if "sac" not in agents.registry.available():
        return "no 'sac' policy is registered in agents"
    if model is None:
        return f"no model given (--sac-model) and none shipped at {DEFAULT_MODEL_PATH}"
    try:
        agents.registry.make("sac", model_path=model)
    except Exception as exc:  # noqa: BLE001 - any reason not to run it is reported
        return f"{type(exc).__name__}: {exc}"
    return None


def controllers(args: argparse.Namespace, parser: argparse.ArgumentParser,
                say: TextIO | None) -> tuple[list[str], dict[str, dict[str, Any]]]:
    """The controllers to run, in the user's order, and the extra arguments of each.

    SAC asked for (named in ``--controllers`` or given ``--sac-model``) and unusable is a
    usage error; SAC joining the default set because a model is shipped is skipped with the
    reason on ``say`` instead.
    """
    registered = agents.registry.available()
    named = split(args.controllers) if args.controllers else None
    twice = sorted({n for n in named or () if named.count(n) > 1})
    if twice:
        parser.error(f"--controllers {args.controllers!r} names {', '.join(twice)} more than "
                     "once")
    unknown = [n for n in named or () if n not in registered and n != "sac"]
    if unknown:
        parser.error(f"unknown controller(s) {unknown}; registered: {registered}")
    chosen = list(named) if named else default_controllers()
    model = args.sac_model or (DEFAULT_MODEL_PATH if DEFAULT_MODEL_PATH.is_file() else None)
    asked = args.sac_model is not None or "sac" in chosen
    kwargs: dict[str, dict[str, Any]] = {}
    if asked or (named is None and model is not None):
        reason = _sac_unusable(model)
        if reason is None:
            if "sac" not in chosen:
                chosen.append("sac")
            kwargs["sac"] = {"model_path": str(model)}
        elif asked:
            parser.error(f"SAC cannot be evaluated: {reason}")
        elif say is not None:
            print(f"puma-eval: SAC skipped: {reason}", file=say)
    if not chosen:
        parser.error("no controller to evaluate")
    return chosen, kwargs


# --- plain values ------------------------------------------------------------------------------


def check_arguments(args: argparse.Namespace, parser: argparse.ArgumentParser,
                    say: TextIO | None) -> None:
    """Every bad value is a one-line usage error (exit 2), before anything runs."""
    if args.workers < 1:
        parser.error("--workers must be >= 1")
    if args.workers > (os.cpu_count() or 1) and say is not None:
        print(f"puma-eval: warning: --workers {args.workers} exceeds the {os.cpu_count()} "
              "cores of this machine; the extra processes only compete for them", file=say)
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    if args.duration is not None and not 0.0 < args.duration < float("inf"):
        parser.error(f"--duration must be a positive, finite number of seconds, got "
                     f"{args.duration}")
    if args.controllers is not None and not split(args.controllers):
        parser.error(f"--controllers {args.controllers!r} names no controller")
    if args.episodes is not None and not 1 <= args.episodes <= MAX_EPISODES:
        parser.error(f"--episodes must lie in [1, {MAX_EPISODES}] (each episode's results "
                     f"are kept in memory), got {args.episodes}")
    if (args.resume or args.overwrite) and args.out is None:
        parser.error("--resume and --overwrite need --out DIR")
    if args.resume and args.overwrite:
        parser.error("--resume and --overwrite exclude each other")
    check_executor_options(args, parser)
    if args.suite is None:
        if args.gains is not None and len(split(args.gains)) > 1:
            parser.error(f"--gains {args.gains!r}: a list of gain sets needs --suite")
        return
    given = [option for option, used in (
        ("--scenario", args.scenario is not None), ("--episodes", args.episodes is not None),
        ("--seed", args.seed != 0), ("--compare-paper", args.compare_paper),
        ("--figures", bool(args.figures)), ("--metrics", args.metrics != ",".join(tables.PAPER_METRICS)),
        ("--format " + args.format, args.format not in ("markdown", "json"))) if used]
    if given:
        parser.error(f"--suite runs the suite's own episodes and seeds and prints its "
                     f"leaderboard (markdown or json): leave out {', '.join(given)}")
    if args.gains is not None and not split(args.gains):
        parser.error(f"--gains {args.gains!r} names no gain set")


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``puma-eval``."""
    parser = argparse.ArgumentParser(
        allow_abbrev=False, prog="puma-eval",
        description="Score controllers on PumaFaulty-v0: the paper's Table 1 analog (IAE, ISE, "
                    "IATE, ISV per joint) on one scenario, a Monte Carlo study, or the "
                    "leaderboard of a benchmark suite (--suite).",
        epilog="Outputs and conventions: docs/evaluation.md.")
    parser.add_argument(
        "--controllers", metavar="LIST",
        help="comma-separated registered names (default: every shipped law, "
             f"{', '.join(default_controllers())}; the ablations "
             f"{', '.join(agents.registry.in_group('ablation'))} only when named; sac when a model "
             "is given or shipped)")
    parser.add_argument(
        "--import", dest="imports", action="append", default=[], metavar="MODULE|FILE.py",
        help="import a module or a Python file first, e.g. one that registers your own "
             "controller with agents.registry.register (repeatable)")
    parser.add_argument(
        "--scenario", metavar="NAME|FILE.json",
        help=f"a named scenario ({', '.join(scenarios.available())}) or a Scenario JSON file "
             "(default: paper); not with --episodes")
    parser.add_argument(
        "--suite", choices=suites.names(),
        help="run every episode of a benchmark suite (puma_env.episodes.suites) and print its "
             "leaderboard; --out DIR writes leaderboard.json, leaderboard.md and leaderboard.html")
    parser.add_argument("--duration", type=float, metavar="SECONDS",
                        help="cut every scenario to this length (faults starting later dropped)")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of env.reset, and of the Monte Carlo scenarios (default 0)")
    parser.add_argument("--episodes", type=int, metavar="N",
                        help="Monte Carlo: N scenarios from scenarios.randomized; every "
                             "controller runs each of them")
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="local processes running episodes in parallel (default 1; the "
                             "results do not depend on it)")
    parser.add_argument("--format", choices=tables.FORMATS, default="markdown",
                        help="format of the table on stdout (default markdown; latex needs "
                             "\\usepackage{booktabs})")
    parser.add_argument(
        "--metrics", default=",".join(tables.PAPER_METRICS), metavar="LIST",
        help=f"comma-separated columns out of {', '.join(METRICS)}, or 'all' (default: the "
             "paper's iae,ise,iate,isv)")
    parser.add_argument("--out", type=Path, metavar="DIR",
                        help="write the table in every format, the trajectories (.npz), the "
                             "figures (PNG) and a JSON record of the run into DIR")
    parser.add_argument("--figures", action=argparse.BooleanOptionalAction, default=None,
                        help="write figures into --out DIR (default: yes with --out)")
    parser.add_argument("--compare-paper", action="store_true",
                        help="print the paper's Table 1 beside ours, and why they differ")
    parser.add_argument("--sac-model", type=Path, metavar="PATH",
                        help=f"evaluate this SAC model too (default: {DEFAULT_MODEL_PATH.name} "
                             "if shipped in agents/models)")
    parser.add_argument("--resume", action="store_true",
                        help="finish the interrupted run in --out DIR: the episodes of its "
                             "episodes.jsonl are not run again")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace the run in --out DIR (its files are removed first)")
    parser.add_argument(
        "--detectors", metavar="LIST",
        help="fault diagnosis: run these detectors (agents.detectors: momentum, cusum, torque) "
             "in the loop of the first of --controllers (default pid_smc) on the scenario, "
             "the --episodes or the --suite, and print their FDI table; --out DIR writes "
             "fdi.md, fdi.json and the delay-vs-false-alarm figure (docs/fdi.md)")
    add_executor_options(parser, "batches of episodes")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress bar and no messages on stderr")
    add_gain_options(parser)
    return parser
