"""The deterministic actor of a trained SAC model in plain numpy: exported once from the
stable-baselines3 zip (:func:`export_actor`), evaluated without torch (:class:`NumpyActor`),
and chosen between the two at load time (:func:`load_actor`).

stable-baselines3 and torch are imported only by :func:`export_actor` and by the torch
backend of :func:`load_actor`.
"""

from __future__ import annotations

import hashlib
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.controller import threads_for
from puma_env.jit import NUMBA_AVAILABLE, jit_kernel, run_in_blocks
from puma_env.typing import FloatArray

if TYPE_CHECKING:
    from stable_baselines3 import SAC

__all__ = ["ACTOR_FORMAT", "BACKENDS", "NumpyActor", "actor_path", "export_actor",
           "load_actor"]

#: Version of the ``.actor.npz`` layout written by :func:`export_actor`.
ACTOR_FORMAT = 1

#: Activations of SB3's MLPs that :class:`NumpyActor` evaluates: torch class name -> the
#: code of :func:`dense_rows` (IDENTITY is for none, TANH also squashes the action).
IDENTITY, RELU, TANH = 0, 1, 2
_ACTIVATIONS: dict[str, int] = {"ReLU": RELU, "Tanh": TANH}


def actor_path(model_path: str | Path) -> Path:
    """The exported actor beside a model zip: ``sac_puma.zip`` -> ``sac_puma.actor.npz``."""
    return Path(model_path).with_suffix(".actor.npz")


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def export_actor(model_path: str | Path, agent: SAC | None = None) -> Path:
    """Write the deterministic actor of a saved SAC model as numpy arrays beside its zip.

    The file :func:`actor_path` holds, in float32, the weights and biases of the Linear layers
    of SB3's ``actor.latent_pi`` (``hidden_{i}_weight``, ``hidden_{i}_bias``) and of
    ``actor.mu``, the activation's name, the bounds of the model's action space (for SB3's
    ``unscale_action``) and the SHA-256 of the zip, so that :class:`SACPolicy` can tell a stale
    export. The deterministic action is ``tanh(mu(latent_pi(features)))``; ``log_std`` and the
    critics are not needed and not written.

    Parameters
    ----------
    model_path : str or Path
        The model's zip, as saved by ``SAC.save``.
    agent : stable_baselines3.SAC or None
        The model itself if already in memory (it must be the one saved at ``model_path``);
        loaded from the zip when None (needs stable-baselines3 and torch).

    Returns
    -------
    Path
        The written ``.actor.npz``.
    """
    model_path = Path(model_path)
    if agent is None:
        from stable_baselines3 import SAC

        agent = SAC.load(model_path, device="cpu")
    import stable_baselines3
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    actor = agent.policy.actor
    if actor.use_sde:
        raise ValueError("export_actor: gSDE actors (use_sde=True) are not supported")
    if not isinstance(actor.features_extractor, FlattenExtractor):
        raise ValueError(f"export_actor: only the flatten features extractor is supported, "
                         f"got {type(actor.features_extractor).__name__}")
    activation = actor.activation_fn.__name__
    if activation not in _ACTIVATIONS:
        raise ValueError(f"export_actor: activation {activation} not supported; "
                         f"supported: {sorted(_ACTIVATIONS)}")
    modules = list(actor.latent_pi)
    # create_mlp without extra modules: Linear, activation, Linear, activation, ...
    if len(modules) % 2 or not all(
            isinstance(linear, torch.nn.Linear) and type(act) is actor.activation_fn
            for linear, act in zip(modules[::2], modules[1::2])):
        raise ValueError(f"export_actor: latent_pi must alternate Linear and {activation} "
                         f"layers, got {actor.latent_pi}")

    def array(tensor: Any) -> NDArray[np.float32]:
        return tensor.detach().cpu().numpy().astype(np.float32)

    arrays: dict[str, Any] = {}
    for i, linear in enumerate(modules[::2]):
        arrays[f"hidden_{i}_weight"] = array(linear.weight)
        arrays[f"hidden_{i}_bias"] = array(linear.bias)
    arrays.update(
        format=np.array(ACTOR_FORMAT), activation=np.array(activation),
        mu_weight=array(actor.mu.weight), mu_bias=array(actor.mu.bias),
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
    """The deterministic SAC actor of an ``.actor.npz`` (see :func:`export_actor`), in numpy.

    ``predict(features)`` is SB3's ``SAC.predict(features, deterministic=True)``: the MLP
    (float32 weights), ``tanh``, then SB3's ``unscale_action`` to the model's action space
    (float32 arithmetic, as SB3 does it). Only numpy (and numba, for speed) is needed. The
    layers are evaluated in float64 by :func:`dense_rows`, each row's sums in a fixed order,
    and the squashed action rounded to float32 once, so an arm's action is the same alone
    and in a batch of 1000 (BLAS sums in an order that depends on the batch's shape). The
    actions agree with SB3's float32 forward to float32 rounding (~1e-7), not bit for bit.

    Parameters
    ----------
    path : str or Path
        The ``.actor.npz``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        with np.load(self.path, allow_pickle=False) as data:
            if int(data["format"]) != ACTOR_FORMAT:
                raise ValueError(f"{self.path}: actor format {int(data['format'])}, "
                                 f"expected {ACTOR_FORMAT}")
            self.activation = str(data["activation"])
            if self.activation not in _ACTIVATIONS:
                raise ValueError(f"{self.path}: unsupported activation {self.activation}")
            n = sum(1 for key in data.files if key.endswith("_weight")) - 1
            # (W.T, b): row-vector features times W.T, as torch's Linear computes x W^T + b
            self.hidden = [(_float64(data[f"hidden_{i}_weight"].T),
                            _float64(data[f"hidden_{i}_bias"])) for i in range(n)]
            self.mu = (_float64(data["mu_weight"].T), _float64(data["mu_bias"]))
            self.low, self.high = data["action_low"], data["action_high"]
            self.source_sha256 = str(data["source_sha256"])
        code = _ACTIVATIONS[self.activation]
        #: (W^T, b, activation code) per layer, the squashing tanh on the last.
        self.layers = [(w, b, code) for w, b in self.hidden] + [(*self.mu, TANH)]

    @property
    def input_size(self) -> int:
        """Number of features."""
        return (self.hidden[0][0] if self.hidden else self.mu[0]).shape[0]

    def forward(self, features: ArrayLike) -> NDArray[np.float32]:
        """Squashed deterministic action in [-1, 1], ``tanh(mu(latent_pi(x)))``, float32.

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
        squashed = self.forward(observation)
        # stable_baselines3 BasePolicy.unscale_action, in the same float32 arithmetic
        return self.low + (0.5 * (squashed + 1.0) * (self.high - self.low)), state


#: Where the actor runs (:func:`load_actor`, ``SACPolicy(backend=...)``).
BACKENDS = ("auto", "numpy", "torch")


def load_actor(model_path: str | Path, backend: str = "auto", device: str = "cpu"
               ) -> tuple[str, Any]:
    """The actor of a model zip: ``(backend, object with SB3's predict)``.

    ``"numpy"``: the :class:`NumpyActor` of the ``.actor.npz`` beside the zip (no torch);
    ``"torch"``: ``SAC.load`` of the zip (needs the ``rl`` extra); ``"auto"``: numpy if the
    export exists and was made from this zip (same SHA-256), otherwise torch, with a warning
    when the export is stale. A zip may be absent when its export is present.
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
    from stable_baselines3 import SAC

    return "torch", SAC.load(model_path, device=device)
