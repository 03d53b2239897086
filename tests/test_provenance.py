"""Every shipped result still follows from today's code (docs/results/provenance.json), on
this machine and on an emulated other one, and the fingerprints that say so move when a law,
a gain or the sampler moves, and not for a rounding or a machine's last bits."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import agents
import agents.registry
from agents.gain_sets import GainSet
from agents.gains import PositiveJointGains
from agents.pid import PIDGains
from evaluate.studies import fingerprints, machine_spread, provenance

ROOT = Path(__file__).resolve().parent.parent
MANIFEST = json.loads(provenance.MANIFEST.read_text(encoding="utf-8"))["results"]
#: Every result the project ships, by the name of its manifest entry.
SHIPPED = {"results", "montecarlo", "montecarlo-1000", "leaderboard", "tuning-clean",
           "tuning-noisy", "tuning-robust", "tuning-pareto", "rl-study", "fdi",
           "provenance-spread", "tuning-real", "leaderboard-ftc-v2", "rl-study-v2"}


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
             "outputs": {"docs/results.md#results": "0000000000000000",
                         "agents/gains/tuned.json": "0000000000000000"}}
    problems = provenance.check("demo", entry)
    assert problems[0].startswith("demo: suite:ftc-v1 changed (recorded 0000000000000000, now ")
    now = fingerprints.component_records(["statistics"])["statistics"]
    moved = {"parts": [{**p, "values": [2.0 * x for x in p["values"]]} for p in now["parts"]]}
    assert provenance.check("demo", {"command": "c", "components": {"statistics": moved},
                                     "outputs": {}}) == [
        "demo: statistics changed (part 0: 5.0e-01 against a tolerance of 1e-07); "
        "regenerate with: c"]
    elsewhere = {"command": "c", "arithmetic": {"blas": "openblas SkylakeX"},
                 "components": {"statistics": moved}, "outputs": {}}
    here = machine_spread.arithmetic()["blas"]
    assert provenance.check("demo", elsewhere) == [
        f"demo: statistics made on a different CPU capability (blas: openblas SkylakeX -> "
        f"{here}), its numbers beyond the tolerance (part 0: 5.0e-01 against a tolerance of "
        "1e-07); regenerate with: c"]
    assert problems[1] == ("demo: agents/gains/tuned.json was edited after it was generated; "
                           "regenerate with: python tools/regenerate.py")
    assert problems[2].startswith("demo: docs/results.md#results was edited")
    assert all(p.endswith("regenerate with: python tools/regenerate.py") for p in problems)


def test_the_closed_loop_digest_moves_with_a_gain_and_not_with_a_rounding(tmp_path):
    kp = np.array(PIDGains().kp)
    for name, scale in (("same", 1.0), ("rounding", 1.0 + 1e-13), ("changed", 1.0 + 1e-6)):
        GainSet(name, {"pid": {"kp": (kp * scale).tolist()}}).save(tmp_path / f"{name}.json")
    records = fingerprints.component_records(
        [fingerprints.closed_loop("pid")]
        + [fingerprints.closed_loop("pid", str(tmp_path / f"{n}.json"))
           for n in ("same", "rounding", "changed")])
    default, same, rounding, changed = records.values()
    assert default == same  # the same gains, the same numbers to the last bit
    assert default != rounding and provenance.matches(default, rounding)
    assert not provenance.matches(default, changed)
    # the same statuses: only numbers moved
    assert [p["digest"] for p in changed["parts"]] == [p["digest"] for p in default["parts"]]


@dataclass(frozen=True)
class _PDGains(PositiveJointGains):
    kp: tuple = (3000.0, 8000.0, 1500.0)
    kd: tuple = (200.0, 400.0, 80.0)


def _pd_law(e, ed, qdd_ref, state, gains, dt):
    return gains[0] * e + gains[1] * ed


def _changed_pd_law(e, ed, qdd_ref, state, gains, dt):  # a deliberately changed law
    return 1.000001 * gains[0] * e + gains[1] * ed


def test_the_closed_loop_digest_moves_with_the_law(monkeypatch):
    monkeypatch.setattr(agents.registry, "_REGISTRY", dict(agents.registry._REGISTRY))
    for name, law in (("probe_pd", _pd_law), ("probe_pd_changed", _changed_pd_law)):
        agents.register(name)(type(name, (agents.Controller,), {
            "name": name, "gains_class": _PDGains, "law": staticmethod(law)}))
    original, changed = fingerprints.component_records(
        [fingerprints.closed_loop("probe_pd"),
         fingerprints.closed_loop("probe_pd_changed")]).values()
    assert not provenance.matches(original, changed)


def test_unknown_components_are_refused():
    with pytest.raises(ValueError, match="unknown provenance component 'kernels'"):
        fingerprints.component_records(["kernels"])


def _recorded(component: str) -> dict:
    return next(e["components"][component] for e in MANIFEST.values()
                if component in e["components"])


def test_a_default_gain_moved_by_a_quarter_percent_fails_the_check(tmp_path):
    """PID's kp 3840 -> 3850 on joint 1 (0.26 %): the probes its tolerance still checks see it."""
    kp = list(PIDGains().kp)
    assert kp[0] == 3840.0
    GainSet("edited", {"pid": {"kp": [3850.0, *kp[1:]]}}).save(tmp_path / "edited.json")
    component = fingerprints.closed_loop("pid", str(tmp_path / "edited.json"))
    edited = fingerprints.component_records([component])[component]
    recorded = _recorded("closed-loop:pid")
    assert provenance.matches(recorded, fingerprints.component_records(
        ["closed-loop:pid"])["closed-loop:pid"])
    assert not provenance.matches(recorded, edited)


def test_a_last_digit_edit_of_a_tuned_gain_fails_the_check(tmp_path, monkeypatch):
    """One tuned gain's last printed digit changed in agents/gains/tuned.json: its digest as an
    output of the tuning entry no longer matches (a change of 1e-16 no closed loop can see)."""
    gains = "agents/gains/tuned.json"
    entry = {"command": "c", "components": {},
             "outputs": {gains: MANIFEST["tuning-clean"]["outputs"][gains]}}
    (tmp_path / "agents" / "gains").mkdir(parents=True)
    shutil.copy(ROOT / gains, tmp_path / gains)
    monkeypatch.setattr(provenance, "ROOT", tmp_path)
    assert provenance.check("tuning-clean", entry) == []
    text = (tmp_path / gains).read_text(encoding="utf-8")
    value = repr(json.loads(text)["controllers"]["pid"]["kp"][0])
    at = text.index(value, text.index('"controllers"')) + len(value) - 1
    edited = text[:at] + str((int(text[at]) + 1) % 10) + text[at + 1:]
    (tmp_path / gains).write_text(edited, encoding="utf-8")
    assert provenance.check("tuning-clean", entry) == [
        f"tuning-clean: {gains} was edited after it was generated; regenerate with: c"]


def test_a_tolerance_comes_from_the_measured_spread():
    settings = ("numpy-baseline", "start-1ulp")
    tolerance = provenance._tolerance
    assert tolerance(list(zip(settings, ([0.0], [1e-12])))) == {"rtol": 1e-7, "spread": 1e-12}
    assert tolerance(list(zip(settings, ([3e-9], [1e-8])))) == {"rtol": 1e-6, "spread": 1e-8}
    assert tolerance(list(zip(settings, ([0.0], [2e-6])))) == {
        "unchecked": "spread 2.0e-06 under start-1ulp"}
    assert tolerance(list(zip(settings, ([0.0], None)))) == {
        "unchecked": "its structure moved under start-1ulp"}


def test_every_behavioural_component_keeps_most_of_its_probes_checked():
    """Chaotic probe episodes are left unchecked, but no fingerprint is left without teeth."""
    for name, entry in MANIFEST.items():
        for component, record in entry["components"].items():
            if fingerprints.is_behavioural(component):
                checked = [p for p in record["parts"] if "unchecked" not in p]
                assert len(checked) >= 0.5 * len(record["parts"]), (name, component)
                # 100 times the spread, both rounded to three digits
                assert all(p["rtol"] >= 0.99 * provenance.SAFETY * p["spread"] for p in checked)


@pytest.mark.slow
def test_the_shipped_results_hold_on_an_emulated_other_machine():
    """The whole check in a child process with numpy's SIMD dispatch off, numba compiling
    for a generic x86-64, OpenBLAS's Sandy Bridge kernels, torch's default capability, numpy's
    transcendental functions one ulp off at random and every probe started two ulps away: a
    noise and a start the tolerances were not measured with."""
    result = machine_spread.check_under("held-out")
    here = machine_spread.arithmetic()
    assert result["arithmetic"]["numpy"].endswith("(baseline only)")
    assert result["arithmetic"]["numba"].endswith("(generic)")
    assert "Sandybridge" in result["arithmetic"]["blas"]
    assert result["arithmetic"] != here
    assert result["problems"] == []


def test_the_spread_table_of_the_docs_is_the_manifests():
    block = provenance.block_text(ROOT / "docs" / "provenance.md", "provenance-spread")
    assert machine_spread.spread_table(
        {k: v for k, v in MANIFEST.items() if k != "provenance-spread"}) in block
