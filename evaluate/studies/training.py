"""One training run of a learned agent: SB3 on the batched env, validated by the judge.

A run (:func:`train_run`) trains one algorithm with one seed on scenarios drawn from
:func:`puma_env.episodes.scenarios.randomized`, validates the deterministic policy every
``validation_every`` decisions on a held-out set through the judge (the same episode cost as
``puma-tune`` and the leaderboard), and keeps the model with the best validation score: the
choice never looks at a test set. It checkpoints at every validation and on an interrupt, and
a resumed run continues from its last checkpoint; a finished run (``result.json``) is never
redone. The seed streams and why they cannot meet those of ``puma-tune`` or the suites:
``docs/rl.md``, "Training runs".
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import shutil
import signal
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from evaluate.running.dispatch import run_tasks
from evaluate.running.episode import EpisodeTask
from evaluate.running.journal import held
from evaluate.running.journal_lines import code_digest
from evaluate.running.workers import StudyInterrupted
from evaluate.scoring.cost import episode_cost, geometric_mean
from evaluate.studies import montecarlo, training_model
from evaluate.studies.machine_spread import arithmetic
from puma_env.episodes import scenarios
from puma_env.episodes.scenario import Scenario

__all__ = ["CONDITIONS", "LEARNED_CONTROLLER", "TRAINING_LOCK", "TRAINING_TAG", "VALIDATION_TAG",
           "OtherCode", "TrainingConfig", "TrainingInterrupted", "milestone_path", "run_directory",
           "scenario_sampler", "train_run", "training_code", "training_env_seed",
           "validation_episodes", "validation_score"]

#: Entropy tags of the training and validation streams (``SeedSequence([tag, seed])``): no
#: other study of the project seeds a stream with a list, so none can draw the same scenarios.
TRAINING_TAG, VALIDATION_TAG = 0x7075_6D61, 0x7661_6C69
#: The registered factory of :class:`agents.learned.policy.LearnedPolicy`: with
#: ``model_path=`` it replays any saved model (SAC, PPO or TD3); alone, the shipped SAC model.
LEARNED_CONTROLLER = "sac"
#: The lock a training run holds on its directory while it runs.
TRAINING_LOCK = ".puma-train.lock"
#: The plants a run trains and validates on, named as ``puma-tune``'s conditions: ``"ideal"``
#: is PumaFaulty-v0's (the controllers' own model, 400 N m drives, exact joint readings),
#: ``"real-arm"`` PumaFaulty-v1's, the plant of ftc-v2 (friction, the consensus parameter set,
#: the real drives, measured joints: :func:`puma_env.episodes.scenarios.on_the_real_arm`).
CONDITIONS = ("ideal", "real-arm")


def scenario_sampler(conditions: str = "ideal") -> Callable[[np.random.Generator], Scenario]:
    """The sampler ``rng -> Scenario`` of the training and validation episodes of a run on
    ``conditions`` (:data:`CONDITIONS`): :func:`~puma_env.episodes.scenarios.randomized`, on
    the real arm for ``"real-arm"`` (the sampler of ftc-v2's families, other seeds)."""
    if conditions not in CONDITIONS:
        raise ValueError(f"conditions must be one of {CONDITIONS}, got {conditions!r}")
    if conditions == "real-arm":
        return scenarios.on_the_real_arm(scenarios.randomized)
    return scenarios.randomized


def training_env_seed(seed: int) -> int:
    """The seed of run ``seed``'s training env (arm ``i`` draws from ``seed + i``)."""
    return int(np.random.SeedSequence([TRAINING_TAG, seed]).generate_state(1)[0])


def validation_episodes(count: int, conditions: str = "ideal") -> list[tuple[Scenario, int]]:
    """The held-out validation set: ``count`` randomized episodes on ``conditions``, the same
    for every run (the real arm's are the ideal ones' draws, played on the real arm)."""
    seed = int(np.random.SeedSequence([VALIDATION_TAG]).generate_state(1)[0])
    return montecarlo.sample_scenarios(seed, count, sampler=scenario_sampler(conditions))


@dataclass(frozen=True)
class TrainingConfig:
    """Everything that fixes a training run.

    Attributes
    ----------
    algo : {"sac", "ppo", "td3"}
    base : str or None
        The registered controller the agent corrects; None: direct torque.
    base_gains : str or None
        The base's gain set (``"tuned"``, ``"tuned-noisy"`` or a JSON path); None: defaults.
    seed : int
        Seed of the algorithm, of torch and of the training env's stream.
    timesteps : int
        Budget in agent decisions, summed over the envs (SB3's ``total_timesteps``).
    n_envs : int
        Arms of the training vector env.
    control_dt : float
        Decision period (s); the correction is held for ``control_dt / dt`` steps.
    history : int
        Recent errors among the agent's features.
    validation_every : int
        Decisions between validations (and checkpoints).
    validation_count : int
        Episodes of the held-out validation set.
    conditions : {"ideal", "real-arm"}
        The plant of the training and validation episodes (:data:`CONDITIONS`).
    milestones : tuple of int
        Budgets (decisions) at which the run validates too and keeps the model selected so
        far (:func:`milestone_path`): what validation would have shipped had the run stopped
        there, for learning curves against budget.
    hyperparams : dict
        Overrides of :data:`agents.learned.spec.DEFAULT_HYPERPARAMS` for ``algo``.
    torch_threads : int
        torch's intra-op threads: one, so that runs on the cores of a machine do not compete.
    """

    algo: str = "sac"
    base: str | None = "pid_smc"
    base_gains: str | None = "tuned"
    seed: int = 0
    timesteps: int = 60_000
    n_envs: int = 8
    control_dt: float = 0.01
    history: int = 2
    validation_every: int = 10_000
    validation_count: int = 8
    conditions: str = "ideal"
    milestones: tuple[int, ...] = ()
    hyperparams: dict[str, Any] = field(default_factory=dict)
    torch_threads: int = 1

    def __post_init__(self) -> None:
        from agents.learned.spec import ALGORITHMS

        if self.algo not in ALGORITHMS:
            raise ValueError(f"algo must be one of {ALGORITHMS}, got {self.algo!r}")
        for name in ("timesteps", "n_envs", "validation_every", "validation_count",
                     "torch_threads"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        scenario_sampler(self.conditions)  # raises for an unknown name
        object.__setattr__(self, "milestones", tuple(self.milestones))  # a JSON list too
        for budget in self.milestones:
            if (isinstance(budget, bool) or not isinstance(budget, int)
                    or not 0 < budget <= self.timesteps or budget % self.n_envs):
                raise ValueError(f"milestones must be multiples of n_envs ({self.n_envs}, "
                                 f"the decisions of one vector step) up to timesteps "
                                 f"({self.timesteps}), got {budget!r}")

    @property
    def name(self) -> str:
        """``<algo>-<base or direct>[-<gains>]``: the configuration, without the seed."""
        gains = f"-{Path(self.base_gains).stem}" if self.base and self.base_gains else ""
        return f"{self.algo}-{self.base or 'direct'}{gains}"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dictionary (the milestones as a list, as JSON reads it)."""
        return {**asdict(self), "milestones": list(self.milestones)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainingConfig:
        """Inverse of :meth:`to_dict`."""
        return cls(**data)


def training_code() -> str:
    """The digest of the code a run trains with: the judge's, controllers' and plant's
    (:func:`evaluate.running.journal_lines.code_digest`) and this loop's own modules."""
    digest = hashlib.sha256(code_digest().encode())
    for module in (Path(__file__), Path(training_model.__file__)):
        digest.update(module.read_bytes())
    return digest.hexdigest()


def run_directory(out: Path, config: TrainingConfig) -> Path:
    """Where the run of ``config`` lives under ``out``: ``<name>/seed-<k>``."""
    return out / config.name / f"seed-{config.seed}"


def milestone_path(run: Path, decisions: int) -> Path:
    """The model a run had selected at the milestone ``decisions``, as a ``model_path``
    (``budget-<decisions>.zip``: its ``.json`` metadata and ``.actor.npz`` are kept)."""
    return run / f"budget-{decisions}.zip"


class OtherCode(ValueError):
    """A run's checkpoint was made by other code: resuming it would train one run with two
    codes (:func:`train_run` with ``restart=True`` starts it again)."""


class TrainingInterrupted(KeyboardInterrupt):
    """A run stopped by SIGINT or SIGTERM after writing its checkpoint; ``--resume`` goes on."""

    def __init__(self, out: Path, decisions: int, signal_number: int) -> None:
        super().__init__(f"{out}: interrupted after {decisions} decisions; checkpoint written")
        self.out, self.decisions, self.signal_number = out, decisions, signal_number


def _files(out: Path) -> dict[str, Path]:
    return {"config": out / "config.json", "log": out / "validation.jsonl",
            "checkpoint": out / "checkpoint.zip", "buffer": out / "checkpoint.replay.pkl",
            "state": out / "state.json", "selected": out / "selected.zip",
            "result": out / "result.json"}


def _write_json(path: Path, content: Any) -> None:
    """Write under a temporary name, then rename: never a torn file."""
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(content, indent=2) + "\n")
    os.replace(partial, path)


def validation_score(controller: str, policy_kwargs: Mapping[str, Any],
                     episodes: list[tuple[Scenario, int]]) -> dict[str, Any]:
    """A controller's validation score: the geometric mean of its episode costs on
    ``episodes`` (and how many it lost); a saved model is ``LEARNED_CONTROLLER`` with its
    ``model_path``, a base alone its name and gains."""
    tasks = [EpisodeTask(controller=controller, scenario=scenario, seed=seed, episode=i,
                         policy_kwargs=dict(policy_kwargs))
             for i, (scenario, seed) in enumerate(episodes)]
    results = run_tasks(tasks)
    costs = [episode_cost(r, s.duration) for r, (s, _) in zip(results, episodes)]
    errors = sorted({r.error for r in results if r.status == "failed"})
    if errors:
        raise RuntimeError(f"validation of {controller} {dict(policy_kwargs)} failed: "
                           f"{errors[0]}")
    return {"score": geometric_mean(costs), "lost": sum(r.status != "ok" for r in results)}


def train_run(config: TrainingConfig, out: str | os.PathLike[str], *, resume: bool = False,
              restart: bool = False, progress: bool = False) -> dict[str, Any]:
    """Train, validate and select one run; returns its ``result.json`` content.

    Parameters
    ----------
    config : TrainingConfig
    out : path
        The run's directory: ``config.json``, ``validation.jsonl`` (one line per validation:
        decisions, simulation steps, wall time, score, lost episodes), ``selected.zip`` with its
        ``.json`` and ``.actor.npz`` (the model of the best validation score), the last
        ``checkpoint.zip`` (and ``checkpoint.replay.pkl`` for SAC and TD3) with ``state.json``
        while it runs, and once finished ``result.json`` (the checkpoints are then deleted).
    resume : bool
        Continue the checkpoint in ``out``; without it a directory holding another run is
        refused. A finished run is returned as it is, whatever ``resume``. A checkpoint made
        by other code (:func:`training_code`) is refused: its decisions so far were trained
        by that code.
    restart : bool
        Discard an unfinished run of ``config`` in ``out`` and start it again.
    progress : bool
        A progress bar of the decisions, with its ETA.

    Raises
    ------
    TrainingInterrupted
        On SIGINT or SIGTERM, after the checkpoint is written.
    ValueError
        If ``out`` holds another configuration, a run without ``resume``, or a checkpoint of
        other code.
    evaluate.running.journal.OutputError
        If another process is training in ``out`` (it holds :data:`TRAINING_LOCK`).
    """
    out = Path(out)
    files = _files(out)
    if files["result"].is_file():
        return json.loads(files["result"].read_text())
    out.mkdir(parents=True, exist_ok=True)
    with held(out, TRAINING_LOCK):
        if files["result"].is_file():  # finished by the holder we waited for
            return json.loads(files["result"].read_text())
        if files["config"].is_file():
            if TrainingConfig.from_dict(json.loads(files["config"].read_text())) != config:
                raise ValueError(f"{out} holds a run of another configuration")
            if restart:
                _discard(out)
            elif not resume:
                raise ValueError(f"{out} holds an unfinished run: continue it with --resume, "
                                 f"or start it again with --restart")
        _write_json(files["config"], config.to_dict())
        return _train(config, out, files, progress)


def _discard(out: Path) -> None:
    """Remove what an unfinished run wrote (its checkpoint, log, models kept so far)."""
    for path in out.iterdir():
        if path.name != TRAINING_LOCK and path.is_file():
            path.unlink()


def _train(config: TrainingConfig, out: Path, files: Mapping[str, Path],
           progress: bool) -> dict[str, Any]:
    """:func:`train_run`'s work, in the directory it holds."""

    import stable_baselines3
    import torch

    from agents.learned.spec import DEFAULT_HYPERPARAMS
    from agents.learned.vec_env import make_training_env

    torch.set_num_threads(config.torch_threads)
    spec = training_model.agent_spec(config)
    env = make_training_env(spec, n_envs=config.n_envs,
                            scenario=scenario_sampler(config.conditions),
                            seed=training_env_seed(config.seed))
    algorithm = getattr(stable_baselines3, config.algo.upper())
    state: dict[str, Any] = {"elapsed": 0.0, "best": None, "code": training_code()}
    if files["checkpoint"].is_file():
        made_by = json.loads(files["state"].read_text()).get("code")
        if made_by != state["code"]:
            env.close()
            raise OtherCode(f"{out}: its checkpoint was made by other code (digest "
                             f"{str(made_by)[:12]}, now {state['code'][:12]}): the decisions "
                             f"so far were trained by that code; start it again with "
                             f"--restart")
        model = algorithm.load(files["checkpoint"], env=env, device="cpu")
        if files["buffer"].is_file():
            model.load_replay_buffer(files["buffer"])
        state = json.loads(files["state"].read_text())
        # Validations after the checkpoint are done again (an on-policy checkpoint stands at
        # its last full rollout): the log keeps what the resumed model has behind it.
        kept = [line for line in files["log"].read_text().splitlines()
                if json.loads(line)["decisions"] <= model.num_timesteps]
        files["log"].write_text("".join(line + "\n" for line in kept))
        scores = [json.loads(line)["score"] for line in kept]
        state["best"] = min(scores) if scores else None
    else:
        model = training_model.new_model(algorithm, config, env,
                                         DEFAULT_HYPERPARAMS[config.algo])
        files["log"].write_text("")
    episodes = validation_episodes(config.validation_count, config.conditions)
    steps_per_decision = spec.steps_per_decision(env.get_attr("scenario")[0].dt)
    started = time.perf_counter() - state["elapsed"]

    def checkpoint() -> None:
        """The model, its replay buffer and the state, each written whole, then renamed. An
        on-policy model is saved at its last full rollout: the decisions of a rollout cut
        short trained nothing, so a resumed run collects them again."""
        decisions = model.num_timesteps
        if hasattr(model, "rollout_buffer"):
            model.num_timesteps -= decisions % (model.n_steps * model.n_envs)
        model.save(out / "checkpoint.partial.zip")
        model.num_timesteps = decisions
        os.replace(out / "checkpoint.partial.zip", files["checkpoint"])
        if hasattr(model, "save_replay_buffer"):
            model.save_replay_buffer(out / "checkpoint.partial.pkl")
            os.replace(out / "checkpoint.partial.pkl", files["buffer"])
        state["elapsed"] = time.perf_counter() - started
        _write_json(files["state"], state)

    def validate() -> None:
        candidate = out / "candidate.zip"
        training = {"decisions": int(model.num_timesteps), "config": config.to_dict()}
        training_model.save_model(model, spec, candidate, training)
        scored = validation_score(LEARNED_CONTROLLER, {"model_path": str(candidate)}, episodes)
        line = {"decisions": int(model.num_timesteps),
                "simulation_steps": int(model.num_timesteps) * steps_per_decision,
                "wall_time_s": round(time.perf_counter() - started, 2), **scored}
        with files["log"].open("a") as log:
            log.write(json.dumps(line) + "\n")
        if state["best"] is None or scored["score"] < state["best"]:
            state["best"] = scored["score"]
            for suffix in (".zip", ".json", ".actor.npz"):
                shutil.copyfile(candidate.with_name("candidate" + suffix),
                                files["selected"].with_name("selected" + suffix))
        if line["decisions"] in config.milestones:
            kept = milestone_path(out, line["decisions"])
            for suffix in (".json", ".actor.npz"):
                shutil.copyfile(files["selected"].with_suffix(suffix), kept.with_suffix(suffix))
        checkpoint()

    callback = training_model.validation_callback(
        config, validate, progress, training_model.last_validated(files["log"]))
    remaining = config.timesteps - int(model.num_timesteps)
    try:
        with training_model.sigterm_as_interrupt():
            if remaining > 0:
                model.learn(total_timesteps=remaining, callback=callback,
                            reset_num_timesteps=not files["checkpoint"].is_file())
            # the end's validation, or one missed
            if training_model.last_validated(files["log"]) < model.num_timesteps:
                validate()
    except (KeyboardInterrupt, StudyInterrupted) as stop:  # the latter: during a validation
        checkpoint()
        if isinstance(stop, StudyInterrupted):
            number = stop.signal_number
        else:
            number = stop.args[0] if stop.args and isinstance(stop.args[0], int) else signal.SIGINT
        raise TrainingInterrupted(out, int(model.num_timesteps), int(number)) from None
    finally:
        env.close()
    log = [json.loads(line) for line in files["log"].read_text().splitlines()]
    best = min(log, key=lambda entry: entry["score"])
    result = {"config": config.to_dict(), "name": config.name, "spec": spec.to_dict(),
              "decisions": int(model.num_timesteps),
              "simulation_steps": int(model.num_timesteps) * steps_per_decision,
              "wall_time_s": round(time.perf_counter() - started, 1),
              "selected_decisions": best["decisions"], "validation_score": best["score"],
              "validation": log, "torch_threads": config.torch_threads,
              "code_digest": state["code"],
              "versions": {"python": platform.python_version(),
                           "stable_baselines3": stable_baselines3.__version__,
                           "torch": torch.__version__, "numpy": np.__version__},
              "arithmetic": arithmetic()}  # torch's CPU capability, numpy's and BLAS's kernels
    _write_json(files["result"], result)
    for done in ("checkpoint", "buffer", "state"):  # a finished run is never continued
        files[done].unlink(missing_ok=True)
    for suffix in (".zip", ".json", ".actor.npz"):
        out.joinpath("candidate" + suffix).unlink(missing_ok=True)
    return result
