"""The registry of policies: :func:`register` a controller under a name, :func:`make` it by name.

A user's controllers join it from a plugin module (:func:`import_plugins`); the registry's
order is the order of ``puma-eval``'s rows, and each registered class says how it is shown
(:func:`presentation`).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Callable, NamedTuple, TypeVar

from agents.controller import Controller
from agents.gains import Gains
from agents.plugin_code import code_files
from agents.policies import BatchedPolicy, is_batched
from puma_env.episodes.scenario import PlantLimits
from puma_env.plant.arm import ArmModel

__all__ = ["Presentation", "available", "describe", "gains_class_of", "import_plugins",
           "in_group", "lookup", "make", "plugin_files", "plugin_module_name", "plugin_of",
           "presentation", "register", "registrar"]

_REGISTRY: dict[str, Callable[..., Any]] = {}

C = TypeVar("C", bound=Callable[..., Any])


def registrar(table: dict[str, Callable[..., Any]], what: str) -> Callable[[str], Callable[[C], C]]:
    """The ``register(name)`` decorator of a registry ``table`` of ``what`` (``"policy"``,
    ``"detector"``): it adds a class or factory under ``name``, once."""
    def register_as(name: str) -> Callable[[C], C]:
        def decorator(factory: C) -> C:
            if name in table:
                raise ValueError(f"{what} {name!r} registered twice")
            table[name] = factory
            return factory
        return decorator
    return register_as


def lookup(table: dict[str, Callable[..., Any]], name: str, what: str) -> Callable[..., Any]:
    """The factory registered in ``table`` as ``name``; a ``ValueError`` naming the registered
    ones for an unknown ``name``."""
    if name not in table:
        raise ValueError(f"unknown {what} {name!r}; available: {sorted(table)}")
    return table[name]


def register(name: str) -> Callable[[C], C]:
    """Class decorator (or factory decorator) adding a policy to :func:`make` under ``name``
    (into the registry's table as it is when called)."""
    return registrar(_REGISTRY, "policy")(name)


_PLUGINS: set[str] = set()
#: Controller name -> the plugin (``import_plugins`` spec) that registered it.
_PLUGIN_OF: dict[str, str] = {}
#: Plugin spec -> the files of its code as loaded (:func:`agents.plugin_code.code_files`).
_PLUGIN_FILES: dict[str, tuple[str, ...]] = {}


def plugin_of(name: str) -> str | None:
    """The plugin (a spec of :func:`import_plugins`) that registered the controller ``name``
    in this process, or None for a shipped controller (or one registered otherwise)."""
    return _PLUGIN_OF.get(name)


def plugin_files(spec: str) -> tuple[str, ...]:
    """The files of the plugin ``spec``'s code as imported in this process: its own file and
    those of the modules it loaded from outside the installed packages
    (:func:`agents.plugin_code.code_files`); empty when it was not imported here."""
    return _PLUGIN_FILES.get(spec, ())


def import_plugins(specs: Sequence[str]) -> None:
    """Import each module name or ``.py`` file of ``specs`` once per process.

    Such a module registers its controllers with :func:`register` when imported; a study's
    tasks carry their plugins, so a worker process (fork, spawn or forkserver, or a cluster's
    worker) imports them before building a policy. The controllers a plugin registers
    (:func:`plugin_of`) and the files of its code (:func:`plugin_files`) are recorded. A file is imported under a name of its own
    (:func:`plugin_module_name`), so a plugin named ``agents.py`` or ``json.py`` shadows
    nothing, and every process gives it the same name, so the objects it defines can be
    pickled to and from worker processes.

    Raises
    ------
    ImportError
        A file that cannot be loaded, or a plugin that calls ``sys.exit`` while imported
        (a plugin does not end the command).
    """
    for spec in specs:
        if spec in _PLUGINS:
            continue
        names, modules = set(_REGISTRY), set(sys.modules)
        try:
            if spec.endswith(".py"):
                path = Path(spec).resolve()
                name = plugin_module_name(path)
                module_spec = importlib.util.spec_from_file_location(name, path)
                if module_spec is None or module_spec.loader is None:
                    raise ImportError(f"cannot load {path}")
                module = importlib.util.module_from_spec(module_spec)
                sys.modules[name] = module
                try:
                    module_spec.loader.exec_module(module)
                except BaseException:
                    del sys.modules[name]
                    raise
            else:
                module = importlib.import_module(spec)
        except SystemExit as exc:
            raise ImportError(f"{spec} called sys.exit({exc.code!r}) while imported") from None
        _PLUGINS.add(spec)
        _PLUGIN_OF.update({name: spec for name in _REGISTRY if name not in names})
        _PLUGIN_FILES[spec] = tuple(str(p) for p in code_files(
            module, [m for m in list(sys.modules) if m not in modules]))


def plugin_module_name(path: Path) -> str:
    """The module name a plugin file is imported under: its stem and a digest of its full
    path, in a namespace no other module uses (``puma_plugin_agents_1a2b3c4d`` for a file
    ``agents.py``)."""
    tag = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]
    stem = "".join(c if c.isalnum() else "_" for c in path.stem)
    return f"puma_plugin_{stem}_{tag}"


def available() -> list[str]:
    """Names :func:`make` accepts."""
    return sorted(_REGISTRY)


def in_group(*groups: str) -> list[str]:
    """The registered names of the groups (:attr:`BatchedPolicy.group`), in registration
    order: the order of the rows of ``puma-eval``'s tables (``agents/__init__.py`` registers
    the shipped controllers in the paper's order, a user's come after)."""
    return [name for name in _REGISTRY if presentation(name).group in groups]


class Presentation(NamedTuple):
    """How a controller is shown: its display name, its colour in figures (None: a spare one)
    and its group."""

    label: str
    color: str | None
    group: str


def describe(name: str, gains: str, policy_kwargs: Mapping[str, Any] | None = None
             ) -> tuple[str, str]:
    """A row's label and gains caption: the controller's :attr:`~BatchedPolicy.label` and
    ``gains``, unless its factory describes itself (a ``describe(gains, **policy_kwargs)``
    classmethod: a learned policy names its algorithm, base law and base gains, which its
    model file fixes whatever ``gains`` says).

    Examples
    --------
    >>> import agents
    >>> describe("pid_smc", "tuned")
    ('PID-SMC', 'tuned')
    >>> describe("rl-ppo-pid_smc", "default")
    ('PPO+PID-SMC', 'base PID-SMC tuned, as trained')
    """
    factory = _REGISTRY.get(name)
    own = getattr(factory, "describe", None)
    if own is not None:
        return own(gains, **dict(policy_kwargs or {}))
    return presentation(name).label, gains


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


def make(name: str, *, limits: PlantLimits | None = None, model: ArmModel | None = None,
         num_arms: int = 1, gains: str | Path | None = None, **kwargs: Any) -> Any:
    """Build a policy by name, with gains given as keyword arguments.

    Parameters
    ----------
    name : str
        A registered name (:func:`available`).
    limits : PlantLimits or None
        The plant's period and torque limit, from which the policy derives its own (the scenario's
        :attr:`~puma_env.episodes.scenario.Scenario.limits`; the env's defaults when None).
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
    >>> import numpy as np
    >>> import agents
    >>> ctc = agents.registry.make("ctc", kp=(400.0, 400.0, 400.0))
    >>> agents.registry.make("pid", num_arms=8).act(np.zeros((8, 15))).shape
    (8, 3)
    >>> agents.registry.make("pid", gains="tuned").gains.kp != agents.registry.make("pid").gains.kp
    True
    """
    factory = lookup(_REGISTRY, name, "controller")
    if gains is not None:
        from agents.gain_sets import load_gain_set

        kwargs = {**load_gain_set(gains).gains_for(name), **kwargs}
    if isinstance(factory, type) and issubclass(factory, Controller):
        backend = kwargs.pop("backend", "auto")
        policy = factory(factory.gains_class.from_dict(kwargs), limits=limits, model=model,
                         backend=backend)
    else:
        policy = factory(limits=limits, model=model, **kwargs)
    if num_arms != 1:
        if not is_batched(policy):
            raise ValueError(f"{name!r} has no batched form; it serves one arm")
        policy.reset(num_arms=num_arms)
    return policy
