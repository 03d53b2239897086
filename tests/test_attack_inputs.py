"""Attacks by input: a tampered or garbled suite file, bad values on the command line, and
scenarios that make no sense (issue 22, "Suite tampering", "Plugins" for the command line,
"Accepted nonsense")."""

from __future__ import annotations

import json

import pytest

from evaluate.cli import puma_eval
from puma_env import suites


@pytest.fixture
def suite_copy(tmp_path, monkeypatch):
    """A copy of the suite data the loader reads instead of the package's."""
    copy = tmp_path / "suite_data"
    copy.mkdir()
    path = copy / "ftc-v1.json"
    path.write_text(suites.data_path("ftc-v1").read_text())
    monkeypatch.setattr(suites, "SUITE_DATA", copy)
    return path


def _usage_error(capsys, *args: str) -> str:
    with pytest.raises(SystemExit) as stop:
        puma_eval.main(list(args))
    assert stop.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("puma-eval: error:") and "Traceback" not in "\n".join(err)
    return err[-1]


def test_an_edited_released_suite_is_refused_even_with_its_digest_recomputed(
        suite_copy, capsys):
    data = json.loads(suite_copy.read_text())
    data["families"][0]["episodes"][0]["seed"] += 1
    suite = suites.Suite.from_dict(data)
    data["sha256"] = suite.checksum()
    suite_copy.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="is not the released suite"):
        suites.load("ftc-v1")
    assert "'ftc-v1'" in _usage_error(capsys, "--suite", "ftc-v1", "--controllers", "pid")


@pytest.mark.parametrize("garble", [lambda t: t[: len(t) // 2], lambda t: "[]",
                                    lambda t: t.replace('"seed":', '"seed":1', 1)],
                         ids=["cut", "wrong-shape", "edited"])
def test_a_garbled_or_edited_suite_file_is_one_line_naming_it(suite_copy, capsys, garble):
    suite_copy.write_text(garble(suite_copy.read_text()))
    line = _usage_error(capsys, "--suite", "ftc-v1", "--controllers", "pid")
    assert "suite 'ftc-v1'" in line and str(suite_copy) in line
