"""Attacks by signal: a kill at any moment, of the parent or of the whole command, leaves no
worker running and no traceback (issue 22, "Orphans", "Early Ctrl-C", "Dask")."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from evaluate.running import executors

ROOT = Path(__file__).resolve().parent.parent


def _group(pgid: int) -> list[str]:
    """The processes of a process group still alive (zombies aside)."""
    listed = subprocess.run(["ps", "-o", "pid=,stat=", "-g", str(pgid)], capture_output=True,
                            text=True, check=False).stdout.split("\n")
    return [line for line in listed if line.strip() and "Z" not in line.split()[-1]]


def test_killing_the_parent_with_sigkill_ends_its_workers(tmp_path):
    """SIGKILL leaves the parent no moment to stop its pool: the workers end on their own."""
    out = tmp_path / "study"
    process = subprocess.Popen(
        [sys.executable, "-m", "evaluate", "--controllers", "pid", "--episodes", "60",
         "--duration", "3", "--workers", "2", "--quiet", "--format", "json", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(_group(process.pid)) < 3:  # parent + 2 workers
        time.sleep(0.1)
    assert len(_group(process.pid)) >= 3
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=10)
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and _group(process.pid):
        time.sleep(0.1)
    left = _group(process.pid)
    if left:
        os.killpg(process.pid, signal.SIGKILL)
    assert left == []


@pytest.mark.parametrize("sig, after, code", [(signal.SIGINT, 0.4, 130),
                                               (signal.SIGTERM, 1.2, 143)])
def test_a_signal_during_startup_is_one_line(sig, after, code):
    """The command's imports take seconds: a signal then ends it as it would later."""
    process = subprocess.Popen([sys.executable, "-m", "evaluate", "--controllers", "pid",
                                "--duration", "0.01", "--quiet"], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(after)
    process.send_signal(sig)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == code, stderr
    assert "Traceback" not in stderr and stderr.strip().splitlines() == [
        "puma-eval: interrupted"], stderr


def test_an_unreachable_scheduler_is_one_line(monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT", 1.0)
    unreachable = executors.open_executor("dask", "tcp://127.0.0.1:1", 1, "puma-eval")
    with pytest.raises(executors.ExecutorError, match="cannot reach the Dask scheduler "
                                                      "tcp://127.0.0.1:1"), unreachable:
        pass


def test_an_interrupted_tuning_leaves_no_trial_running_and_a_rerun_completes_it(
        tmp_path, monkeypatch, capsys):
    """SIGINT in the second round: its trials are failed for a retry, the exit is one line,
    and the rerun reaches the budget of complete trials."""
    optuna = pytest.importorskip("optuna")
    from evaluate.cli import puma_tune
    from evaluate.running import dispatch
    from evaluate.studies.tuning.study import RETRIED, budget, open_storage

    units = []
    run_unit = dispatch._run_unit

    def interrupted_second_round(*args, **kwargs):
        units.append(1)
        if len(units) == 2:
            os.kill(os.getpid(), signal.SIGINT)  # recorded by run_tasks' handler
        return run_unit(*args, **kwargs)

    monkeypatch.setattr(dispatch, "_run_unit", interrupted_second_round)
    command = ["--controllers", "pid", "--seeds", "0", "--trials-per-dimension", "2",
               "--batch-trials", "2", "--train-episodes", "1", "--duration", "0.05",
               "--trials-only", "--quiet", "--out", str(tmp_path)]
    assert puma_tune.main(command) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [("puma-tune: interrupted by SIGINT; the running trials were failed and are "
                    "run again by the same command")]
    study = optuna.load_study(study_name="tuned-s0-pid",
                              storage=open_storage(tmp_path / "studies.journal"))
    states = [t.state.name for t in study.trials]
    assert "RUNNING" not in states and states.count("FAIL") == 2
    assert all(RETRIED in t.user_attrs for t in study.trials if t.state.name == "FAIL")
    monkeypatch.setattr(dispatch, "_run_unit", run_unit)
    assert puma_tune.main(command) == 0
    study = optuna.load_study(study_name="tuned-s0-pid",
                              storage=open_storage(tmp_path / "studies.journal"))
    assert sum(t.state.name == "COMPLETE" for t in study.trials) == budget("pid", 2)


def test_a_running_trial_of_a_dead_worker_is_failed_and_run_again(tmp_path):
    optuna = pytest.importorskip("optuna")
    from evaluate.studies.tuning.study import RETRIED, fail_stale_trials

    study = optuna.create_study()
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True).stdout.strip()
    for pid in (int(dead), os.getpid()):
        trial = study.ask()
        trial.set_user_attr("host", socket.gethostname())
        trial.set_user_attr("pid", pid)
    assert fail_stale_trials(study) == [0]
    assert [t.state.name for t in study.trials] == ["FAIL", "RUNNING"]
    assert f"PID {dead}" in study.trials[0].user_attrs[RETRIED]
