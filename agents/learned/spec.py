"""What fixes an SAC agent: how it meets the env (:class:`AgentSpec`, :class:`Features`) and the
hyperparameter table of its training runs (:data:`HYPERPARAMS`), in the manner of
rl-baselines3-zoo.

Each entry of :data:`HYPERPARAMS` is a named configuration with these parts:

``env``
    How the agent meets ``PumaFaulty-v0`` (see :mod:`agents.learned`): the control period
    ``control_dt`` (s; the torque is held for ``control_dt / dt`` simulation steps), the
    ``base`` controller the agent corrects (``"ctc"``: computed torque with the nominal model;
    ``None``: the agent commands the whole torque), the bound ``action_limit`` of what the
    agent adds (N m, per joint; ``None``: the env's torque limit), the training ``scenarios``
    as weights of a mixture (``"randomized"`` draws :func:`puma_env.scenarios.randomized` at
    every reset, with the keyword arguments ``randomized``; ``"paper"`` and ``"nominal"`` are
    the named scenarios), and ``reward_scale`` and ``reward_clip``, the scaling and clipping of
    the env's reward for the learner only (logged returns stay in the env's units).
``validation``
    ``count`` scenarios drawn from the training mixture with the seeds ``seed + i``: the
    held-out set on which the shipped model is selected.
``eval_scenarios``
    The scenarios scored during training (logged and plotted, never used for selection).
``n_timesteps``
    Default training length, in agent decisions (not simulation steps).
``sac``
    Keyword arguments of :class:`stable_baselines3.SAC`, as the zoo's YAML files give them.

The values and their reasons are in ``docs/learned.md``; the trainer picks an entry
and its command-line options override single values.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping

import numpy as np
from gymnasium import spaces
from gymnasium.wrappers.utils import rescale_box
from numpy.typing import ArrayLike, NDArray

from agents.policies import Policy
from puma_env.dynamics import ArmModel
from puma_env.observation import split_observation
from puma_env.scenario import PlantLimits
from puma_env.typing import BoolArray, IntArray, Vector3

__all__ = ["FEATURE_CLIP", "FEATURE_SCALES", "FEATURE_SIZE", "HYPERPARAMS", "INTEGRAL_LIMIT",
           "NO_LOCK", "AgentSpec", "Features", "get_config", "resolve_spec", "unit_bounds"]

#: Feature -> scale: the agent sees each quantity divided by its scale, clipped to
#: +-FEATURE_CLIP. The scales are a typical size of each quantity in the benchmark.
FEATURE_SCALES: dict[str, float] = {
    "error": 0.05,  # rad, e = q_d - q
    "error_rate": 0.5,  # rad/s, e'
    "error_integral": 0.05,  # rad s, z = int e dt (clamped to +-INTEGRAL_LIMIT)
    "q": math.pi,  # rad, measured joint angles
    "qd_ref": 1.0,  # rad/s, reference rates (the paper's peak is 0.63 rad/s)
}
FEATURE_CLIP = 10.0  # scaled units
INTEGRAL_LIMIT = 0.5  # rad s, anti-windup clamp of the error integral
FEATURE_SIZE = 3 * len(FEATURE_SCALES)


@dataclass(frozen=True)
class AgentSpec:
    """Everything that fixes how an agent's actions become torques and observations features.

    Written to the model's JSON metadata at training time and read back by
    :class:`SACPolicy`, so that scoring replays what training saw.

    Parameters
    ----------
    control_dt : float
        Decision period (s); a multiple of the simulation step.
    base : str or None
        Base controller (``"ctc"``) or None (the agent commands the whole torque).
    action_limit : tuple of 3 float
        Bound of the agent's torque (N m), per joint.
    feature_scales : dict
        Scales of :class:`Features` (see :data:`FEATURE_SCALES`).
    feature_clip : float
        Clip of the scaled features.
    integral_limit : float
        Clamp of the error integral (rad s).
    """

    control_dt: float
    base: str | None
    action_limit: Vector3
    feature_scales: dict[str, float]
    feature_clip: float = FEATURE_CLIP
    integral_limit: float = INTEGRAL_LIMIT

    def __post_init__(self) -> None:
        if not (np.isfinite(self.control_dt) and self.control_dt > 0.0):
            raise ValueError(f"control_dt must be a positive number of seconds, "
                             f"got {self.control_dt!r}")
        if self.base not in (None, "ctc"):
            raise ValueError(f"base must be 'ctc' or None, got {self.base!r}")
        limit = np.asarray(self.action_limit, dtype=np.float64)
        if limit.shape != (3,) or not np.all(np.isfinite(limit)) or np.any(limit <= 0.0):
            raise ValueError(f"action_limit must be 3 positive numbers (N m), "
                             f"got {self.action_limit!r}")
        if set(self.feature_scales) != set(FEATURE_SCALES):
            raise ValueError(f"feature_scales must have the keys {sorted(FEATURE_SCALES)}, "
                             f"got {sorted(self.feature_scales)}")

    def steps_per_decision(self, dt: float) -> int:
        """``k = control_dt / dt``, checked to be a whole number of simulation steps."""
        k = round(self.control_dt / dt)
        if k < 1 or not math.isclose(k * dt, self.control_dt, rel_tol=1e-9):
            raise ValueError(f"control_dt = {self.control_dt} s is not a multiple of the "
                             f"simulation step dt = {dt} s")
        return k

    def make_base(self, limits: PlantLimits, model: ArmModel | None = None) -> Policy | None:
        """A fresh base controller with the nominal ``model``, or None."""
        if self.base is None:
            return None
        from agents.ctc import CTC

        return CTC(limits=limits, model=model)

    def unscale_action(self) -> Any:
        """Gymnasium's map [-1, 1] -> [-action_limit, action_limit], as RescaleAction does it."""
        return rescale_box(self.action_box(), *unit_bounds())[2]

    def action_box(self) -> spaces.Box:
        """The agent's torque space (N m), float32."""
        limit = np.asarray(self.action_limit, dtype=np.float32)
        return spaces.Box(-limit, limit, dtype=np.float32)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-serialisable dictionary."""
        data = asdict(self)
        data["action_limit"] = list(self.action_limit)
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> AgentSpec:
        """Inverse of :meth:`to_dict`."""
        values = dict(data)
        values["action_limit"] = tuple(float(x) for x in values["action_limit"])
        return cls(**values)


def unit_bounds() -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """The agent's normalised action bounds, [-1, 1] on each joint (float32)."""
    return np.full(3, -1.0, dtype=np.float32), np.full(3, 1.0, dtype=np.float32)


class Features:
    """The agent's observation: fixed-scale features of a raw observation, with an integral.

    ``[e, e', z, q, q_d'] / scales``, clipped to ``+-clip``, float32, where the error integral
    ``z`` is advanced by ``control_dt * e`` at each call (one call per decision) and clamped
    to ``+-integral_limit``. :meth:`reset` sets ``z = 0``. One env's observation (15,) gives
    features (15,); a batch (N, 15) gives (N, 15), with one integral per arm.
    """

    def __init__(self, spec: AgentSpec) -> None:
        self.spec = spec
        s = spec.feature_scales
        self._scales = np.repeat([s["error"], s["error_rate"], s["error_integral"], s["q"],
                                  s["qd_ref"]], 3)
        self.reset()

    def reset(self, num_arms: int | None = None) -> None:
        """Clear the error integral: of one env, or of ``num_arms`` arms."""
        self._integral = np.zeros(3 if num_arms is None else (num_arms, 3))

    def restart(self, mask: BoolArray) -> None:
        """Clear the error integral of the masked arms."""
        self._integral[mask] = 0.0

    def __call__(self, obs: ArrayLike, rows: IntArray | None = None
                 ) -> NDArray[np.float32]:
        """Features of ``obs``, advancing the integral; of ``obs[rows]`` only when ``rows``
        (arm indices of a batch) is given."""
        parts = split_observation(obs if rows is None else np.asarray(obs)[rows])
        limit = self.spec.integral_limit
        integral = self._integral if rows is None else self._integral[rows]
        integral = np.clip(integral + self.spec.control_dt * parts.error, -limit, limit)
        if rows is None:
            self._integral = integral
        else:
            self._integral[rows] = integral
        raw = np.concatenate([parts.error, parts.error_rate, integral, parts.q,
                              parts.qd_ref], axis=-1)
        clip = self.spec.feature_clip
        return np.clip(raw / self._scales, -clip, clip).astype(np.float32)

    def space(self) -> spaces.Box:
        """The features' observation space."""
        clip = self.spec.feature_clip
        return spaces.Box(-clip, clip, shape=(FEATURE_SIZE,), dtype=np.float32)


def resolve_spec(env_config: Mapping[str, Any], torque_limit: ArrayLike) -> AgentSpec:
    """The :class:`AgentSpec` of a configuration's ``env`` part (see :data:`HYPERPARAMS`).

    ``action_limit = None`` means the env's ``torque_limit``.
    """
    limit = env_config["action_limit"]
    limit = np.broadcast_to(np.asarray(torque_limit if limit is None else limit,
                                       dtype=np.float64), (3,))
    return AgentSpec(control_dt=float(env_config["control_dt"]), base=env_config["base"],
                     action_limit=tuple(float(x) for x in limit),
                     feature_scales=dict(FEATURE_SCALES))


#: Domain randomisation without lock-in-place faults. While a joint is locked no torque moves
#: it, so the error it builds costs every policy alike and teaches the critic nothing about the
#: torque; when this was chosen a lock could last to the end of the episode, and such episodes
#: cost up to 4e7 under computed torque, against 1e3-1e5 for most others. (Locks now release
#: after at most 1 s; whether to train with them is open, see docs/learned.md.)
NO_LOCK: dict[str, Any] = {"fault_kinds": ["bias", "loss_of_effectiveness", "incipient"]}

HYPERPARAMS: dict[str, dict[str, Any]] = {
    # The shipped model: a bounded correction on top of computed torque control.
    "residual": {
        "env": {
            "control_dt": 0.01,  # s, 10 simulation steps of 1 ms per decision
            "base": "ctc",
            "action_limit": 200.0,  # N m, half the torque limit
            "scenarios": {"randomized": 1.0},
            "randomized": NO_LOCK,
            "reward_scale": 0.01,  # a 0.1 rad error on one joint for one decision costs 0.1
            "reward_clip": 10.0,  # per decision, after scaling: about 1 rad of error
        },
        "validation": {"count": 3, "seed": 1_000},
        "eval_scenarios": ["paper", "nominal"],
        "n_timesteps": 80_000,
        "sac": {
            "policy": "MlpPolicy",
            "learning_rate": 3e-4,
            "buffer_size": 100_000,  # the whole run
            "learning_starts": 2_000,
            "batch_size": 256,
            "tau": 0.005,
            "gamma": 0.98,  # horizon ~50 decisions = 0.5 s
            "train_freq": 1,
            "gradient_steps": 1,
            "ent_coef": "auto_0.1",
            "policy_kwargs": {"net_arch": [128, 128]},
        },
    },
    # The agent alone commands the whole torque (no base controller).
    "direct": {
        "env": {
            "control_dt": 0.01,
            "base": None,
            "action_limit": None,
            "scenarios": {"randomized": 1.0},
            "randomized": NO_LOCK,
            "reward_scale": 0.01,
            "reward_clip": 10.0,
        },
        "validation": {"count": 3, "seed": 1_000},
        "eval_scenarios": ["paper", "nominal"],
        "n_timesteps": 200_000,
        "sac": {
            "policy": "MlpPolicy",
            "learning_rate": 3e-4,
            "buffer_size": 300_000,
            "learning_starts": 5_000,
            "batch_size": 256,
            "tau": 0.01,
            "gamma": 0.98,
            "train_freq": 1,
            "gradient_steps": 1,
            "ent_coef": "auto_0.1",
            "policy_kwargs": {"net_arch": [256, 256]},
        },
    },
}


def get_config(name: str) -> dict[str, Any]:
    """A deep copy of the configuration ``name`` of :data:`HYPERPARAMS`.

    Examples
    --------
    >>> get_config("residual")["env"]["base"]
    'ctc'
    """
    if name not in HYPERPARAMS:
        raise ValueError(f"unknown SAC configuration {name!r}; available: {sorted(HYPERPARAMS)}")
    return copy.deepcopy(HYPERPARAMS[name])
