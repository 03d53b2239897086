"""The policy protocols every controller satisfies, the gains base classes, and the registry.

A controller sees only the observation (measured q, q' and the reference; see
:mod:`puma_env.observation`) and its own clock ``dt``; it never reads the env's ``info``.
Model-based controllers get a *nominal* model (the closed-form AKB model, no payload, no fault
knowledge).

Batched at heart
----------------
Every controller serves ``num_arms`` arms at once: :meth:`BatchedPolicy.act` takes
observations of shape ``(N, 15)`` and returns torques of shape ``(N, 3)``, the controller's
states (integrators, adaptive parameters) are held per arm, and :meth:`~BatchedPolicy.reset_arms`
restarts a chosen subset of arms (for a vector env's autoreset). One env is the case N = 1 of
the same code: ``act`` of an observation of shape ``(15,)`` returns shape ``(3,)``.

The classical laws are written once, as *elementwise* functions of one joint's error, error
rate, reference acceleration, state entries and gains (see :class:`Controller`): numpy
evaluates them on arrays of shape ``(N, 3)`` (the reference path and the fallback), and
:mod:`agents.compiled` compiles the very same functions with numba into one loop over arms and
joints (the default).

Every policy also has stable-baselines3's ``predict(obs, state, episode_start,
deterministic) -> (action, state)``, so SB3's ``evaluate_policy`` scores it unchanged, on one
env or on a vector env.
"""

from __future__ import annotations

import abc
import importlib
import importlib.util
import math
import numbers
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Callable, ClassVar, NamedTuple, Protocol, TypeVar, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_env.dynamics import AKB1986Model, ArmModel, make_model
from puma_env.kernels import NUMBA_AVAILABLE, PARALLEL_MIN_ROWS, run_in_blocks
from puma_env.observation import OBS_SIZE, split_observation
from puma_env.typing import FloatArray

__all__ = ["BACKENDS", "DEFAULT_DT", "GROUPS", "BatchPolicy", "BatchedPolicy", "Controller",
           "FloatArray", "Gains", "Law", "Policy", "PositiveJointGains", "Presentation",
           "available", "import_plugins", "in_group", "is_batched", "make", "per_joint",
           "presentation", "real_number", "register", "sig", "threads_for"]

DEFAULT_DT = 1e-3  # s, the env's default step
#: Where a controller's law runs: ``"auto"`` compiled when possible, else numpy.
BACKENDS = ("auto", "numba", "numpy")
#: Kinds of controller (:attr:`BatchedPolicy.group`).
GROUPS = ("classical", "ablation", "learned")


@runtime_checkable
class Policy(Protocol):
    """What the evaluation harness needs of a policy serving one env (SB3's
    ``PolicyPredictor`` plus two)."""

    def reset(self) -> None: ...

    def act(self, obs: ArrayLike) -> FloatArray: ...

    def predict(self, observation: ArrayLike, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[FloatArray, Any]: ...


@runtime_checkable
class BatchPolicy(Protocol):
    """A policy serving ``num_arms`` arms at once (see the module docstring)."""

    num_arms: int

    def reset(self, num_arms: int | None = None) -> None: ...

    def reset_arms(self, mask: ArrayLike) -> None: ...

    def act(self, obs: ArrayLike) -> FloatArray: ...


def is_batched(policy: Any) -> bool:
    """Whether ``policy`` has the batched form of :class:`BatchPolicy` (not only ``act``)."""
    return bool(getattr(policy, "batched", False)) and callable(getattr(policy, "reset_arms",
                                                                        None))


# --- gains ---------------------------------------------------------------------------------


def real_number(name: str, value: Any) -> float:
    """``value`` as a finite float, refusing bool, str, complex and None by ``name``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    number = float(value)
    if not np.isfinite(number):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return number


def per_joint(name: str, value: Any, *, minimum: float = 0.0,
              inclusive: bool = False) -> tuple[float, float, float]:
    """A per-joint gain as 3 finite floats above ``minimum`` (or at it, if ``inclusive``).

    A single number applies to every joint. Raises ValueError naming ``name``.
    """
    items = list(value) if isinstance(value, (tuple, list, np.ndarray)) else [value] * 3
    if len(items) != 3:
        raise ValueError(f"{name} must be a number or 3 numbers (one per joint), got {value!r}")
    triple = tuple(real_number(f"{name}[{j}]", x) for j, x in enumerate(items))
    low = [x for x in triple if x < minimum or (x == minimum and not inclusive)]
    if low:
        bound = ">=" if inclusive else ">"
        raise ValueError(f"{name} must be {bound} {minimum} on every joint, got {value!r}")
    return triple  # type: ignore[return-value]


G = TypeVar("G", bound="Gains")


@dataclass(frozen=True)
class Tunable:
    """Where a tuner may move one gain: a multiplier on the gain's default value.

    Parameters
    ----------
    low, high : float
        Range of the multiplier; it contains 1 (the default), and ``low > 0``.
    log : bool
        Sample the multiplier log-uniformly (for gains whose order of magnitude is unknown)
        rather than uniformly (for exponents and other shape parameters).
    per_joint : bool
        False keeps the joint ratios of the default triple (one multiplier for the three
        joints); True frees them (one multiplier per joint). Only for per-joint gains.
    """

    low: float
    high: float
    log: bool = True
    per_joint: bool = False

    def __post_init__(self) -> None:
        if not (0.0 < self.low <= 1.0 <= self.high and math.isfinite(self.high)):
            raise ValueError(f"a multiplier range needs 0 < low <= 1 <= high < inf, got "
                             f"[{self.low}, {self.high}]")


@dataclass(frozen=True)
class Gains:
    """Base of the controllers' gain dataclasses: round-trips through a plain dict.

    Per-joint gains are tuples of three floats. A subclass declares which gains a tuner may
    move, and how, in :attr:`search_space`; :meth:`search_parameters` lists the resulting
    multipliers and :meth:`from_multipliers` builds the gains at a point of that space
    (``evaluate.tuning`` drives both).
    """

    #: Gain name -> :class:`Tunable`; the gains left out keep their defaults when tuned.
    search_space: ClassVar[Mapping[str, Tunable]] = {}

    @classmethod
    def search_parameters(cls) -> dict[str, Tunable]:
        """The multipliers of :attr:`search_space`, one per gain, or one per joint
        (``"name[1]"`` to ``"name[3]"``) for a gain whose joint ratios are freed.

        Raises
        ------
        ValueError
            If a declared gain is not a field, or its default is not a float or three floats.
        """
        defaults = cls().to_dict()
        parameters = {}
        for name, tunable in cls.search_space.items():
            if name not in defaults:
                raise ValueError(f"{cls.__name__}.search_space names {name!r}, not a gain")
            value = defaults[name]
            triple = isinstance(value, list) and len(value) == 3
            if isinstance(value, (bool, int)) or not (isinstance(value, float) or triple):
                raise ValueError(f"{cls.__name__}.{name} is not a float or three floats: "
                                 "it cannot be scaled by a multiplier")
            if tunable.per_joint and not triple:
                raise ValueError(f"{cls.__name__}.{name} has one value, not one per joint")
            names = [f"{name}[{j}]" for j in (1, 2, 3)] if tunable.per_joint else [name]
            parameters.update({key: tunable for key in names})
        return parameters

    @classmethod
    def from_multipliers(cls: type[G], multipliers: Mapping[str, float]) -> G:
        """The default gains scaled by ``multipliers`` (keys of :meth:`search_parameters`;
        a missing key means 1, the default).

        Examples
        --------
        >>> from agents.pid import PIDGains
        >>> PIDGains.from_multipliers({"kp": 2.0}).kp
        (7680.0, 17760.0, 2880.0)
        """
        parameters = cls.search_parameters()
        unknown = set(multipliers) - set(parameters)
        if unknown:
            raise ValueError(f"unknown multiplier(s) {sorted(unknown)} for {cls.__name__}; "
                             f"known: {sorted(parameters)}")
        data = cls().to_dict()
        for name, tunable in cls.search_space.items():
            if tunable.per_joint:
                data[name] = [x * multipliers.get(f"{name}[{j}]", 1.0)
                              for j, x in enumerate(data[name], start=1)]
            elif isinstance(data[name], list):
                data[name] = [x * multipliers.get(name, 1.0) for x in data[name]]
            else:
                data[name] = data[name] * multipliers.get(name, 1.0)
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls: type[G], data: dict[str, Any]) -> G:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown gain(s) {sorted(unknown)} for {cls.__name__}; "
                             f"known: {sorted(known)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})

    def _set(self, name: str, value: Any) -> None:
        """Store a validated, normalised value in the frozen dataclass."""
        object.__setattr__(self, name, value)


@dataclass(frozen=True)
class PositiveJointGains(Gains):
    """Gains whose every field is three positive finite numbers, one per joint (validated
    and stored as tuples of floats)."""

    def __post_init__(self) -> None:
        for f in fields(self):
            self._set(f.name, per_joint(f"{type(self).__name__}.{f.name}",
                                        getattr(self, f.name)))


# --- policies --------------------------------------------------------------------------------


class BatchedPolicy(abc.ABC):
    """A stateful policy serving ``num_arms`` arms: ``reset``, ``reset_arms``, ``act`` and
    SB3's ``predict``.

    Subclasses implement :meth:`_allocate` (fresh states for N arms), :meth:`_restart` (the
    initial states on a mask of arms) and :meth:`_act` (one control step of every arm, from
    finite observations of shape (N, 15)).
    """

    name: ClassVar[str]
    #: Display name in tables and figure legends; the registered name when None.
    label: ClassVar[str | None] = None
    #: Matplotlib colour of the controller in every figure; one of the figures' spare colours
    #: when None.
    color: ClassVar[str | None] = None
    #: One of :data:`GROUPS`: ``"classical"`` controllers make ``puma-eval``'s default set,
    #: ``"ablation"`` and ``"learned"`` ones run when named.
    group: ClassVar[str] = "classical"
    #: Whether :meth:`act` accepts observations of shape (N, 15) (False for a subclass that
    #: overrides ``act`` itself for one env).
    batched: ClassVar[bool] = True
    num_arms: int = 1

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.group not in GROUPS:
            raise ValueError(f"{cls.__name__}.group must be one of {GROUPS}, got {cls.group!r}")
        if "act" in cls.__dict__ and "_act" not in cls.__dict__:
            cls.batched = False

    def reset(self, num_arms: int | None = None) -> None:
        """Start new episodes on every arm; ``num_arms`` changes how many arms are served."""
        if num_arms is not None:
            if isinstance(num_arms, bool) or not isinstance(num_arms, numbers.Integral) \
                    or num_arms < 1:
                raise ValueError(f"num_arms must be a positive integer, got {num_arms!r}")
            self.num_arms = int(num_arms)
        self._allocate(self.num_arms)

    def reset_arms(self, mask: ArrayLike) -> None:
        """Start new episodes on the arms where ``mask`` (bool, shape (num_arms,)) is True."""
        mask = np.asarray(mask)
        if mask.dtype != np.bool_ or mask.shape != (self.num_arms,):
            raise ValueError(f"mask must be a bool array of shape ({self.num_arms},), got "
                             f"{mask.dtype} of shape {mask.shape}")
        if mask.any():
            self._restart(mask)

    def act(self, obs: ArrayLike) -> FloatArray:
        """Torque commands (N m): shape (3,) for one observation of shape (15,) when serving
        one arm, shape (N, 3) for observations of shape (N, 15).

        Raises
        ------
        ValueError
            On a wrong shape or a non-finite observation (the states are left unchanged).
        """
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.shape == (OBS_SIZE,)
        if not single and obs.shape != (self.num_arms, OBS_SIZE):
            raise ValueError(f"{self.name} serves {self.num_arms} arm(s): observations of "
                             f"shape ({self.num_arms}, {OBS_SIZE})"
                             + (f" or ({OBS_SIZE},)" if self.num_arms == 1 else "")
                             + f" expected, got {obs.shape}")
        if single and self.num_arms != 1:
            raise ValueError(f"{self.name} serves {self.num_arms} arms: observations of shape "
                             f"({self.num_arms}, {OBS_SIZE}) expected, got {obs.shape}")
        batch = np.ascontiguousarray(obs.reshape(-1, OBS_SIZE))
        if not np.isfinite(batch).all():
            bad = np.flatnonzero(~np.isfinite(batch).all(axis=1)).tolist()
            raise ValueError(f"{self.name}: the observation of arm(s) {bad} is not finite "
                             "(NaN or inf)")
        torque = self._act(batch)
        return torque[0] if single else torque

    def predict(self, observation: ArrayLike, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[FloatArray, Any]:
        """SB3-style prediction for observations of shape (15,) or (n, 15).

        ``episode_start`` (one flag per env) restarts the flagged arms; a batch of a new size
        is accepted when every flag is set (SB3's first call), and then serves that many arms.
        Always deterministic.
        """
        obs = np.asarray(observation, dtype=np.float64)
        n = 1 if obs.ndim == 1 else obs.shape[0]
        starts = (None if episode_start is None
                  else np.asarray(episode_start, dtype=bool).reshape(-1))
        if n != self.num_arms:
            if starts is None or starts.shape != (n,) or not starts.all():
                raise ValueError(f"{self.name} serves {self.num_arms} arm(s), got a batch of "
                                 f"{n} observations without an episode start on every env")
            self.reset(num_arms=n)
        elif starts is not None and starts.any():
            self.reset_arms(np.broadcast_to(starts, (n,)).copy())
        action = self.act(obs)
        return action, state

    def _allocate(self, num_arms: int) -> None:
        """Fresh states for ``num_arms`` arms (none by default)."""

    def _restart(self, mask: NDArray[np.bool_]) -> None:
        """The initial states on the masked arms (none by default)."""

    @abc.abstractmethod
    def _act(self, obs: FloatArray) -> FloatArray:
        """Torques (N, 3) for finite observations (N, 15); advances the states one step."""


#: ``law(e, e', q_d'', state, gains, dt) -> torque or acceleration``, see :class:`Controller`.
Law = Callable[..., Any]


class Controller(BatchedPolicy):
    """Base class of the classical controllers.

    A controller's law is an *elementwise* function ``law(e, ed, qdd_ref, state, gains, dt)``
    of one joint: error ``e = q_d - q`` (rad), its rate ``ed`` (rad/s), the reference
    acceleration (rad/s^2), the joint's state entries ``state[k]`` (updated in place to their
    values for the next step) and gains ``gains[k]`` (the rows of :meth:`gain_table`). It uses
    only arithmetic and numpy ufuncs, so the same function runs on arrays of shape (N, 3) (numpy:
    ``state[k]`` and ``gains[k]`` are then arrays over arms and joints) and on scalars
    (compiled by :mod:`agents.compiled`). A model-based law (``model_based = True``) returns a
    joint acceleration, which the nominal model turns into torque,
    ``model.inverse_dynamics(q, q', acceleration)``; the others return the torque.

    Parameters
    ----------
    gains : Gains or dict or None
        The controller's gains; defaults of its gains class when None.
    dt : float
        Control period (s), the env's step; used to integrate the controller's own states.
    model : ArmModel or None
        Nominal model for model-based laws (the closed-form AKB model by default).
    num_arms : int
        Arms served at once (1 for one env).
    backend : {"auto", "numba", "numpy"}
        Where the law runs: ``"auto"`` compiled when numba is available (and, for a model-based
        law, the nominal model is the AKB closed form, the one compiled), else numpy;
        ``"numba"`` insists on the compiled law; ``"numpy"`` the reference path.

    Attributes
    ----------
    state : ndarray, shape (num_arms, 3, state_size)
        Per arm and joint, the law's states; zero at reset.
    """

    name: ClassVar[str]
    gains_class: ClassVar[type[Gains]]
    #: The elementwise law (a staticmethod), None for a controller that overrides ``_act``.
    law: ClassVar[Law | None] = None
    #: Whether the law returns an acceleration for the nominal inverse dynamics.
    model_based: ClassVar[bool] = False
    #: State entries per joint (integrators, adaptive parameters).
    state_size: int = 0
    #: Fewest arms per thread of the compiled law: a law costs 10-500 ns per arm, so only
    #: large batches gain from threads (:func:`puma_env.kernels.run_in_blocks`).
    block_rows: ClassVar[int] = 2048

    def __init__(self, gains: Gains | dict[str, Any] | None = None, dt: float = DEFAULT_DT,
                 model: ArmModel | None = None, *, num_arms: int = 1,
                 backend: str = "auto") -> None:
        if isinstance(gains, dict):
            gains = self.gains_class.from_dict(gains)
        self.gains = gains if gains is not None else self.gains_class()
        if not isinstance(self.gains, self.gains_class):
            raise ValueError(f"{type(self).__name__} needs {self.gains_class.__name__}, "
                             f"got {type(self.gains).__name__}")
        dt = real_number("dt", dt)
        if dt <= 0.0:
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = dt
        self.model = model if model is not None else make_model("akb1986")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        self._gains = np.ascontiguousarray(self.gain_table(), dtype=np.float64)
        self._kernel = self._compiled_kernel(backend)
        self.backend = "numba" if self._kernel is not None else "numpy"
        self.num_arms = 1
        self.reset() if num_arms == 1 else self.reset(num_arms)

    def gain_table(self) -> FloatArray:
        """The rows ``gains[k]`` the law reads, shape (G, 3) (the gains, per joint, in the
        law's order)."""
        return np.array([getattr(self.gains, f.name) for f in fields(self.gains)],
                        dtype=np.float64).reshape(-1, 3)

    def _compiled_kernel(self, backend: str) -> Callable | None:
        """The compiled law for ``backend``, or None for the numpy path."""
        law = type(self).law
        compilable = (law is not None and NUMBA_AVAILABLE
                      and (not self.model_based or isinstance(self.model, AKB1986Model)))
        if backend == "numba" and not compilable:
            raise ValueError(f"backend='numba' needs numba and, for a model-based law, the "
                             f"'akb1986' nominal model ({type(self).__name__})")
        if backend == "numpy" or not compilable:
            return None
        from agents.compiled import law_kernel

        return law_kernel(law, self.model_based)

    def _allocate(self, num_arms: int) -> None:
        self.state = np.zeros((num_arms, 3, self.state_size))

    def _restart(self, mask: NDArray[np.bool_]) -> None:
        self.state[mask] = 0.0

    def _act(self, obs: FloatArray) -> FloatArray:
        n = obs.shape[0]
        if self._kernel is not None:
            torque = np.empty((n, 3))
            run_in_blocks(self._kernel, n, threads_for(n), obs, self.state, self._gains,
                          self.dt, torque, min_rows=self.block_rows)
            return torque
        law = type(self).law
        if law is None:
            raise NotImplementedError(f"{type(self).__name__} has no law; override act() "
                                      "or _act()")
        p = split_observation(obs)
        state = np.moveaxis(self.state, -1, 0)  # (state_size, N, 3) view: state[k] per joint
        result = law(p.error, p.error_rate, p.qdd_ref, state, self._gains, self.dt)
        result = np.broadcast_to(result, (n, 3))
        if self.model_based:
            return self.model.inverse_dynamics(p.q, p.qd, result)
        return np.array(result, dtype=np.float64)

    def config(self) -> dict[str, Any]:
        """Name, gains and period, for the evaluation record."""
        return {"name": self.name, "dt": self.dt, "gains": self.gains.to_dict()}


_CORES = os.cpu_count() or 1


def threads_for(num_arms: int) -> int:
    """Threads for a batch of ``num_arms`` (the CPU's cores from ``PARALLEL_MIN_ROWS`` on)."""
    return _CORES if num_arms >= PARALLEL_MIN_ROWS else 1


def sig(x: ArrayLike, power: float) -> FloatArray:
    """Signed power ``sign(x) |x|^power``, defined for negative x (a plain power is NaN)."""
    x = np.asarray(x, dtype=np.float64)
    return np.sign(x) * np.abs(x) ** power


# --- registry --------------------------------------------------------------------------------

_REGISTRY: dict[str, Callable[..., Any]] = {}

C = TypeVar("C", bound=Callable[..., Any])


def register(name: str) -> Callable[[C], C]:
    """Class decorator (or factory decorator) adding a policy to :func:`make` under ``name``."""
    def decorator(factory: C) -> C:
        if name in _REGISTRY:
            raise ValueError(f"policy {name!r} registered twice")
        _REGISTRY[name] = factory
        return factory
    return decorator


_PLUGINS: set[str] = set()


def import_plugins(specs: Sequence[str]) -> None:
    """Import each module name or ``.py`` file of ``specs`` once per process.

    Such a module registers its controllers with :func:`register` when imported; a study's
    tasks carry their plugins, so a worker process (fork, spawn or forkserver, or a cluster's
    worker) imports them before building a policy. A file is imported under its stem as the
    module name, so the objects it defines can be pickled to and from worker processes.
    """
    for spec in specs:
        if spec in _PLUGINS:
            continue
        if spec.endswith(".py"):
            path = Path(spec).resolve()
            module_spec = importlib.util.spec_from_file_location(path.stem, path)
            if module_spec is None or module_spec.loader is None:
                raise ImportError(f"cannot load {path}")
            module = importlib.util.module_from_spec(module_spec)
            sys.modules[path.stem] = module
            module_spec.loader.exec_module(module)
        else:
            importlib.import_module(spec)
        _PLUGINS.add(spec)


def available() -> list[str]:
    """Names :func:`make` accepts."""
    return sorted(_REGISTRY)


def in_group(group: str) -> list[str]:
    """The registered names of a group (:attr:`BatchedPolicy.group`), in registration order:
    the order of the rows of ``puma-eval``'s tables (``agents/__init__.py`` registers the
    shipped controllers in the paper's order, a user's come after)."""
    return [name for name in _REGISTRY if presentation(name).group == group]


class Presentation(NamedTuple):
    """How a controller is shown: its display name, its colour in figures (None: a spare one)
    and its group."""

    label: str
    color: str | None
    group: str


def presentation(name: str) -> Presentation:
    """The :attr:`~BatchedPolicy.label`, :attr:`~BatchedPolicy.color` and
    :attr:`~BatchedPolicy.group` of the controller registered as ``name``; for a factory
    without them, or a name not registered, the defaults of :class:`BatchedPolicy` (the label
    is then the name).

    Examples
    --------
    >>> import agents
    >>> presentation("pid_smc")
    Presentation(label='PID-SMC', color='tab:orange', group='classical')
    >>> presentation("not-registered")
    Presentation(label='not-registered', color=None, group='classical')
    """
    factory = _REGISTRY.get(name)
    return Presentation(label=getattr(factory, "label", None) or name,
                        color=getattr(factory, "color", None),
                        group=getattr(factory, "group", BatchedPolicy.group))


def gains_class_of(name: str) -> type[Gains]:
    """The gains dataclass of the registered controller ``name``.

    Raises
    ------
    ValueError
        If ``name`` is not registered or is not a :class:`Controller` (SAC has no gains).
    """
    factory = _REGISTRY.get(name)
    if not (isinstance(factory, type) and issubclass(factory, Controller)):
        raise ValueError(f"{name!r} is not a registered controller with gains; controllers: "
                         f"{[n for n in available() if _is_controller(n)]}")
    return factory.gains_class


def _is_controller(name: str) -> bool:
    factory = _REGISTRY[name]
    return isinstance(factory, type) and issubclass(factory, Controller)


def make(name: str, *, dt: float = DEFAULT_DT, model: ArmModel | None = None,
         num_arms: int = 1, gains: str | Path | None = None, **kwargs: Any) -> Any:
    """Build a policy by name, with gains given as keyword arguments.

    Parameters
    ----------
    name : str
        A registered name (:func:`available`).
    dt : float
        Control period (s).
    model : ArmModel or None
        Nominal model of model-based laws.
    num_arms : int
        Arms served at once; a policy without a batched form accepts only 1.
    gains : str or Path, optional
        A gain set (:mod:`agents.gain_sets`): the name of a shipped one (``"tuned"``) or a
        JSON file; its gains for ``name`` replace the defaults, and ``**kwargs`` override them.
    **kwargs
        The gains (for a :class:`Controller`) or the factory's keyword arguments.

    Examples
    --------
    >>> import agents
    >>> ctc = agents.make("ctc", kp=(400.0, 400.0, 400.0))
    >>> agents.make("pid", num_arms=8).act(np.zeros((8, 15))).shape
    (8, 3)
    >>> agents.make("pid", gains="tuned").gains.kp != agents.make("pid").gains.kp
    True
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown controller {name!r}; available: {available()}")
    if gains is not None:
        from agents.gain_sets import load_gain_set

        kwargs = {**load_gain_set(gains).gains_for(name), **kwargs}
    factory = _REGISTRY[name]
    if isinstance(factory, type) and issubclass(factory, Controller):
        backend = kwargs.pop("backend", "auto")
        policy = factory(factory.gains_class.from_dict(kwargs), dt=dt, model=model,
                         backend=backend)
    else:
        policy = factory(dt=dt, model=model, **kwargs)
    if num_arms != 1:
        if not is_batched(policy):
            raise ValueError(f"{name!r} has no batched form; it serves one arm")
        policy.reset(num_arms=num_arms)
    return policy
