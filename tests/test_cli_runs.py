"""``puma-eval`` runs that lose nothing: the --out claim, interrupts and --resume, Dask, and
bad values refused before anything runs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from importlib.util import find_spec
from pathlib import Path

import pytest

from evaluate.cli import eval_compile, puma_eval

ROOT = Path(__file__).resolve().parent.parent
QUICK = ["--controllers", "pid,ctc", "--duration", "0.2", "--quiet", "--no-figures"]


def _usage_error(capsys, *args: str) -> str:
    with pytest.raises(SystemExit) as stop:
        puma_eval.main(list(args))
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1].startswith("puma-eval: error:")
    return err


@pytest.mark.parametrize("args, message", [
    (["--seed", "-1"], "--seed must be >= 0"),
    (["--duration", "inf"], "--duration must be a positive, finite"),
    (["--duration", "nan"], "--duration must be a positive, finite"),
    (["--controllers", ","], "names no controller"),
    (["--episodes", "10000000"], "--episodes must lie in [1, 1000000]"),
    (["--resume"], "--resume and --overwrite need --out"),
    (["--executor", "dask"], "--executor dask needs --scheduler"),
    (["--scheduler", "tcp://x:1"], "--scheduler goes with --executor dask"),
])
def test_bad_values_are_one_line_usage_errors(capsys, args, message):
    assert message in _usage_error(capsys, *args)


def test_more_workers_than_cores_warns(capsys):
    puma_eval.main(["--controllers", "pid", "--duration", "0.05", "--workers",
              str((os.cpu_count() or 1) + 1)])
    assert "exceeds the" in capsys.readouterr().err


def test_out_is_claimed_before_any_episode_runs(capsys, tmp_path):
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    assert "is a file" in _usage_error(capsys, *QUICK, "--out", str(a_file))
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    assert "holds no puma-eval run" in _usage_error(capsys, *QUICK, "--out", str(foreign))
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        assert "is not writable" in _usage_error(capsys, *QUICK, "--out", str(locked))
    out = tmp_path / "run"
    assert puma_eval.main([*QUICK, "--out", str(out)]) == 0
    first = json.loads((out / "table.json").read_text())
    assert "holds another run" in _usage_error(capsys, *QUICK, "--out", str(out))
    assert "different run" in _usage_error(capsys, *QUICK, "--seed", "3", "--out", str(out),
                                           "--resume")
    assert puma_eval.main([*QUICK, "--seed", "3", "--out", str(out), "--overwrite"]) == 0
    assert json.loads((out / "table.json").read_text()) != first
    assert puma_eval.main([*QUICK, "--overwrite", "--out", str(foreign)]) == 0
    assert (foreign / "notes.txt").read_text() == "mine"  # not ours: left alone
    assert not list(out.rglob(".tmp-*"))  # every file renamed into place


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_study_writes_what_it_has_and_resume_finishes_it(tmp_path, sig, code,
                                                                      capsys):
    out = tmp_path / "study"
    study = ["--controllers", "pid,ctc", "--episodes", "12", "--duration", "2", "--format",
             "json"]
    command = [sys.executable, "-m", "evaluate", *study, "--workers", "2", "--out", str(out)]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    journal = out / "episodes.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and (not journal.exists()
                                           or len(journal.read_text().splitlines()) < 4):
        time.sleep(0.1)
    sent = time.monotonic()
    os.killpg(process.pid, sig)
    stdout, stderr = process.communicate(timeout=120)
    assert time.monotonic() - sent < 5  # the tables and the record, no figures
    assert process.returncode == code, stderr
    assert "Traceback" not in stderr and f"interrupted by {sig.name}" in stderr
    done = len(journal.read_text().splitlines())
    assert 4 <= done < 24
    partial = json.loads((out / "table.json").read_text())
    assert partial["interrupted"] == f"after {done} of 24 episodes"
    assert json.loads((out / "record.json").read_text())["interrupted"] == partial["interrupted"]
    assert not (out / "figures").exists()
    orphans = subprocess.run(["pgrep", "-g", str(process.pid)], capture_output=True, text=True)
    assert orphans.stdout.strip() == ""
    if sig != signal.SIGINT:
        return  # resuming is the same after either signal: checked once
    resumed = subprocess.run([*command, "--resume"], cwd=ROOT, capture_output=True, text=True,
                             timeout=600, check=True)
    # the same study uninterrupted, in this process (the table is the same on any number of
    # workers: test_runner.py)
    capsys.readouterr()
    assert puma_eval.main([*study, "--quiet", "--out", str(tmp_path / "whole")]) == 0
    assert json.loads(resumed.stdout) == json.loads(capsys.readouterr().out)
    assert len(journal.read_text().splitlines()) == 24


def test_dask_local_cluster_gives_the_local_table(capsys):
    pytest.importorskip("distributed")
    args = ["--controllers", "pid,aft2ftsmc", "--episodes", "4", "--duration", "0.3",
            "--format", "json", "--quiet"]
    puma_eval.main(args)
    local = json.loads(capsys.readouterr().out)
    puma_eval.main([*args, "--executor", "dask-local", "--workers", "2"])
    assert json.loads(capsys.readouterr().out) == local


@pytest.mark.parametrize("kind", ["dask-local", "dask"])
def test_a_dask_executor_without_dask_is_a_usage_error_naming_it(capsys, monkeypatch, kind):
    monkeypatch.setattr("importlib.util.find_spec",
                        lambda name, *a: None if name == "distributed" else find_spec(name, *a))
    extra = ["--scheduler", "tcp://x:1"] if kind == "dask" else []
    err = _usage_error(capsys, *QUICK, "--executor", kind, *extra)
    assert f'--executor {kind} needs Dask distributed: pip install -e ".[dist]"' in err


def test_the_caption_names_the_gain_set_and_its_file(capsys, tmp_path):
    own = tmp_path / "mine.json"
    own.write_text(json.dumps({"controllers": {"pid": {}}}))
    for gains, caption in ((None, "gains default)"),
                           ("tuned", "gains tuned from agents/gains/tuned.json)"),
                           (str(own), f"gains {own})")):
        puma_eval.main([*QUICK, "--controllers", "pid", *(["--gains", gains] if gains else [])])
        assert caption in capsys.readouterr().out.splitlines()[0]
    puma_eval.main([*QUICK, "--controllers", "pid", "--set", "pid.kd=7"])
    assert "gains default --set pid.kd=7)" in capsys.readouterr().out.splitlines()[0]


def test_without_numba_one_warning_line_says_how_much_slower(monkeypatch):
    from io import StringIO

    from puma_env.plant import jit

    monkeypatch.setattr(jit, "NUMBA_AVAILABLE", False)
    say = StringIO()
    with eval_compile.compile_notice(say):
        pass
    assert say.getvalue().splitlines() == [
        f"puma-eval: warning: numba is not installed, so the simulator runs as plain numpy, "
        f"about {eval_compile.NUMPY_SLOWDOWN}x slower (pip install numba)"]
