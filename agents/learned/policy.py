"""A trained model as a policy of :mod:`agents.policies` (:class:`LearnedPolicy`), registered
as ``"sac"`` for the shipped model, and under their own names for the models that ask for it
(:func:`register_model`, :func:`register_models`).

:class:`LearnedPolicy` replays on raw env observations what the agent saw in training: the
chain of :class:`agents.learned.chain.AgentChain`, the very code of the training env. Only
numpy is needed when the model's actor was exported (:mod:`agents.learned.actor`); ``import
agents`` loads this module and never stable-baselines3.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from agents.learned.actor import actor_path, load_actor
from agents.learned.chain import AgentChain
from agents.learned.spec import AgentSpec, read_metadata
from agents.policies import BatchedPolicy
from agents.registry import register
from puma_env.episodes.scenario import PlantLimits
from puma_env.plant.arm import ArmModel
from puma_env.typing import BoolArray, FloatArray

__all__ = ["DEFAULT_MODEL_PATH", "MODELS_DIR", "LearnedPolicy", "register_model",
           "register_models"]

#: Where the shipped models live (package data): ``<stem>.zip``, its exported actor
#: ``<stem>.actor.npz`` (:func:`agents.learned.actor.actor_path`) and its metadata
#: ``<stem>.json`` (:func:`agents.learned.spec.metadata_path`).
MODELS_DIR = Path(__file__).resolve().parent.parent / "models"
#: The shipped SAC model, the policy ``"sac"``.
DEFAULT_MODEL_PATH = MODELS_DIR / "sac_puma.zip"


@register("sac")
class LearnedPolicy(BatchedPolicy):
    """A trained model as a policy: raw observations in, torques (N m) out, deterministic.

    Each arm decides every ``k = control_dt / dt`` steps on its features, holds its correction
    in between and adds the base controller's torque at every step, exactly as in training
    (:class:`agents.learned.chain.AgentChain`); everything comes from the spec in the model's
    metadata (:class:`agents.learned.spec.AgentSpec`). ``reset()`` or ``reset_arms()`` clear the
    hold, the features' memory and the base's states.

    Parameters
    ----------
    limits : PlantLimits or None
        The plant's period (``control_dt`` must be a multiple of it) and torque limit (the
        base's design and, for a spec without ``action_limit``, the action bound); the env's
        defaults when None.
    model : ArmModel or None
        Nominal model of the base controller.
    model_path : str, Path or None
        The model's zip (its metadata ``<stem>.json`` beside it, and its exported actor
        ``<stem>.actor.npz`` if there is one); :attr:`default_model_path` when None.
    device : str
        Torch device (torch backend only).
    backend : str
        Where the actor runs (:func:`agents.learned.actor.load_actor`): ``"auto"`` (default)
        the numpy export when present and made from this zip, else the zip through
        stable-baselines3 and torch; ``"numpy"`` or ``"torch"`` to insist on one.

    Examples
    --------
    >>> import numpy as np, agents
    >>> sac = agents.registry.make("sac")  # the shipped model, its actor exported to numpy
    >>> sac.backend, sac.act(np.zeros(15)).shape
    ('numpy', (3,))
    """

    name = "sac"
    label = "SAC"
    color = "tab:gray"
    group = "learned"
    #: The model of this registered name, used when no ``model_path`` is given.
    default_model_path: ClassVar[Path] = DEFAULT_MODEL_PATH

    def __init__(self, limits: PlantLimits | None = None, model: ArmModel | None = None,
                 model_path: str | Path | None = None, device: str = "cpu",
                 backend: str = "auto") -> None:
        self.model_path = Path(model_path) if model_path is not None else self.default_model_path
        if not self.model_path.is_file() and not actor_path(self.model_path).is_file():
            raise FileNotFoundError(f"no learned model {self.model_path} (nor its exported "
                                    f"actor {actor_path(self.model_path).name})")
        self.metadata = read_metadata(self.model_path)
        self.spec = AgentSpec.from_dict(self.metadata["spec"])
        self.limits = limits if limits is not None else PlantLimits()
        self.dt = self.limits.dt
        # SB3's model or a NumpyActor: either way predict(features, deterministic=True)
        self.backend, self.agent = load_actor(self.model_path, backend, device,
                                              algo=self.spec.algo)
        # the base's gains as trained (a shipped set such as "tuned" may be retuned since)
        self.chain = AgentChain(self.spec, self.limits, model,
                                base_gains=self.metadata.get("base_gains_values"))
        self.k = self.chain.k
        inputs = (self.agent.input_size if self.backend == "numpy"
                  else self.agent.observation_space.shape[0])
        if inputs != self.chain.features.size:
            raise ValueError(f"{self.model_path}: the actor takes {inputs} features, its "
                             f"spec gives {self.chain.features.size}")
        self.reset()

    @classmethod
    def describe(cls, gains: str, model_path: str | Path | None = None,
                 **_: Any) -> tuple[str, str]:
        """A row's label and gains caption (:func:`agents.registry.describe`): the model's
        algorithm and base law (the registered label when it is the registered model), and
        its base's gains as trained; ``gains`` is not the model's (a learned policy has no
        gain sets)."""
        from agents.registry import presentation

        path = Path(model_path) if model_path is not None else cls.default_model_path
        spec = AgentSpec.from_dict(read_metadata(path)["spec"])
        base = presentation(spec.base).label if spec.base else None
        if path.resolve() == Path(cls.default_model_path).resolve():
            label = cls.label
        else:
            label = spec.algo.upper() + (f"+{base}" if base else " (direct)")
        if base is None:
            return label, "no base (direct torque)"
        return label, f"base {base} {spec.base_gains or 'default'}, as trained"

    def _allocate(self, num_arms: int) -> None:
        self._count = np.zeros(num_arms, dtype=np.int64)
        self.chain.reset(num_arms)

    def _restart(self, mask: BoolArray) -> None:
        self._count[mask] = 0
        self.chain.restart(mask)

    def _act(self, obs: FloatArray) -> FloatArray:
        """Torques (N m), shape (N, 3): a new decision on the arms whose hold of ``k`` steps
        is over, the held correction on the others, plus the base's torque."""
        deciding = np.flatnonzero(self._count % self.k == 0)
        if deciding.size:
            action, _ = self.agent.predict(self.chain.observe(obs, deciding),
                                           deterministic=True)
            self.chain.decide(action, deciding)
        self._count += 1
        return self.chain.torque(obs)

    def config(self) -> dict[str, Any]:
        """Name, the plant's limits, model file, backend and agent spec, for the evaluation
        record."""
        return {"name": self.name, **self.limits.to_dict(), "model_path": str(self.model_path),
                "backend": self.backend, "spec": self.spec.to_dict()}


def register_model(name: str, model_path: str | Path, label: str | None = None,
                   color: str | None = None) -> type[LearnedPolicy]:
    """Register a trained model as the policy ``name``: ``agents.registry.make(name)`` then
    builds a :class:`LearnedPolicy` of it (another ``model_path=`` still overrides it).

    Parameters
    ----------
    name : str
        The registered name (a ValueError if taken).
    model_path : str or Path
        The model's zip; it need not exist yet (it is read when the policy is built).
    label, color : str or None
        Its display name (``name`` when None) and Matplotlib colour in tables and figures.

    Returns
    -------
    type
        The registered subclass of :class:`LearnedPolicy`.
    """
    attributes = {"name": name, "label": label or name, "color": color,
                  "default_model_path": Path(model_path), "__module__": __name__,
                  "__doc__": f"The learned model {Path(model_path).name} as the policy "
                             f"{name!r} (see LearnedPolicy)."}
    identifier = re.sub(r"\W", "_", name)
    policy = type(f"LearnedPolicy_{identifier}", (LearnedPolicy,), attributes)
    return register(name)(policy)


def register_models(directory: str | Path = MODELS_DIR) -> list[str]:
    """Register every model of ``directory`` whose metadata asks for it, in file-name order.

    A model ``<stem>.zip`` asks by a ``"register_as"`` entry in its metadata ``<stem>.json``:
    ``{"name": ..., "label": ..., "color": ...}`` (label and colour optional), the arguments
    of :func:`register_model`. ``agents.learned`` calls this on :data:`MODELS_DIR` at import.

    Returns
    -------
    list of str
        The names registered.
    """
    names = []
    for path in sorted(Path(directory).glob("*.json")):
        entry = json.loads(path.read_text()).get("register_as")
        if entry is None:
            continue
        if not isinstance(entry, dict) or not isinstance(entry.get("name"), str) \
                or set(entry) - {"name", "label", "color"}:
            raise ValueError(f"{path}: register_as must be {{\"name\": str, \"label\": str, "
                             f"\"color\": str}} (label and color optional), got {entry!r}")
        register_model(entry["name"], path.with_suffix(".zip"), entry.get("label"),
                       entry.get("color"))
        names.append(entry["name"])
    return names
