"""puma-train's runs: a tiny run end to end, selection on validation alone, interrupt and
resume, a finished run never redone, and the command line's usage errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from evaluate.cli import puma_train  # noqa: E402
from evaluate.running.dispatch import run_tasks  # noqa: E402
from evaluate.running.episode import EpisodeTask  # noqa: E402
from evaluate.studies.training import (LEARNED_CONTROLLER, TrainingConfig,  # noqa: E402
                                       run_directory, train_run, validation_episodes)

ROOT = Path(__file__).resolve().parent.parent
TINY = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}


def tiny(**changes) -> TrainingConfig:
    fields = dict(algo="ppo", base="pid", base_gains=None, seed=0, timesteps=512, n_envs=4,
                  validation_every=256, validation_count=2, hyperparams=TINY)
    return TrainingConfig(**{**fields, **changes})


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    return out, train_run(tiny(), out)


def test_a_run_validates_at_its_intervals_and_keeps_the_best_model(finished):
    out, result = finished
    log = [json.loads(line) for line in (out / "validation.jsonl").read_text().splitlines()]
    assert [entry["decisions"] for entry in log] == [256, 512]
    assert result["selected_decisions"] == min(log, key=lambda e: e["score"])["decisions"]
    assert result["decisions"] == 512 and result["simulation_steps"] == 512 * 10
    for name in ("selected.zip", "selected.json", "selected.actor.npz", "result.json"):
        assert (out / name).is_file(), name
    assert not (out / "checkpoint.zip").exists()  # a finished run keeps no checkpoint


def test_the_selected_model_scores_on_the_judge_as_its_validation_said(finished):
    out, result = finished
    episodes = validation_episodes(2)
    tasks = [EpisodeTask(LEARNED_CONTROLLER, s, seed=k, episode=i,
                         policy_kwargs={"model_path": str(out / "selected.zip")})
             for i, (s, k) in enumerate(episodes)]
    assert all(r.status in ("ok", "diverged") for r in run_tasks(tasks))
    assert result["validation_score"] == min(e["score"] for e in result["validation"])


def test_a_finished_run_is_returned_as_it_is_and_another_config_refused(finished):
    out, result = finished
    assert train_run(tiny(), out) == result
    with pytest.raises(ValueError, match="another configuration"):
        (out / "result.json").rename(out / "result.moved")
        try:
            train_run(tiny(seed=1), out)
        finally:
            (out / "result.moved").rename(out / "result.json")


def test_run_directories_name_the_configuration_and_seed(tmp_path):
    assert run_directory(tmp_path, tiny(base="pid_smc", base_gains="tuned", seed=3)) == \
        tmp_path / "ppo-pid_smc-tuned" / "seed-3"
    assert run_directory(tmp_path, tiny(base=None)) == tmp_path / "ppo-direct" / "seed-0"


@pytest.mark.parametrize("argv, message", [
    (["--base", "nope", "--out", "x"], "not a registered controller"),
    (["--seeds", "2-", "--out", "x"], "seeds must be like"),
    (["--executor", "dask", "--out", "x"], "needs --scheduler"),
    (["--timesteps", "0", "--out", "x"], "timesteps must be a positive integer"),
])
def test_usage_errors_are_one_line_naming_what_is_wrong(argv, message, capsys):
    with pytest.raises(SystemExit) as stop:
        puma_train.main(argv)
    assert stop.value.code == 2 and message in capsys.readouterr().err


@pytest.mark.slow
def test_sigint_writes_a_checkpoint_and_resume_finishes_the_run(tmp_path):
    """Interrupted after its first validation, the run continues to its budget with --resume."""
    argv = [sys.executable, "-m", "evaluate.cli.puma_train", "--algo", "ppo", "--base", "pid",
            "--base-gains", "default", "--timesteps", "1024", "--n-envs", "4",
            "--validation-every", "256", "--validation-episodes", "2", "--out", str(tmp_path),
            "--quiet"]
    run = tmp_path / "ppo-pid" / "seed-0"
    process = subprocess.Popen(argv, cwd=ROOT, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not (run / "checkpoint.zip").is_file() and time.monotonic() < deadline:
        time.sleep(0.2)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert "continue with --resume" in err and (run / "checkpoint.zip").is_file()
    done = len((run / "validation.jsonl").read_text().splitlines())
    assert 1 <= done < 4
    resumed = subprocess.run(argv + ["--resume"], cwd=ROOT, capture_output=True, text=True,
                             timeout=300, env={**os.environ})
    assert resumed.returncode == 0, resumed.stderr
    result = json.loads((run / "result.json").read_text())
    assert result["decisions"] == 1024
    log = [json.loads(line) for line in (run / "validation.jsonl").read_text().splitlines()]
    assert [e["decisions"] for e in log] == [256 * (k + 1) for k in range(4)]


@pytest.mark.slow
def test_the_seeds_run_as_tasks_on_a_dask_local_cluster(tmp_path, capsys):
    pytest.importorskip("distributed")
    status = puma_train.main(["--algo", "ppo", "--base", "pid", "--base-gains", "default",
                              "--seeds", "0-1", "--timesteps", "1024", "--n-envs", "4",
                              "--validation-every", "1024", "--validation-episodes", "2",
                              "--out", str(tmp_path), "--executor", "dask-local",
                              "--workers", "2", "--quiet"])
    assert status == 0
    table = capsys.readouterr().out
    for seed in (0, 1):
        result = json.loads((tmp_path / "ppo-pid" / f"seed-{seed}" / "result.json").read_text())
        assert result["config"]["seed"] == seed and result["decisions"] == 1024  # a rollout
        assert f"| ppo-pid | {seed} |" in table


def test_an_interrupt_during_a_validation_checkpoints_too(tmp_path, monkeypatch):
    """SIGINT while the judge scores a candidate reaches the run as the judge's
    StudyInterrupted: the run still writes its checkpoint and says how to go on."""
    from evaluate.running.workers import StudyInterrupted
    from evaluate.studies import training

    def interrupted(*args, **kwargs):
        raise StudyInterrupted(signal.SIGINT, [None])

    monkeypatch.setattr(training, "validation_score", interrupted)
    with pytest.raises(training.TrainingInterrupted) as stop:
        train_run(tiny(), tmp_path)
    assert stop.value.signal_number == signal.SIGINT
    assert (tmp_path / "checkpoint.zip").is_file() and not (tmp_path / "result.json").exists()


def test_a_validation_interrupted_is_done_on_resume(tmp_path, monkeypatch):
    """Interrupted while scoring its second candidate (at 512 decisions), the run resumes from
    the checkpoint there and does that validation before anything else: none is missing."""
    from evaluate.running.workers import StudyInterrupted
    from evaluate.studies import training

    calls = []
    real = training.validation_score

    def second_interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise StudyInterrupted(signal.SIGINT, [None])
        return real(*args, **kwargs)

    monkeypatch.setattr(training, "validation_score", second_interrupted)
    config = tiny(timesteps=1024)
    with pytest.raises(training.TrainingInterrupted):
        train_run(config, tmp_path)
    monkeypatch.setattr(training, "validation_score", real)
    result = train_run(config, tmp_path, resume=True)
    assert [e["decisions"] for e in result["validation"]] == [256, 512, 768, 1024]


def test_a_checkpoint_of_other_code_is_refused_and_restart_starts_again(tmp_path, monkeypatch,
                                                                      capsys):
    """A resume across a code change would train one run with two codes: refused, naming the
    way out; --restart discards the unfinished run and trains it from the start, as a study's
    runs do by themselves (learning.continue_run, which says so)."""
    from evaluate.studies import learning
    from evaluate.running.workers import StudyInterrupted
    from evaluate.studies import training

    def interrupted(*args, **kwargs):
        raise StudyInterrupted(signal.SIGINT, [None])

    real = training.validation_score
    monkeypatch.setattr(training, "validation_score", interrupted)
    with pytest.raises(training.TrainingInterrupted):
        train_run(tiny(), tmp_path)
    monkeypatch.setattr(training, "validation_score", real)
    monkeypatch.setattr(training, "training_code", lambda: "f" * 64)
    with pytest.raises(ValueError, match="made by other code.*--restart"):
        train_run(tiny(), tmp_path, resume=True)
    result = learning.continue_run(tiny(), tmp_path)
    assert "made by other code" in capsys.readouterr().err
    assert [e["decisions"] for e in result["validation"]] == [256, 512]
    assert result["code_digest"] == "f" * 64


def test_a_run_held_by_another_process_is_refused(tmp_path):
    from evaluate.running.journal import OutputError, held
    from evaluate.studies.training import TRAINING_LOCK

    with held(tmp_path, TRAINING_LOCK):
        with pytest.raises(OutputError, match="in use by another run"):
            train_run(tiny(), tmp_path)
    assert not (tmp_path / "config.json").exists()  # refused before it wrote anything


def test_milestones_keep_the_model_selected_so_far(tmp_path):
    """A milestone between two validations is validated too; what it keeps is the model
    selected up to it (the learning curve against budget), the last one the run's choice."""
    result = train_run(tiny(timesteps=768, milestones=(128, 768)), tmp_path)
    log = result["validation"]
    assert [e["decisions"] for e in log] == [128, 256, 512, 768]
    assert (tmp_path / "budget-128.json").is_file()
    first = json.loads((tmp_path / "budget-128.json").read_text())
    assert first["training"]["decisions"] == 128
    kept = json.loads((tmp_path / "budget-768.json").read_text())
    assert kept["training"]["decisions"] == result["selected_decisions"]
    assert (tmp_path / "budget-768.actor.npz").read_bytes() == \
        (tmp_path / "selected.actor.npz").read_bytes()
    with pytest.raises(ValueError, match="milestones must be multiples of n_envs"):
        tiny(milestones=(130,))
