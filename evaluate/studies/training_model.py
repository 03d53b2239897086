"""The stable-baselines3 side of a training run (:func:`evaluate.studies.training.train_run`):
its agent spec, a new model, the callback that validates at its intervals and milestones, a
model saved with its metadata and numpy actor, and SIGTERM taken as an interrupt.

stable-baselines3 and torch are imported inside the functions that need them.
"""

from __future__ import annotations

import contextlib
import copy
import json
import signal
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from puma_env.episodes.scenario import PlantLimits

if TYPE_CHECKING:
    from evaluate.studies.training import TrainingConfig

__all__ = ["agent_spec", "last_validated", "new_model", "next_validation", "save_model",
           "sigterm_as_interrupt", "validation_callback"]


def agent_spec(config: TrainingConfig) -> Any:
    """How a run's agent meets the env (:class:`agents.learned.spec.AgentSpec`): its algorithm,
    base and base gains, decision period and history; the action bound is the spec's default
    fraction of the plant's torque limit."""
    from agents.learned.spec import AgentSpec

    return AgentSpec(algo=config.algo, base=config.base, base_gains=config.base_gains,
                     control_dt=config.control_dt, action_limit=None, history=config.history)


def save_model(model: Any, spec: Any, path: Path, training: Mapping[str, Any]) -> None:
    """``path`` (the SB3 zip), its metadata ``.json`` and its numpy actor ``.actor.npz``. The
    metadata records the base's gains by value too: a gain set re-tuned later does not
    silently change what the model was trained on."""
    from agents.learned.actor import export_actor
    from agents.learned.spec import write_metadata

    model.save(path)
    base = spec.make_base(PlantLimits())
    write_metadata(path, spec, training=dict(training),
                   base_gains_values=None if base is None else base.gains.to_dict())
    export_actor(path, model)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt in the main thread, so a run checkpoints on it too."""
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(signum)

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread (a Dask worker's task): nothing to install
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def new_model(algorithm: Any, config: TrainingConfig, env: Any,
               defaults: Mapping[str, Any]) -> Any:
    """A fresh SB3 model of ``config``. Off-policy algorithms take one gradient step per
    decision (``gradient_steps = n_envs`` unless ``hyperparams`` says otherwise), so the
    ratio of updates to data does not fall as arms are added; TD3 explores with Gaussian
    action noise of :data:`agents.learned.spec.TD3_ACTION_NOISE_STD`. A ``policy_kwargs``
    ``activation_fn`` given by name (``"ReLU"``, as JSON holds it) is torch.nn's class."""
    from agents.learned.spec import TD3_ACTION_NOISE_STD

    kwargs = copy.deepcopy({**defaults, **config.hyperparams})  # SB3 edits its kwargs
    if config.algo in ("sac", "td3") and "gradient_steps" not in config.hyperparams:
        kwargs["gradient_steps"] = config.n_envs * int(kwargs.get("train_freq", 1))
    if config.algo == "td3":
        from stable_baselines3.common.noise import NormalActionNoise

        sigma = float(config.hyperparams.get("action_noise", TD3_ACTION_NOISE_STD))
        kwargs.pop("action_noise", None)
        kwargs["action_noise"] = NormalActionNoise(np.zeros(3), np.full(3, sigma))
    policy_kwargs = kwargs.get("policy_kwargs", {})
    if isinstance(policy_kwargs.get("activation_fn"), str):  # JSON names torch's class
        import torch

        policy_kwargs["activation_fn"] = getattr(torch.nn, policy_kwargs["activation_fn"])
    policy = kwargs.pop("policy", "MlpPolicy")
    return algorithm(policy, env, seed=config.seed, device="cpu", verbose=0, **kwargs)


def last_validated(log: Path) -> int:
    """The decisions of the last validation in the log (0 if none)."""
    lines = log.read_text().splitlines()
    return json.loads(lines[-1])["decisions"] if lines else 0


def next_validation(config: TrainingConfig, decisions: int) -> int:
    """The first validation after ``decisions``: the next multiple of ``validation_every``
    or the next milestone, whichever comes first."""
    every = config.validation_every
    return min([(decisions // every + 1) * every,
                *(m for m in config.milestones if m > decisions)])


def validation_callback(config: TrainingConfig, validate: Any, progress: bool,
                        validated: int) -> Any:
    """SB3 callback: ``validate()`` every ``validation_every`` decisions and at each
    milestone, and a tqdm bar of the decisions when ``progress``. ``validated`` is the last
    validation in the log: a resumed run whose checkpoint stands past a validation it missed
    (interrupted during it) does that one first."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Validation(BaseCallback):
        def _on_training_start(self) -> None:
            if next_validation(config, validated) <= self.num_timesteps:
                validate()
            self.next = next_validation(config, self.num_timesteps)
            self.bar = None
            if progress:
                from tqdm import tqdm

                # the agent's env steps (SB3's timesteps); the rate averaged over the whole
                # run, validations included (smoothing 0), so that the ETA is the true one
                self.bar = tqdm(total=config.timesteps, initial=self.num_timesteps,
                                unit="env step", smoothing=0.0,
                                desc=f"{config.name} seed {config.seed}")

        def _on_step(self) -> bool:
            if self.bar is not None:
                self.bar.update(self.num_timesteps - self.bar.n)
            if self.num_timesteps >= self.next:
                validate()
                self.next = next_validation(config, self.num_timesteps)
            return True

        def _on_training_end(self) -> None:
            if self.bar is not None:
                self.bar.close()

    return Validation()
