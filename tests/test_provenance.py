"""Every shipped result still follows from today's code (docs/results/provenance.json), and the
digests that say so move when a law, a gain or the sampler moves, and not for a rounding."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import agents.registry
from agents.gain_sets import GainSet
from agents.gains import PositiveJointGains
from agents.pid import PIDGains
from evaluate.studies import provenance

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = json.loads(provenance.MANIFEST.read_text(encoding="utf-8"))["results"]
#: Every result the project ships, by the name of its manifest entry.
SHIPPED = {"results", "montecarlo", "montecarlo-1000", "leaderboard", "tuning-clean",
           "tuning-noisy", "tuning-robust", "tuning-pareto", "rl-study", "fdi"}


def test_every_shipped_result_has_a_provenance_entry():
    assert set(MANIFEST) == SHIPPED
    outputs = {o for entry in MANIFEST.values() for o in entry["outputs"]}
    for gains in (ROOT / "agents" / "gains").glob("*.json"):
        assert f"agents/gains/{gains.name}" in outputs, f"{gains.name} has no provenance"
    for doc in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        text = doc.read_text(encoding="utf-8")
        for marker in re.findall(r"^<!-- ([\w-]+):begin -->", text, flags=re.MULTILINE):
            block = f"{doc.relative_to(ROOT)}#{marker}"
            assert block in outputs, f"the generated block {block} has no provenance"


@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_the_shipped_result_follows_from_todays_code(name):
    """Fails, naming the component that changed and the command that regenerates the result,
    when a law, a kernel, a gain file, the sampler, the statistics or the suite no longer
    give the numbers a shipped result was made from, or when its output was edited by hand."""
    problems = provenance.check(name, MANIFEST[name])
    assert not problems, "\n".join(problems)


def test_a_stale_component_and_an_edited_output_are_named_with_the_command():
    entry = {"command": "python tools/regenerate.py",
             "components": {"suite:ftc-v1": "0000000000000000"},
             "outputs": {"README.md#results": "0000000000000000",
                         "agents/gains/tuned.json": "0000000000000000"}}
    problems = provenance.check("demo", entry)
    assert problems[0].startswith("demo: suite:ftc-v1 changed (recorded 0000000000000000, now ")
    moved = provenance.component_records(["statistics"])["statistics"]
    moved = {**moved, "values": [2.0 * x for x in moved["values"]]}
    assert provenance.check("demo", {"command": "c", "components": {"statistics": moved},
                                     "outputs": {}}) == [
        "demo: statistics changed (its numbers moved); regenerate with: c"]
    assert problems[1] == ("demo: agents/gains/tuned.json was edited after it was generated; "
                           "regenerate with: python tools/regenerate.py")
    assert problems[2].startswith("demo: README.md#results was edited")
    assert all(p.endswith("regenerate with: python tools/regenerate.py") for p in problems)


def test_the_closed_loop_digest_moves_with_a_gain_and_not_with_a_rounding(tmp_path):
    kp = np.array(PIDGains().kp)
    for name, scale in (("same", 1.0), ("rounding", 1.0 + 1e-13), ("changed", 1.0 + 1e-6)):
        GainSet(name, {"pid": {"kp": (kp * scale).tolist()}}).save(tmp_path / f"{name}.json")
    records = provenance.component_records(
        [provenance.closed_loop("pid")]
        + [provenance.closed_loop("pid", str(tmp_path / f"{n}.json"))
           for n in ("same", "rounding", "changed")])
    default, same, rounding, changed = records.values()
    assert default == same  # the same gains, the same numbers to the last bit
    assert default != rounding and provenance.matches(default, rounding)
    assert not provenance.matches(default, changed)
    assert changed["digest"] == default["digest"]  # the same statuses: only numbers moved


@dataclass(frozen=True)
class _PDGains(PositiveJointGains):
    kp: tuple = (3000.0, 8000.0, 1500.0)
    kd: tuple = (200.0, 400.0, 80.0)


def _pd_law(e, ed, qdd_ref, state, gains, dt):
    return gains[0] * e + gains[1] * ed


def _changed_pd_law(e, ed, qdd_ref, state, gains, dt):  # a deliberately changed law
    return 1.000001 * gains[0] * e + gains[1] * ed


def test_the_closed_loop_digest_moves_with_the_law(monkeypatch):
    from agents.controller import Controller

    monkeypatch.setattr(agents.registry, "_REGISTRY", dict(agents.registry._REGISTRY))
    for name, law in (("probe_pd", _pd_law), ("probe_pd_changed", _changed_pd_law)):
        agents.registry.register(name)(type(name, (Controller,), {
            "name": name, "gains_class": _PDGains, "law": staticmethod(law)}))
    original, changed = provenance.component_records(
        [provenance.closed_loop("probe_pd"), provenance.closed_loop("probe_pd_changed")]).values()
    assert not provenance.matches(original, changed)


def test_unknown_components_are_refused():
    with pytest.raises(ValueError, match="unknown provenance component 'kernels'"):
        provenance.component_records(["kernels"])
