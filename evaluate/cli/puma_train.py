"""``puma-train``: train learned agents on PumaFaulty-v0, one run per seed, validated by the judge.

Examples
--------
::

    puma-train --algo sac --base pid_smc --base-gains tuned --seeds 0-9 --out runs/rl
    puma-train --algo ppo --base none --seeds 0-4 --timesteps 60000 --out runs/rl
    puma-train ... --resume                       # continue interrupted runs, skip finished ones
    puma-train ... --executor dask-local --workers 2   # the seeds as tasks on a Dask cluster

Each run goes to ``OUT/<algo>-<base>[-<gains>]/seed-<k>/`` (:func:`evaluate.studies.training.
train_run`); its selected model is ``selected.zip``, scored by ``puma-eval`` or the RL study
(``docs/rl.md``). Needs the ``rl`` extra (stable-baselines3, torch).
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from evaluate.running.executors import (ExecutorError, add_executor_options,
                                        check_executor_options, open_executor)
from evaluate.studies.training import (CONDITIONS, TrainingConfig, TrainingInterrupted,
                                       run_directory, train_run)

__all__ = ["build_parser", "main", "parse_seeds"]


def parse_seeds(text: str) -> list[int]:
    """``"0-9"``, ``"3"`` or ``"0,2,5"`` (ranges and lists mix: ``"0-2,7"``) as seeds."""
    seeds: list[int] = []
    for part in text.split(","):
        low, dash, high = part.strip().partition("-")
        if not low.isdigit() or (dash and not high.isdigit()):
            raise ValueError(f"seeds must be like 0-9 or 0,2,5, got {text!r}")
        seeds.extend(range(int(low), int(high or low) + 1))
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must name each seed once, got {text!r}")
    return seeds


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``puma-train``."""
    parser = argparse.ArgumentParser(
        allow_abbrev=False, prog="puma-train",
        description="Train learned agents (SAC, PPO, TD3 of stable-baselines3) on "
        "PumaFaulty-v0: a residual on any registered controller or direct torque, one run "
        "per seed, the model kept chosen on a held-out validation set.")
    defaults = TrainingConfig()
    parser.add_argument("--algo", choices=("sac", "ppo", "td3"), default=defaults.algo)
    parser.add_argument("--base", default=defaults.base, metavar="NAME",
                        help="the controller the agent corrects (a registered name), or "
                             "'none' for direct torque (default: %(default)s)")
    parser.add_argument("--base-gains", default=defaults.base_gains, metavar="SET",
                        help="the base's gain set: tuned, tuned-noisy, a JSON file or "
                             "'default' (default: %(default)s)")
    parser.add_argument("--seeds", default="0", type=_seeds, help="e.g. 0-9 or 0,2,5")
    parser.add_argument("--timesteps", type=int, default=defaults.timesteps,
                        help="decisions per run, over all envs (default: %(default)s)")
    parser.add_argument("--n-envs", type=int, default=defaults.n_envs,
                        help="arms of the training vector env (default: %(default)s)")
    parser.add_argument("--validation-every", type=int, default=defaults.validation_every,
                        help="decisions between validations (default: %(default)s)")
    parser.add_argument("--validation-episodes", type=int, default=defaults.validation_count,
                        help="episodes of the held-out validation set (default: %(default)s)")
    parser.add_argument("--conditions", choices=CONDITIONS, default=defaults.conditions,
                        help="the plant of training and validation: ideal (PumaFaulty-v0's) "
                             "or real-arm (PumaFaulty-v1's, ftc-v2's) (default: %(default)s)")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR")
    parser.add_argument("--resume", action="store_true",
                        help="continue the interrupted runs in --out; finished ones are kept")
    parser.add_argument("--restart", action="store_true",
                        help="train the unfinished runs in --out again from the start (a "
                             "checkpoint of other code cannot be resumed); finished ones are "
                             "kept")
    parser.add_argument("--workers", type=int, default=1,
                        help="processes of --executor dask-local (default: %(default)s)")
    add_executor_options(parser, "the training runs (one task per seed)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _seeds(text: str) -> list[int]:
    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _configs(args: argparse.Namespace, parser: argparse.ArgumentParser) -> list[TrainingConfig]:
    """One configuration per seed; a usage error (exit 2) names what is wrong."""
    import agents.registry

    base = None if args.base == "none" else args.base
    if base is not None and base not in agents.registry.available():
        parser.error(f"--base {args.base!r}: not a registered controller; choose from "
                     f"{agents.registry.available()} or 'none'")
    gains = None if base is None or args.base_gains == "default" else args.base_gains
    try:
        configs = [TrainingConfig(algo=args.algo, base=base, base_gains=gains, seed=seed,
                                  timesteps=args.timesteps, n_envs=args.n_envs,
                                  validation_every=args.validation_every,
                                  validation_count=args.validation_episodes,
                                  conditions=args.conditions)
                   for seed in args.seeds]
    except ValueError as exc:
        parser.error(str(exc))  # exits
    return configs


def _require_rl_extra(parser: argparse.ArgumentParser) -> None:
    import importlib.util

    missing = [name for name in ("stable_baselines3", "torch")
               if importlib.util.find_spec(name) is None]
    if missing:
        parser.error(f"needs {' and '.join(missing)}: pip install \"puma-faulty[rl]\"")


def _summary(results: Sequence[dict[str, Any]]) -> str:
    lines = ["| run | seed | validation score (rad s) | selected at (decisions) | wall (s) |",
             "|---|---:|---:|---:|---:|"]
    for r in results:
        lines.append(f"| {r['name']} | {r['config']['seed']} | {r['validation_score']:.4g} | "
                     f"{r['selected_decisions']} | {r['wall_time_s']:.0f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``puma-train``; returns the exit status (130/143 when interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    check_executor_options(args, parser)
    _require_rl_extra(parser)
    configs = _configs(args, parser)
    jobs = [(config, run_directory(args.out, config)) for config in configs]
    if not args.quiet:
        print(f"puma-train: {len(jobs)} run(s) of {configs[0].name}, {args.timesteps} "
              f"decisions each, torch on {configs[0].torch_threads} thread(s) per run",
              file=sys.stderr)
    try:
        with open_executor(args.executor, args.scheduler, args.workers,
                           "puma-train") as executor:
            if executor is None:
                results = [train_run(c, d, resume=args.resume, restart=args.restart,
                                     progress=not args.quiet) for c, d in jobs]
            else:
                futures = [executor.submit(train_run, c, d, resume=args.resume,
                                           restart=args.restart) for c, d in jobs]
                results = [future.result() for future in futures]
    except TrainingInterrupted as stop:
        print(f"puma-train: {stop}; continue with --resume", file=sys.stderr)
        return 128 + stop.signal_number
    except KeyboardInterrupt:
        print("puma-train: interrupted; finished runs are kept, the others continue from "
              "their last validation with --resume", file=sys.stderr)
        return 128 + signal.SIGINT
    except ExecutorError as exc:
        print(f"puma-train: error: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        parser.error(str(exc))
    print(_summary(results))
    print(f"puma-train: selected models in {args.out}/<run>/seed-<k>/selected.zip")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
