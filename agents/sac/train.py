"""Training the SAC agent with stable-baselines3, and the ``puma-train-sac`` command.

Needs the ``rl`` extra (stable-baselines3 and torch); they are imported inside the functions,
so that ``puma-train-sac --help`` and the usage error naming the extra work without it.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import json
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping, Sequence

import gymnasium as gym
import numpy as np

from agents.sac.actor import actor_path, export_actor
from agents.sac.config import AgentSpec, get_config, resolve_spec
from agents.sac.plots import plot_learning_curve
from agents.sac.wrappers import ScenarioMix, make_agent_env

if TYPE_CHECKING:
    from stable_baselines3 import SAC

__all__ = ["base_returns", "main", "train", "write_validation_scenarios"]


def _progress_callback(total: int) -> Any:
    """A tqdm progress bar over agent decisions (SB3's own bar needs ``rich`` as well)."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    class TqdmCallback(BaseCallback):
        def _on_training_start(self) -> None:
            self.bar = tqdm(total=total, initial=self.model.num_timesteps, unit="step",
                            dynamic_ncols=True, mininterval=5.0)

        def _on_step(self) -> bool:
            self.bar.update(self.model.num_timesteps - self.bar.n)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    return TqdmCallback()


def _replay_buffer_of(checkpoint: Path) -> Path:
    """CheckpointCallback's replay-buffer file of ``<prefix>_<n>_steps.zip``."""
    prefix, n, _ = checkpoint.stem.rsplit("_", 2)
    return checkpoint.with_name(f"{prefix}_replay_buffer_{n}_steps.pkl")


def base_returns(spec: AgentSpec, names: Sequence[str], dt: float | None = None
                 ) -> dict[str, float]:
    """Episode return (env units) of the base controller alone (zero correction), per scenario."""
    returns = {}
    for name in names:
        env = make_agent_env(spec, {name: 1.0}, dt=dt)
        env.reset(seed=0)
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(np.zeros(3, dtype=np.float32))
            total += float(reward)
            done = terminated or truncated
        returns[name] = total
        env.close()
    return returns


def write_validation_scenarios(mix: ScenarioMix, count: int, seed: int,
                               directory: Path) -> list[str]:
    """Draw ``count`` scenarios from the training mixture, one per seed ``seed + i``, as JSON.

    They are the held-out validation set on which the shipped model is selected.
    """
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(count):
        path = directory / f"scenario_{i}.json"
        mix(np.random.default_rng(seed + i)).replace(name=f"validation-{i}").to_json(path)
        paths.append(str(path))
    return paths


def train(config: Mapping[str, Any], out: str | Path, *, timesteps: int | None = None,
          seed: int = 0, dt: float | None = None, resume: str | Path | None = None,
          eval_freq: int = 5_000, checkpoint_freq: int = 20_000, progress: bool = True,
          verbose: int = 0, command: str = "") -> SAC:
    """Train SAC on ``PumaFaulty-v0``; save the selected model as ``out/sac_puma.zip`` + ``.json``.

    Every ``eval_freq`` decisions the deterministic policy runs one episode on each validation
    scenario (drawn from the training mixture with fixed seeds) and on each scored scenario
    (paper and nominal by default). The shipped model ``sac_puma.zip`` is the one with the best
    mean validation return (SB3's ``best_model.zip``): SAC's deterministic policy can swing
    between evaluations, and the selection never looks at the scored scenarios.

    Parameters
    ----------
    config : mapping
        An entry of :data:`agents.sac.config.HYPERPARAMS` (``env``, ``validation``,
        ``eval_scenarios``, ``n_timesteps``, ``sac``).
    out : str or Path
        Run directory: ``sac_puma.zip``, ``sac_puma.actor.npz`` and ``sac_puma.json`` (the
        selected model, its exported actor and its metadata), ``final_model.zip`` and
        ``best_model.zip`` with their ``.actor.npz``, ``validation/`` (scenarios and
        ``evaluations.npz``), ``scored/<scenario>/evaluations.npz``, the Monitor log
        ``train.monitor.csv``, ``checkpoints/``, ``tb/`` (TensorBoard, when installed) and
        ``learning_curve.png``.
    timesteps : int or None
        Total agent decisions (including those of a resumed checkpoint); ``n_timesteps`` of the
        configuration when None.
    seed : int
        Seed of SAC, of the training env and of torch.
    dt : float or None
        Simulation step (s); the scenarios' (1 ms) when None.
    resume : str, Path or None
        A checkpoint zip of an earlier run with the same configuration; its replay buffer is
        loaded too when CheckpointCallback saved one beside it. The env's random stream and
        the best validation return so far start afresh.
    eval_freq, checkpoint_freq : int
        Decisions between evaluations and between checkpoints.
    progress : bool
        Show a tqdm progress bar.
    verbose : int
        SB3 verbosity.
    command : str
        The command line, recorded in the metadata.

    Returns
    -------
    stable_baselines3.SAC
        The model at the end of training (saved as ``final_model.zip``).
    """
    import stable_baselines3
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_config = config["env"]
    total = int(timesteps if timesteps is not None else config["n_timesteps"])
    randomized = env_config.get("randomized")
    mix = ScenarioMix(env_config["scenarios"], randomized)
    probe = gym.make("PumaFaulty-v0", scenario=mix, dt=dt, max_episode_steps=-1)
    spec = resolve_spec(env_config, probe.unwrapped.scenario.torque_limit)
    sim_dt = probe.unwrapped.scenario.dt
    probe.close()
    validation = write_validation_scenarios(mix, config["validation"]["count"],
                                            config["validation"]["seed"], out / "validation")
    scored = list(config["eval_scenarios"])

    clip = env_config["reward_clip"]
    learner_reward = (env_config["reward_scale"], clip, clip / (1.0 - config["sac"]["gamma"]))
    train_env = DummyVecEnv([lambda: make_agent_env(
        spec, env_config["scenarios"], randomized=randomized, dt=dt,
        learner_reward=learner_reward, monitor_file=str(out / "train"))])
    train_env.seed(seed)

    def evaluation(names: list[str], log: Path, best: Path | None) -> EvalCallback:
        # One env per scenario, one deterministic episode each.
        envs = DummyVecEnv([(lambda name=name: make_agent_env(spec, {name: 1.0}, dt=dt))
                            for name in names])
        return EvalCallback(envs, n_eval_episodes=len(names), eval_freq=eval_freq,
                            deterministic=True, log_path=str(log),
                            best_model_save_path=None if best is None else str(best),
                            verbose=verbose)

    tensorboard = str(out / "tb") if importlib.util.find_spec("tensorboard") else None
    if resume is not None:
        resume = Path(resume)
        agent = SAC.load(resume, env=train_env, tensorboard_log=tensorboard, device="cpu")
        buffer = _replay_buffer_of(resume)
        if buffer.is_file():
            agent.load_replay_buffer(buffer)
    else:
        agent = SAC(env=train_env, seed=seed, tensorboard_log=tensorboard, device="cpu",
                    verbose=verbose, **copy.deepcopy(config["sac"]))  # SB3 edits its kwargs
    callbacks = [evaluation(validation, out / "validation", out),
                 CheckpointCallback(checkpoint_freq, str(out / "checkpoints"), name_prefix="sac",
                                    save_replay_buffer=True)]
    callbacks += [evaluation([name], out / "scored" / Path(name).stem, None) for name in scored]
    if progress:
        callbacks.append(_progress_callback(total))
    start = time.perf_counter()
    agent.learn(total_timesteps=max(total - agent.num_timesteps, 0),
                callback=CallbackList(callbacks), reset_num_timesteps=resume is None,
                tb_log_name="sac")
    wall = time.perf_counter() - start
    agent.save(out / "final_model.zip")
    export_actor(out / "final_model.zip", agent)
    selected = None
    chosen = out / "final_model.zip"
    if (out / "best_model.zip").is_file():
        results = np.load(out / "validation" / "evaluations.npz")
        selected = int(results["timesteps"][np.argmax(results["results"].mean(axis=1))])
        chosen = out / "best_model.zip"
        export_actor(chosen)
    shutil.copyfile(chosen, out / "sac_puma.zip")
    shutil.copyfile(actor_path(chosen), actor_path(out / "sac_puma.zip"))
    base = base_returns(spec, [*scored, *validation], dt) if spec.base else None
    metadata = {
        "spec": spec.to_dict(),
        "sim_dt": sim_dt,
        "config": dict(config),
        "timesteps": int(agent.num_timesteps),
        "selected_timesteps": selected,
        "simulation_steps": int(agent.num_timesteps) * spec.steps_per_decision(sim_dt),
        "seed": seed,
        "resumed_from": None if resume is None else str(resume),
        "wall_time_s": round(wall, 1),
        "eval_scenarios": scored,
        "base_returns": None if base is None else {
            **{name: base[name] for name in scored},
            "validation": float(np.mean([base[name] for name in validation]))},
        "command": command,
        "versions": {"python": platform.python_version(),
                     "stable_baselines3": stable_baselines3.__version__,
                     "torch": torch.__version__, "gymnasium": gym.__version__,
                     "numpy": np.__version__},
    }
    (out / "sac_puma.json").write_text(json.dumps(metadata, indent=2) + "\n")
    plot_learning_curve(out, out / "learning_curve.png")
    train_env.close()
    for callback in callbacks:
        if isinstance(callback, EvalCallback):
            callback.eval_env.close()
    return agent


def _parse_weights(text: str) -> dict[str, float]:
    """``"randomized=0.8,nominal=0.2"`` -> weights (a bare name has weight 1)."""
    weights = {}
    for item in text.split(","):
        name, _, weight = item.partition("=")
        weights[name.strip()] = float(weight) if weight else 1.0
    return weights


def _require_rl_extra(parser: argparse.ArgumentParser) -> None:
    """Exit with a usage error naming the ``rl`` extra if stable-baselines3 or torch is missing."""
    missing = [name for name in ("stable_baselines3", "torch")
               if importlib.util.find_spec(name) is None]
    if missing:
        parser.error(f"training and --export-actor need {' and '.join(missing)}, from the rl "
                     "extra: pip install 'puma-faulty[rl]' (in a checkout: pip install -e "
                     "'.[rl]'); for the CPU-only torch, first: pip install torch --index-url "
                     "https://download.pytorch.org/whl/cpu")


def main(argv: Sequence[str] | None = None) -> None:
    """Command line ``puma-train-sac``; ``puma-train-sac --help`` lists the options."""
    parser = argparse.ArgumentParser(
        prog="puma-train-sac", description="Train the SAC baseline on PumaFaulty-v0.")
    parser.add_argument("--config", default="residual",
                        help="entry of agents.sac.config.HYPERPARAMS (default: residual)")
    parser.add_argument("--timesteps", type=int, default=None,
                        help="total agent decisions (default: the configuration's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/sac", help="run directory (default: runs/sac)")
    parser.add_argument("--control-dt", type=float, default=None,
                        help="decision period in s, a multiple of the 1 ms step")
    parser.add_argument("--scenarios", type=_parse_weights, default=None,
                        help='training mixture, e.g. "randomized=0.8,nominal=0.2"')
    parser.add_argument("--resume", default=None, help="checkpoint zip to continue from")
    parser.add_argument("--eval-freq", type=int, default=5_000)
    parser.add_argument("--checkpoint-freq", type=int, default=20_000)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--verbose", type=int, default=0)
    parser.add_argument("--export-actor", nargs="+", metavar="MODEL_ZIP", default=None,
                        help="do not train: write the actor of each saved model to "
                             "MODEL.actor.npz beside it (for inference without torch)")
    args = parser.parse_args(argv)
    _require_rl_extra(parser)
    if args.export_actor:
        for model_path in args.export_actor:
            print(f"wrote {export_actor(model_path)}")
        return
    config = get_config(args.config)
    config["name"] = args.config
    if args.control_dt is not None:
        config["env"]["control_dt"] = args.control_dt
    if args.scenarios is not None:
        config["env"]["scenarios"] = args.scenarios
    command = " ".join(["puma-train-sac", *(sys.argv[1:] if argv is None else argv)])
    train(config, args.out, timesteps=args.timesteps, seed=args.seed, resume=args.resume,
          eval_freq=args.eval_freq, checkpoint_freq=args.checkpoint_freq,
          progress=not args.no_progress, verbose=args.verbose, command=command)
    print(f"saved {Path(args.out) / 'sac_puma.zip'}")


if __name__ == "__main__":
    main()
