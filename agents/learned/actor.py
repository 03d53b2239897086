"""The deterministic actor of a trained SAC, TD3 or PPO model in plain numpy: exported once
from the stable-baselines3 zip (:func:`export_actor`), evaluated without torch
(:class:`NumpyActor`), and chosen between the two at load time (:func:`load_actor`).

stable-baselines3 and torch are imported only by :func:`export_actor`, :func:`algorithm_class`
and the torch backend of :func:`load_actor`.
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import threads_for
from agents.learned.spec import ALGORITHMS, AgentSpec
from puma_env.plant.jit import NUMBA_AVAILABLE, jit_kernel, run_in_blocks
from puma_env.typing import FloatArray

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["ACTOR_FORMAT", "BACKENDS", "NumpyActor", "actor_path", "algorithm_class",
           "export_actor", "load_actor"]

#: Version of the ``.actor.npz`` layout written by :func:`export_actor`: 2 adds ``squash``
#: (False for PPO's clipped Gaussian mean); format 1 (SAC only, squashed) is still read.
ACTOR_FORMAT = 2
_READABLE_FORMATS = (1, 2)

#: Activations of SB3's MLPs that :class:`NumpyActor` evaluates: torch class name -> the
#: code of :func:`dense_rows` (IDENTITY is for none, TANH also squashes the action).
IDENTITY, RELU, TANH = 0, 1, 2
_ACTIVATIONS: dict[str, int] = {"ReLU": RELU, "Tanh": TANH}


def actor_path(model_path: str | Path) -> Path:
    """The exported actor beside a model zip: ``sac_puma.zip`` -> ``sac_puma.actor.npz``."""
    return Path(model_path).with_suffix(".actor.npz")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def algorithm_class(algo: str) -> type[BaseAlgorithm]:
    """stable-baselines3's class of ``algo`` (one of :data:`agents.learned.spec.ALGORITHMS`)."""
    if algo not in ALGORITHMS:
        raise ValueError(f"algo must be one of {ALGORITHMS}, got {algo!r}")
    import stable_baselines3

    return getattr(stable_baselines3, algo.upper())


def _linears(modules: list[Any], activation_fn: type, where: str) -> list[Any]:
    """The Linear layers of ``[Linear, activation, Linear, activation, ...]`` (SB3's
    ``create_mlp`` without extra modules)."""
    import torch

    if len(modules) % 2 or not all(
            isinstance(linear, torch.nn.Linear) and type(act) is activation_fn
            for linear, act in zip(modules[::2], modules[1::2])):
        raise ValueError(f"export_actor: {where} must alternate Linear and "
                         f"{activation_fn.__name__} layers, got {modules}")
    return modules[::2]


def _actor_layers(agent: BaseAlgorithm) -> tuple[list[Any], Any, str, bool]:
    """The deterministic actor of an SB3 model: its hidden Linear layers, its output Linear
    layer, the hidden activation's name, and whether the output is squashed by tanh (SAC,
    TD3) rather than clipped (PPO's Gaussian mean)."""
    import torch
    from stable_baselines3.common.distributions import (DiagGaussianDistribution,
                                                        StateDependentNoiseDistribution)
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor
    from stable_baselines3.sac.policies import SACPolicy
    from stable_baselines3.td3.policies import TD3Policy

    policy = agent.policy
    if isinstance(policy, SACPolicy):  # tanh(mu(latent_pi(x)))
        actor = policy.actor
        if actor.use_sde:
            raise ValueError("export_actor: gSDE actors (use_sde=True) are not supported")
        extractor, activation_fn = actor.features_extractor, actor.activation_fn
        hidden = _linears(list(actor.latent_pi), activation_fn, "the actor's latent_pi")
        output, squash = actor.mu, True
    elif isinstance(policy, TD3Policy):  # mu = [Linear, act, ..., Linear, Tanh]
        actor = policy.actor
        extractor, activation_fn = actor.features_extractor, actor.activation_fn
        modules = list(actor.mu)
        if len(modules) < 2 or not isinstance(modules[-1], torch.nn.Tanh):
            raise ValueError(f"export_actor: the TD3 actor must end in Linear and Tanh, got "
                             f"{actor.mu}")
        hidden = _linears(modules[:-2], activation_fn, "the actor's mu")
        output, squash = modules[-2], True
    elif isinstance(policy, ActorCriticPolicy):  # the mean of action_net(policy_net(x))
        # gSDE (use_sde=True) explores with state-dependent noise; its mode is the same mean
        # unless it squashes (squash_output=True, a tanh bijector), which is not supported.
        dist = policy.action_dist
        gaussian = type(dist) is DiagGaussianDistribution or (
            type(dist) is StateDependentNoiseDistribution and dist.bijector is None)
        if not gaussian:
            raise ValueError(f"export_actor: only PPO's diagonal Gaussian policy (with or "
                             f"without unsquashed gSDE) is supported, got {type(dist).__name__}"
                             f"{' with squash_output' if hasattr(dist, 'bijector') else ''}")
        extractor, activation_fn = policy.pi_features_extractor, policy.activation_fn
        hidden = _linears(list(policy.mlp_extractor.policy_net), activation_fn,
                          "the policy's mlp_extractor.policy_net")
        output, squash = policy.action_net, False
    else:
        raise ValueError(f"export_actor: {type(policy).__name__} is not a policy of "
                         f"{', '.join(a.upper() for a in ALGORITHMS)}")
    if not isinstance(extractor, FlattenExtractor):
        raise ValueError(f"export_actor: only the flatten features extractor is supported, "
                         f"got {type(extractor).__name__}")
    activation = activation_fn.__name__
    if activation not in _ACTIVATIONS:
        raise ValueError(f"export_actor: activation {activation} not supported; "
                         f"supported: {sorted(_ACTIVATIONS)}")
    return hidden, output, activation, squash


def export_actor(model_path: str | Path, agent: BaseAlgorithm | None = None) -> Path:
    """Write the deterministic actor of a saved SAC, TD3 or PPO model as numpy arrays beside
    its zip.

    The file :func:`actor_path` holds, in float32, the weights and biases of the actor's
    hidden Linear layers (``hidden_{i}_weight``, ``hidden_{i}_bias``) and of its output layer
    (``mu_weight``, ``mu_bias``), the hidden activation's name, ``squash``, the bounds of the
    model's action space and the SHA-256 of the zip, so that a stale export is told. The
    deterministic action is, as SB3's ``predict(deterministic=True)``: SAC
    ``tanh(mu(latent_pi(x)))`` and TD3 the actor's tanh output (``squash``), unscaled to the
    action space; PPO the Gaussian mean, clipped to the action space. Log-stds and critics are
    not written.

    Parameters
    ----------
    model_path : str or Path
        The model's zip, as saved by SB3's ``save``.
    agent : stable_baselines3 model or None
        The model itself if already in memory (it must be the one saved at ``model_path``);
        loaded from the zip when None, with the algorithm of the spec in its metadata
        (:meth:`AgentSpec.from_model`; needs stable-baselines3 and torch).

    Returns
    -------
    Path
        The written ``.actor.npz``.
    """
    model_path = Path(model_path)
    if agent is None:
        agent = algorithm_class(AgentSpec.from_model(model_path).algo).load(model_path,
                                                                          device="cpu")
    import stable_baselines3
    import torch

    hidden, output, activation, squash = _actor_layers(agent)

    def array(tensor: Any) -> NDArray[np.float32]:
        return tensor.detach().cpu().numpy().astype(np.float32)

    arrays: dict[str, Any] = {}
    for i, linear in enumerate(hidden):
        arrays[f"hidden_{i}_weight"] = array(linear.weight)
        arrays[f"hidden_{i}_bias"] = array(linear.bias)
    arrays.update(
        format=np.array(ACTOR_FORMAT), activation=np.array(activation),
        squash=np.array(squash), policy=np.array(type(agent.policy).__name__),
        mu_weight=array(output.weight), mu_bias=array(output.bias),
        action_low=np.asarray(agent.action_space.low, dtype=np.float32),
        action_high=np.asarray(agent.action_space.high, dtype=np.float32),
        source_sha256=np.array(_sha256(model_path)),
        exported_with=np.array(f"stable_baselines3 {stable_baselines3.__version__}, "
                               f"torch {torch.__version__}"))
    path = actor_path(model_path)
    with path.open("wb") as file:  # np.savez_compressed would add ".npz" to a str path
        np.savez_compressed(file, **arrays)
    return path


def _float64(weights: NDArray[np.float32]) -> FloatArray:
    """float32 weights, exactly, as a contiguous float64 array."""
    return np.ascontiguousarray(weights, dtype=np.float64)


@jit_kernel
def dense_rows(start, stop, x, weight_t, bias, activation, out):
    """``out[i] = activation(x[i] @ weight_t + bias)`` for the rows ``start <= i < stop``,
    each output's products summed over the inputs in order."""
    for i in range(start, stop):
        for o in range(weight_t.shape[1]):
            out[i, o] = bias[o]
        for k in range(weight_t.shape[0]):
            xk = x[i, k]
            for o in range(weight_t.shape[1]):
                out[i, o] += xk * weight_t[k, o]
        if activation == RELU:
            for o in range(weight_t.shape[1]):
                out[i, o] = max(out[i, o], 0.0)
        elif activation == TANH:
            for o in range(weight_t.shape[1]):
                out[i, o] = np.tanh(out[i, o])


def _activate(x: FloatArray, code: int) -> FloatArray:
    """The activation of :func:`dense_rows` on a numpy array (the path without numba)."""
    if code == RELU:
        return np.maximum(x, 0.0)
    return np.tanh(x) if code == TANH else x


class NumpyActor:
    """The deterministic actor of an ``.actor.npz`` (see :func:`export_actor`), in numpy.

    ``predict(features)`` is SB3's ``predict(features, deterministic=True)`` of the exported
    SAC, TD3 or PPO model: the MLP (float32 weights), then for SAC and TD3 ``tanh`` and SB3's
    ``unscale_action`` to the model's action space, for PPO a clip to it (float32 arithmetic,
    as SB3 does it). Only numpy (and numba, for speed) is needed. The layers are evaluated in
    float64 by :func:`dense_rows`, each row's sums in a fixed order, and the output rounded to
    float32 once, so an arm's action is the same alone and in a batch of 1000 (BLAS sums in an
    order that depends on the batch's shape). The actions agree with SB3's float32 forward to
    float32 rounding (~1e-7), not bit for bit.

    Parameters
    ----------
    path : str or Path
        The ``.actor.npz``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with np.load(self.path, allow_pickle=False) as data:
            if int(data["format"]) not in _READABLE_FORMATS:
                raise ValueError(f"{self.path}: actor format {int(data['format'])}, "
                                 f"expected one of {_READABLE_FORMATS}")
            self.activation = str(data["activation"])
            if self.activation not in _ACTIVATIONS:
                raise ValueError(f"{self.path}: unsupported activation {self.activation}")
            #: Whether the output is squashed by tanh and unscaled (SAC, TD3) or clipped (PPO).
            self.squash = bool(data["squash"]) if "squash" in data.files else True
            n = sum(1 for key in data.files if key.startswith("hidden_")
                    and key.endswith("_weight"))
            # (W.T, b): row-vector features times W.T, as torch's Linear computes x W^T + b
            self.hidden = [(_float64(data[f"hidden_{i}_weight"].T),
                            _float64(data[f"hidden_{i}_bias"])) for i in range(n)]
            self.mu = (_float64(data["mu_weight"].T), _float64(data["mu_bias"]))
            self.low, self.high = data["action_low"], data["action_high"]
            self.source_sha256 = str(data["source_sha256"])
        code = _ACTIVATIONS[self.activation]
        #: (W^T, b, activation code) per layer; on the last, tanh if squashed, else none.
        self.layers = [(w, b, code) for w, b in self.hidden] + [
            (*self.mu, TANH if self.squash else IDENTITY)]

    @property
    def input_size(self) -> int:
        """Number of features."""
        return (self.hidden[0][0] if self.hidden else self.mu[0]).shape[0]

    def forward(self, features: ArrayLike) -> NDArray[np.float32]:
        """The network's output, float32: the squashed action in [-1, 1] (SAC, TD3) or the
        Gaussian mean (PPO).

        One compiled pass per layer over the rows (:func:`dense_rows`), with the products of a
        row summed in a fixed order, so an action never depends on the batch around it; no
        BLAS, whose idle threads would spin against the simulator's. numpy without numba.
        """
        x = np.asarray(features, dtype=np.float64)
        batch = np.ascontiguousarray(x.reshape(-1, x.shape[-1]))
        for weight_t, bias, code in self.layers:
            if NUMBA_AVAILABLE:
                out = np.empty((batch.shape[0], weight_t.shape[1]))
                run_in_blocks(dense_rows, batch.shape[0], threads_for(batch.shape[0]), batch,
                              weight_t, bias, code, out, min_rows=64)
            else:
                out = _activate(batch @ weight_t + bias, code)
            batch = out
        return batch.reshape(x.shape[:-1] + (batch.shape[-1],)).astype(np.float32)

    def predict(self, observation: ArrayLike, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[NDArray[np.float32], Any]:
        """SB3's ``predict`` for one (n,) or a batch (m, n) of features; deterministic only."""
        if not deterministic:
            raise ValueError("NumpyActor has only the deterministic action")
        output = self.forward(observation)
        # stable_baselines3 BasePolicy.predict: unscale_action if squashed, else np.clip, in
        # the same float32 arithmetic
        if self.squash:
            return self.low + (0.5 * (output + 1.0) * (self.high - self.low)), state
        return np.clip(output, self.low, self.high), state


#: Where the actor runs (:func:`load_actor`, ``LearnedPolicy(backend=...)``).
BACKENDS = ("auto", "numpy", "torch")


def load_actor(model_path: str | Path, backend: str = "auto", device: str = "cpu",
               algo: str | None = None) -> tuple[str, Any]:
    """The actor of a model zip: ``(backend, object with SB3's predict)``.

    ``"numpy"``: the :class:`NumpyActor` of the ``.actor.npz`` beside the zip (no torch);
    ``"torch"``: the zip loaded by stable-baselines3 (the ``rl`` extra), with the class of
    ``algo`` (:func:`algorithm_class`; when None, the algorithm of the spec in the model's
    metadata); ``"auto"``: numpy if the export exists and was made from this zip (same
    SHA-256), otherwise torch, with a warning when the export is stale. A zip may be absent
    when its export is present.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    model_path = Path(model_path)
    exported = actor_path(model_path)
    if backend in ("auto", "numpy") and exported.is_file():
        actor = NumpyActor(exported)
        if not model_path.is_file() or _sha256(model_path) == actor.source_sha256:
            return "numpy", actor
        message = (f"{exported} was not exported from {model_path} (SHA-256 differs); "
                   f"re-export it with agents.learned.actor.export_actor")
        if backend == "numpy":
            raise ValueError(message)
        warnings.warn(message + "; loading the zip with torch instead", stacklevel=3)
    elif backend == "numpy":
        raise FileNotFoundError(f"no exported actor {exported} beside {model_path}; write "
                                f"it with agents.learned.actor.export_actor")
    if algo is None:
        algo = AgentSpec.from_model(model_path).algo
    return "torch", algorithm_class(algo).load(model_path, device=device)
