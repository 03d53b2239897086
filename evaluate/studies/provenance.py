"""Provenance of the shipped results: what each one depends on, as digests that a change of
the code moves, so that a published number that no longer follows from the code is caught by
a test (``tests/test_provenance.py``) and not by a reader.

A shipped result (the gain files, the generated tables of README.md and docs/, the
leaderboard, the RL study) is an entry of the manifest ``docs/results/provenance.json``,
written by the tool that regenerates it (:func:`record`): the command to rerun, the digests of
the files and generated blocks it wrote, and the digest of every *component* its numbers come
from. A component's digest is a fingerprint of its behaviour, not of its source text:

``closed-loop:<controller>[@<gains>]``
    The controller, with a gain set's gains, run by the batched judge on the probe episodes
    (:func:`probe_episodes`: one episode of every family of the suite ``ftc-v1``, its times
    compressed five-fold, so that every fault, sensor fault, payload change, drive lag and
    delay acts within two seconds). The digest covers the law, the gains, the step kernels,
    the sensor chain and the online metrics.
``sampler``
    The randomized scenarios (:func:`puma_env.scenarios.randomized`, with and without the
    options of real joints) that the Monte Carlo studies and the tuning draw.
``statistics``
    The bootstrap intervals, the Friedman and Wilcoxon-Holm tests and the episode cost on a
    fixed sample.
``tuning``
    The tuning protocol: the objective, the budget rule, the scenario sets of a study seed and
    the scores of the default gains on the probe episodes.
``suite:<name>``
    A frozen suite's checksum.
``file:<path>``
    A file's SHA-256 (a learned model's actor, a gain file), relative to the repository.

A digest is the SHA-256 of the canonical JSON of the numbers, each rounded to 10 significant
digits, so that a refactoring that keeps the numbers (to about 1e-10) keeps the digests, while
a change of a law, a kernel or the sampler moves them. A change the probes do not reach goes
unnoticed: they are built to reach every branch of the plant and of the laws.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from puma_env.scenario import Scenario

__all__ = ["MANIFEST", "ROOT", "block_text", "check", "component_digest", "probe_episodes",
           "record"]

ROOT = Path(__file__).resolve().parents[2]
#: The manifest of the shipped results.
MANIFEST = ROOT / "docs" / "results" / "provenance.json"
#: Probe episodes run this fraction of their family's times (onsets, ends, payload times).
PROBE_TIME_SCALE = 0.2
#: Significant digits kept of every number before hashing.
DIGITS = 10
#: Seed of the sampler's probe draws and of the statistics' fixed sample.
PROBE_SEED = 20261223
_TIME_KEYS = ("onset", "end", "times", "t_final", "duration")


def _canonical(value: Any) -> Any:
    """``value`` with every float rounded to :data:`DIGITS` significant digits (as text)."""
    if isinstance(value, Mapping):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_canonical(v) for v in value.tolist()]
    if isinstance(value, (bool, np.bool_)) or value is None or isinstance(value, str):
        return value if not isinstance(value, np.bool_) else bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    x = float(value)
    return f"{x:.{DIGITS - 1}e}" if math.isfinite(x) else str(x)


def digest(value: Any) -> str:
    """The 16-hex-digit SHA-256 digest of the rounded canonical JSON of ``value``."""
    text = json.dumps(_canonical(value), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _compress(data: Any) -> Any:
    """A scenario dict with every time (onset, end, payload times, t_final, duration) scaled
    by :data:`PROBE_TIME_SCALE`."""
    if isinstance(data, Mapping):
        return {k: (_scale(v) if k in _TIME_KEYS else _compress(v)) for k, v in data.items()}
    if isinstance(data, list):
        return [_compress(v) for v in data]
    return data


def _scale(value: Any) -> Any:
    if value is None:
        return None
    if isinstance(value, list):
        return [PROBE_TIME_SCALE * v for v in value]
    return PROBE_TIME_SCALE * value


@cache
def probe_episodes() -> tuple[tuple[Scenario, int], ...]:
    """The first episode of every family of ``ftc-v1``, its times compressed by
    :data:`PROBE_TIME_SCALE` (10 s become 2 s), with the suite's env seeds."""
    from puma_env import suites

    suite = suites.load("ftc-v1")
    probes = []
    for family in suite.families:
        scenario, seed = family.entries[0]
        probes.append((Scenario.from_dict(_compress(scenario)), seed))
    return tuple(probes)


def _closed_loop(controller: str, gains: str | None) -> Any:
    from evaluate.running.episode import EpisodeTask
    from evaluate.running.lockstep import run_batch

    kwargs = {} if gains is None else {"gains": gains}
    tasks = [EpisodeTask(controller, scenario, seed, episode=i, policy_kwargs=kwargs)
             for i, (scenario, seed) in enumerate(probe_episodes())]
    return [{"status": r.status, "end_time": r.end_time, "error": r.error,
             "metrics": None if r.metrics is None else r.metrics.to_dict()}
            for r in run_batch(tasks)]


def _sampler() -> Any:
    from evaluate.studies.montecarlo import sample_scenarios
    from puma_env import scenarios

    def real_joints(rng: np.random.Generator) -> Scenario:
        return scenarios.randomized(rng, vary_motion=True, max_sensor_faults=2,
                                    actuator_time_constant=(0.002, 0.01),
                                    actuator_rate_limit=(1e4, 4e4),
                                    measurement_delay_steps=(0, 3),
                                    encoder_resolution=(1e-4, 5.8e-5, 1.17e-4),
                                    velocity_filter_hz=200.0)

    return [[[s.to_dict(), seed] for s, seed in sample_scenarios(PROBE_SEED, 24, sampler=draw)]
            for draw in (scenarios.randomized, real_joints)]


def _statistics() -> Any:
    from evaluate.scoring import bootstrap, significance
    from evaluate.scoring.cost import geometric_mean
    from evaluate.scoring.seeds import improvement_probability, iqm_interval

    rng = np.random.default_rng(PROBE_SEED)
    sample = rng.lognormal(size=(4, 40)) * np.array([[1.0], [1.1], [0.9], [2.0]])
    friedman = significance.friedman(sample.T)
    return {"bootstrap": bootstrap.bootstrap_ci(sample, n_resamples=999),
            "friedman": friedman, "wilcoxon_holm": significance.wilcoxon_holm(sample.T, best=2),
            "geometric_mean": [geometric_mean(row) for row in sample],
            "iqm": iqm_interval(sample[:2, :10]),
            "improvement": improvement_probability(sample[:2, :10], sample[2:, :10])}


def _tuning() -> Any:
    from agents.registry import gains_class_of
    from evaluate.studies.tuning.objective import (EFFORT_DESCRIPTION, OBJECTIVE_DESCRIPTION,
                                                   scenario_sets, score_candidates)
    from evaluate.studies.tuning.space import search_space
    from evaluate.studies.tuning.study import budget, budget_rule

    controllers = ("ctc", "pid", "pid_smc", "nftsmc", "aft2ftsmc")
    sets = scenario_sets(0, 4, 4, 4)
    probes = probe_episodes()
    scores, _ = score_candidates([(c, gains_class_of(c)().to_dict()) for c in controllers],
                                 probes, probes[0][0])
    return {"objective": OBJECTIVE_DESCRIPTION, "effort": EFFORT_DESCRIPTION,
            "budget": budget_rule(), "trials": {c: budget(c) for c in controllers},
            "spaces": {c: {k: vars(v) for k, v in search_space(c).items()} for c in controllers},
            "sets": sets.describe(), "scores": [vars(s) for s in scores]}


def _plain(value: Any) -> Any:
    """Dataclasses and named tuples as dicts, for :func:`digest`."""
    if hasattr(value, "_asdict"):
        return {k: _plain(v) for k, v in value._asdict().items()}
    if hasattr(value, "__dataclass_fields__"):
        return {k: _plain(getattr(value, k)) for k in value.__dataclass_fields__}
    if isinstance(value, Mapping):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


@cache
def component_digest(component: str) -> str:
    """The digest of one component (see the module docstring for the names)."""
    kind, _, name = component.partition(":")
    if kind == "closed-loop" and name:
        controller, _, gains = name.partition("@")
        return digest(_closed_loop(controller, gains or None))
    if kind == "suite" and name:
        from puma_env import suites

        return suites.load(name).checksum()[:16]
    if kind == "file" and name:
        return hashlib.sha256((ROOT / name).read_bytes()).hexdigest()[:16]
    computed = {"sampler": _sampler, "statistics": _statistics, "tuning": _tuning}
    if component not in computed:
        raise ValueError(f"unknown provenance component {component!r}: one of "
                         "closed-loop:<controller>[@<gains>], suite:<name>, file:<path>, "
                         f"{', '.join(computed)}")
    return digest(_plain(computed[component]()))


def block_text(path: Path, marker: str) -> str:
    """The generated block ``<!-- marker:begin --> ... <!-- marker:end -->`` of a file."""
    found = re.search(rf"<!-- {re.escape(marker)}:begin -->\n(.*?)<!-- {re.escape(marker)}:end -->",
                      path.read_text(encoding="utf-8"), re.DOTALL)
    if found is None:
        raise ValueError(f"{path.relative_to(ROOT)} has no <!-- {marker}:begin --> block")
    return found.group(1)


def _outputs(files: Iterable[str], blocks: Iterable[str]) -> dict[str, str]:
    """Digests of written files (paths relative to the repository) and of generated blocks
    (``"README.md#results"``)."""
    out = {}
    for name in files:
        out[name] = hashlib.sha256((ROOT / name).read_bytes()).hexdigest()[:16]
    for name in blocks:
        path, _, marker = name.partition("#")
        out[name] = hashlib.sha256(block_text(ROOT / path, marker).encode()).hexdigest()[:16]
    return out


def _read_manifest() -> dict[str, Any]:
    if MANIFEST.is_file():
        return json.loads(MANIFEST.read_text(encoding="utf-8"))
    return {"format": "puma-faulty provenance", "results": {}}


def record(name: str, *, command: str, components: Sequence[str], files: Sequence[str] = (),
           blocks: Sequence[str] = ()) -> None:
    """Record in the manifest that the result ``name`` was made by ``command`` from the
    current code: the digests of its ``components``, of its ``files`` and of its ``blocks``."""
    manifest = _read_manifest()
    manifest["results"][name] = {
        "command": command,
        "components": {c: component_digest(c) for c in sorted(set(components))},
        "outputs": _outputs(files, blocks)}
    manifest["results"] = dict(sorted(manifest["results"].items()))
    MANIFEST.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")


def check(name: str, entry: Mapping[str, Any]) -> list[str]:
    """What no longer matches for the manifest entry ``name``: one line per changed component
    or edited output, naming the command that regenerates it (empty when it is current)."""
    problems = []
    for component, recorded in entry["components"].items():
        now = component_digest(component)
        if now != recorded:
            problems.append(f"{name}: {component} changed (recorded {recorded}, now {now})")
    files = [k for k in entry["outputs"] if "#" not in k]
    blocks = [k for k in entry["outputs"] if "#" in k]
    for output, now in _outputs(files, blocks).items():
        if now != entry["outputs"][output]:
            problems.append(f"{name}: {output} was edited after it was generated")
    return [f"{p}; regenerate with: {entry['command']}" for p in problems]
