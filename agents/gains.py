"""The gains of the controllers: a frozen dataclass per controller, and where a tuner may move it.

:class:`Gains` round-trips through a plain dict (per-joint gains are tuples of three floats, lists
in the dict); a subclass declares its tunable gains in :attr:`Gains.search_space`, one
:class:`Tunable` multiplier range each. :class:`PositiveJointGains` is the common case of gains
that are all three positive numbers, one per joint.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any, ClassVar, TypeVar

from puma_env.validation import vector3

__all__ = ["Gains", "PositiveJointGains", "Tunable"]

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
    (``evaluate.studies.tuning`` drives both).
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
        """The gains as a plain dict, per-joint tuples as lists (JSON as it stands)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls: type[G], data: dict[str, Any]) -> G:
        """Inverse of :meth:`to_dict`; a gain left out keeps its default.

        Raises
        ------
        ValueError
            On a key that is not a gain, or a value the gains class refuses.
        """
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
            self._set(f.name, vector3(f"{type(self).__name__}.{f.name}", getattr(self, f.name),
                                      0.0, open_low=True))

