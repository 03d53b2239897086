"""A trained SAC model as a policy of :mod:`agents.policies`: ``agents.registry.make("sac")``.

:class:`SACPolicy` replays on raw env observations what the agent saw in training (see
:mod:`agents.learned`): the same features, the same action rescaling, the same base controller and
the same hold of ``k`` simulation steps per decision. Only numpy is needed when the model's
actor was exported (:mod:`agents.learned.actor`); ``import agents`` loads this module and never the
training code.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from agents.policies import BatchedPolicy, Policy
from agents.registry import register
from agents.learned.actor import actor_path, load_actor
from agents.learned.spec import AgentSpec, Features
from puma_env.dynamics import ArmModel
from puma_env.scenario import PlantLimits
from puma_env.typing import BoolArray, FloatArray

__all__ = ["DEFAULT_MODEL_PATH", "SACPolicy", "read_metadata", "total_torque"]

#: The shipped model; its metadata is the JSON file of the same name, its exported actor the
#: ``.actor.npz`` (:func:`agents.learned.actor.actor_path`).
DEFAULT_MODEL_PATH = Path(__file__).resolve().parent.parent / "models" / "sac_puma.zip"


def total_torque(base: Policy | None, obs: FloatArray, correction: ArrayLike) -> FloatArray:
    """Command of one simulation step: the base controller's torque plus the agent's (N m)."""
    correction = np.asarray(correction, dtype=np.float64)
    return correction if base is None else base.act(obs) + correction


def read_metadata(model_path: str | Path) -> dict[str, Any]:
    """The JSON metadata written beside a model (same name, ``.json``).

    Raises ``FileNotFoundError`` naming the model itself when neither it nor its exported
    actor exists, and the metadata file when only that is missing.
    """
    path = Path(model_path).with_suffix(".json")
    if not path.is_file():
        if not Path(model_path).is_file() and not actor_path(model_path).is_file():
            raise FileNotFoundError(f"no SAC model {model_path} (nor its exported actor "
                                    f"{actor_path(model_path).name})")
        raise FileNotFoundError(f"no metadata {path} beside the SAC model {model_path}")
    return json.loads(path.read_text())


@register("sac")
class SACPolicy(BatchedPolicy):
    """A trained SAC model as a policy: raw observations in, torques (N m) out, deterministic.

    Parameters
    ----------
    dt : float
        The env's simulation step (s); ``control_dt`` of the model must be a multiple of it.
    model : ArmModel or None
        Nominal model of the base controller.
    model_path : str, Path or None
        The model's zip (its JSON metadata beside it, and its exported actor
        ``<name>.actor.npz`` if there is one); the shipped model when None.
    device : str
        Torch device (torch backend only).
    backend : str
        Where the actor runs (:func:`load_actor`): ``"auto"`` (default) the numpy export when
        present and made from this zip, else the zip through stable-baselines3 and torch;
        ``"numpy"`` or ``"torch"`` to insist on one. Everything else (features, hold, base
        controller, rescaling) is the same code for both.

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

    def __init__(self, limits: PlantLimits | None = None, model: ArmModel | None = None,
                 model_path: str | Path | None = None, device: str = "cpu",
                 backend: str = "auto") -> None:
        self.model_path = Path(model_path) if model_path is not None else DEFAULT_MODEL_PATH
        self.metadata = read_metadata(self.model_path)
        self.spec = AgentSpec.from_dict(self.metadata["spec"])
        self.limits = limits if limits is not None else PlantLimits()
        self.dt = self.limits.dt
        self.k = self.spec.steps_per_decision(self.dt)
        # SB3's SAC or a NumpyActor: either way predict(features, deterministic=True)
        self.backend, self.agent = load_actor(self.model_path, backend, device)
        self.base = self.spec.make_base(self.limits, model)
        self.features = Features(self.spec)
        self._unscale = self.spec.unscale_action()
        self.reset()

    def _allocate(self, num_arms: int) -> None:
        """Clear the hold counters, error integrals and the base's states of every arm."""
        self._count = np.zeros(num_arms, dtype=np.int64)
        self._correction = np.zeros((num_arms, 3), dtype=np.float32)
        self.features.reset(num_arms)
        if self.base is not None:
            self.base.reset(num_arms=num_arms)

    def _restart(self, mask: BoolArray) -> None:
        self._count[mask] = 0
        self._correction[mask] = 0.0
        self.features.restart(mask)
        if self.base is not None:
            self.base.reset_arms(mask)

    def _act(self, obs: FloatArray) -> FloatArray:
        """Torque commands (N m), shape (N, 3): a new agent decision on the arms whose hold
        of ``k`` steps is over, the held correction on the others, plus the base's torque."""
        deciding = np.flatnonzero(self._count % self.k == 0)
        if deciding.size:
            action, _ = self.agent.predict(self.features(obs, deciding), deterministic=True)
            self._correction[deciding] = self._unscale(action)
        self._count += 1
        return total_torque(self.base, obs, self._correction)

    def config(self) -> dict[str, Any]:
        """Name, the plant's limits, model file, backend and agent spec, for the evaluation record."""
        return {"name": self.name, **self.limits.to_dict(), "model_path": str(self.model_path),
                "backend": self.backend, "spec": self.spec.to_dict()}
