"""What batching gives puma-tune: one round of trials evaluated three ways, same numbers.

A round of ``puma-tune`` is B trials of each of the five classical controllers, each trial K
training episodes plus the nominal one. This times one such round (the trials drawn at random
from the search spaces, episodes cut to ``--duration`` seconds to keep the benchmark short):

1. one batched run of every trial of every controller (what ``evaluate.studies.tuning.study.optimize`` does);
2. one batched run per trial (the K + 1 episodes of one gain set on the vector env);
3. the per-episode path (``run_tasks(batched=False)``, one env per episode), on the first
   ``--reference-trials`` trials of each controller, scaled to the round.

The objectives of 1 and 2 agree exactly, those of 3 to 1e-9 (the engines' equivalence).

Usage::

    python benchmarks/bench_tune.py                 # B = 8, K = 16, 2 s episodes
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agents.registry import gains_class_of
from evaluate.cli.puma_tune import DEFAULT_CONTROLLERS
from evaluate.studies.tuning.objective import scenario_sets, score_candidates
from evaluate.studies.tuning.space import search_space


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch-trials", type=int, default=8)
    parser.add_argument("--train-episodes", type=int, default=16)
    parser.add_argument("--duration", type=float, default=2.0)
    parser.add_argument("--reference-trials", type=int, default=1)
    args = parser.parse_args()
    sets = scenario_sets(0, args.train_episodes, 1, 1, duration=args.duration)
    rng = np.random.default_rng(0)
    candidates = []
    for controller in DEFAULT_CONTROLLERS:
        for _ in range(args.batch_trials):
            point = {name: float(np.exp(rng.uniform(np.log(t.low), np.log(t.high))))
                     if t.log else float(rng.uniform(t.low, t.high))
                     for name, t in search_space(controller).items()}
            candidates.append((controller,
                               gains_class_of(controller).from_multipliers(point).to_dict()))
    score_candidates(candidates[::args.batch_trials], sets.train[:1])  # compile, warm

    start = time.perf_counter()
    together, _ = score_candidates(candidates, sets.train, sets.nominal)
    one_batch = time.perf_counter() - start
    start = time.perf_counter()
    apart = [score_candidates([c], sets.train, sets.nominal)[0][0] for c in candidates]
    per_trial = time.perf_counter() - start
    reference = [c for k, c in enumerate(candidates)
                 if k % args.batch_trials < args.reference_trials]
    start = time.perf_counter()
    single, _ = score_candidates(reference, sets.train, sets.nominal, batched=False)
    per_episode = (time.perf_counter() - start) * len(candidates) / len(reference)
    assert [s.objective for s in together] == [s.objective for s in apart]
    by_key = {id(c): s for c, s in zip(candidates, together)}
    assert all(np.isclose(by_key[id(c)].objective, s.objective, rtol=1e-9)
               for c, s in zip(reference, single))

    episodes = len(candidates) * (args.train_episodes + 1)
    print(f"One round: {len(candidates)} trials x {args.train_episodes + 1} episodes = "
          f"{episodes} episodes of {args.duration:g} s\n")
    print("| engine | s per round | vs one batch |\n| --- | ---: | ---: |")
    for name, seconds in (("one batch for the round", one_batch),
                          ("one batch per trial", per_trial),
                          ("per episode (scaled)", per_episode)):
        print(f"| {name} | {seconds:.1f} | {seconds / one_batch:.1f} |")


if __name__ == "__main__":
    main()
