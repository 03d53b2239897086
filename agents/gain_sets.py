"""Gain sets shipped as data: one JSON file per set, gains for several controllers.

A gain set is a JSON object with the gains of each controller it covers, under
``"controllers"`` (controller name -> a gains dict, as ``Gains.to_dict()`` writes it), and
whatever describes where the gains come from beside it (``"description"``, and for a tuned
set the study's seed, budget, objective, scenario sets and package version under
``"study"``). The shipped sets live in ``agents/gains/``: ``tuned`` (the equal-budget study
of ``puma-tune`` on noise-free scenarios) and ``tuned-noisy`` (the same study with encoder
noise), see ``docs/tuning.md``. Every place that builds a controller takes a set by name or by
path: ``agents.registry.make("pid", gains="tuned")``, ``puma-eval --gains tuned`` or
``--gains my_gains.json``.

Examples
--------
>>> from agents.gain_sets import available_gain_sets, load_gain_set
>>> "tuned" in available_gain_sets()
True
>>> sorted(load_gain_set("tuned").gains_for("pid"))
['kd', 'ki', 'kp']
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["GAINS_DIR", "GainSet", "available_gain_sets", "load_gain_set"]

#: Where the shipped gain sets live (package data).
GAINS_DIR = Path(__file__).resolve().parent / "gains"


@dataclass(frozen=True)
class GainSet:
    """The gains of several controllers, and where they come from.

    Attributes
    ----------
    name : str
        The file's stem (``"tuned"`` for ``agents/gains/tuned.json``).
    controllers : dict of str to dict
        Controller name -> its gains dict (``Gains.to_dict()``).
    metadata : dict
        Every other entry of the file (description, study, versions).
    """

    name: str
    controllers: dict[str, dict[str, Any]]
    metadata: dict[str, Any] = field(default_factory=dict)

    def gains_for(self, controller: str) -> dict[str, Any]:
        """The gains of ``controller`` (a copy); ValueError if the set has none for it."""
        if controller not in self.controllers:
            raise ValueError(f"gain set {self.name!r} has no gains for {controller!r}; it has "
                             f"{sorted(self.controllers)}")
        return dict(self.controllers[controller])

    def to_dict(self) -> dict[str, Any]:
        return {**self.metadata, "controllers": self.controllers}

    def save(self, path: str | Path) -> None:
        """Write the set as indented JSON."""
        Path(path).write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n",
                              encoding="utf-8")


def available_gain_sets() -> list[str]:
    """Names of the shipped gain sets."""
    return sorted(p.stem for p in GAINS_DIR.glob("*.json"))


def load_gain_set(spec: str | Path) -> GainSet:
    """A gain set by shipped name (:func:`available_gain_sets`) or from a JSON file.

    Raises
    ------
    ValueError
        If ``spec`` is neither, or the file has no ``"controllers"`` object.
    """
    path = Path(spec)
    if path.suffix != ".json" and not path.is_file():
        if str(spec) not in available_gain_sets():
            raise ValueError(f"gain set {str(spec)!r} is neither a shipped set "
                             f"({available_gain_sets()}) nor a .json file")
        path = GAINS_DIR / f"{spec}.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"gain set {str(spec)!r}: {exc}") from None
    controllers = data.pop("controllers", None) if isinstance(data, dict) else None
    if not isinstance(controllers, dict) or not all(
            isinstance(g, dict) for g in controllers.values()):
        raise ValueError(f"gain set {str(spec)!r}: needs a \"controllers\" object mapping "
                         "controller names to gains")
    return GainSet(name=path.stem, controllers=controllers, metadata=data)
