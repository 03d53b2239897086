"""Cost and coverage of the Monte Carlo table's statistics (``evaluate.scoring.significance``).

1. The wall time of :func:`evaluate.reporting.summary.summarize` on a synthetic study of
   ``--episodes`` episodes x 6 controllers x 12 columns (IAE, ISE, IATE, ISV on 3 joints;
   lognormal values, 3 % of the runs diverged), with its default statistics (BCa, 9999
   resamples), and of the bootstrap alone on the same table. Median of ``--repeat`` runs.
2. The coverage of the 95 % BCa interval of the mean for 5 to 100 episodes, on a skewed
   (lognormal, sigma = 1) and a symmetric (normal) distribution: the fraction of 1000
   independent samples whose interval holds the true mean.

Prints markdown. Usage::

    python benchmarks/bench_stats.py [--episodes 1000] [--repeat 3]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import numpy as np

from evaluate.reporting.summary import summarize
from evaluate.reporting.tables import PAPER_METRICS
from evaluate.running.episode import EpisodeResult
from evaluate.scoring.bootstrap import bootstrap_ci
from evaluate.scoring.metrics import EpisodeMetrics

CONTROLLERS = tuple(f"controller-{k}" for k in range(6))


def synthetic_study(n_episodes: int, seed: int = 0) -> list[EpisodeResult]:
    """Controller ``k`` draws lognormal(0.1 k, 1) values; 3 % of the runs diverge."""
    rng = np.random.default_rng(seed)
    results = []
    for episode in range(n_episodes):
        for k, name in enumerate(CONTROLLERS):
            values = {m: tuple(rng.lognormal(0.1 * k, 1.0, size=3)) for m in PAPER_METRICS}
            values.update({m: (0.0, 0.0, 0.0) for m in ("rms", "peak", "chattering")})
            status = "diverged" if rng.random() < 0.03 else "ok"
            metrics = EpisodeMetrics(**values, faults=(), t_start=0.0, t_end=1.0,
                                     settle_threshold=0.01)
            results.append(EpisodeResult(name, episode, status, metrics, 1.0))
    return results


def time_summarize(n_episodes: int, repeat: int) -> tuple[float, float]:
    """Median wall time (s) of summarize, and of its bootstrap alone, on the synthetic study."""
    results = synthetic_study(n_episodes)
    table = np.array([[getattr(r.metrics, m)[j] if r.status == "ok" else np.nan
                       for m in PAPER_METRICS for j in range(3)] for r in results])
    table = table.reshape(n_episodes, -1)
    totals, bootstraps = [], []
    for _ in range(repeat):
        start = time.perf_counter()
        summarize(results, CONTROLLERS, PAPER_METRICS)
        totals.append(time.perf_counter() - start)
        start = time.perf_counter()
        bootstrap_ci(table)
        bootstraps.append(time.perf_counter() - start)
    return statistics.median(totals), statistics.median(bootstraps)


def coverage(n_episodes: int, distribution: str, samples: int = 1000) -> float:
    """Fraction of ``samples`` samples of ``n_episodes`` whose 95 % BCa interval holds the mean."""
    rng = np.random.default_rng(n_episodes)
    if distribution == "lognormal":
        x, mean = rng.lognormal(0.0, 1.0, size=(n_episodes, samples)), float(np.exp(0.5))
    else:
        x, mean = rng.normal(1.0, 1.0, size=(n_episodes, samples)), 1.0
    intervals = bootstrap_ci(x, n_resamples=1999)
    return float(np.mean([i.low <= mean <= i.high for i in intervals]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    print(f"Machine: {platform.processor() or platform.machine()}, Python "
          f"{platform.python_version()}, numpy {np.__version__}\n")
    total, bootstrap = time_summarize(args.episodes, args.repeat)
    print(f"| Study | summarize | its bootstrap |\n|---|---:|---:|\n"
          f"| {args.episodes} episodes x {len(CONTROLLERS)} controllers x 12 columns "
          f"| {total:.2f} s | {bootstrap:.2f} s |\n")
    sizes = (5, 10, 20, 50, 100)
    print("| Coverage of the 95 % BCa interval | " + " | ".join(f"n = {n}" for n in sizes)
          + " |\n|---|" + "---:|" * len(sizes))
    for distribution in ("normal", "lognormal"):
        print(f"| {distribution} | " + " | ".join(f"{coverage(n, distribution):.3f}"
                                                   for n in sizes) + " |")


if __name__ == "__main__":
    main()
