"""puma-eval in-process: the formats, --out, Monte Carlo with workers, reproducibility, the
reporting of diverged and failing controllers, SAC skipping and argument errors.

Runs use a 1 s custom scenario JSON (faults at 0.4 and 0.6 s) or 1.5 s randomized scenarios,
with the test policies of test_harness (so they do not depend on the controllers of agents);
one smoke test runs the registered default controllers on a 0.3 s paper scenario.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import PD

import agents
import puma_env
from evaluate.cli import eval_compile, eval_options, puma_eval
from evaluate.reporting.figures import FIGURE_FILES
from evaluate.reporting.style import EXTRA_COLOURS, colours
from evaluate.running.trajectory import Trajectory
from evaluate.scoring.metrics import METRICS
from puma_env.episodes import scenarios
from puma_env.plant import jit
from puma_env.plant.faults import BiasFault

ALL_TEST_POLICIES = "test-pd,test-unstable,test-raising"
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture
def scenario_file(tmp_path):
    scenario = puma_env.paper().replace(
        name="one-second", duration=1.0, t_final=1.0,
        faults=(BiasFault(joint=1, onset=0.4, magnitude=150.0),
                BiasFault(joint=3, onset=0.6, magnitude=230.0)))
    path = tmp_path / "one_second.json"
    scenario.to_json(path)
    return str(path)


def run_cli(capsys, *args):
    assert puma_eval.main([*args, "--quiet"]) == 0
    return capsys.readouterr()


def test_json_output_has_every_controller_metric_joint_and_reports_failures(
        capsys, test_policies, scenario_file):
    out = run_cli(capsys, "--scenario", scenario_file, "--controllers", ALL_TEST_POLICIES,
                  "--format", "json", "--metrics", "all").out
    data = json.loads(out)
    assert data["scenario"] == "one-second" and data["seed"] == 0
    rows = {c["name"]: c for c in data["controllers"]}
    assert list(rows) == ["test-pd", "test-unstable", "test-raising"]
    assert rows["test-pd"]["status"] == "ok"
    assert rows["test-unstable"]["status"].startswith("diverged at t = ")
    assert rows["test-raising"]["status"] == (
        "failed at t = 0.099 s: RuntimeError: gain table exhausted")
    for row in rows.values():
        assert set(row["metrics"]) == set(METRICS)
        for cells in row["metrics"].values():
            assert [c["joint"] for c in cells] == [1, 2, 3]
            assert all(math.isfinite(c["mean"]) and math.isfinite(c["std"]) for c in cells)
    # The completed run ranks first whatever the truncated runs' smaller integrals.
    assert all(c["rank"] == 1 and c["best"] for cells in rows["test-pd"]["metrics"].values()
               for c in cells)


@pytest.mark.parametrize("fmt", ["markdown", "csv", "latex"])
def test_other_formats_print_the_table(capsys, test_policies, scenario_file, fmt):
    out = run_cli(capsys, "--scenario", scenario_file, "--controllers", "test-pd,test-unstable",
                  "--format", fmt).out
    assert not re.search(r"\b(nan|inf)\b", out, re.IGNORECASE)
    marker = {"markdown": "| Controller |", "csv": "controller,label,status",
              "latex": r"\begin{tabular}"}[fmt]
    assert marker in out
    if fmt == "latex":
        assert out.splitlines()[0] == r"% needs \usepackage{booktabs} in the preamble"


def test_same_seed_same_output_bit_for_bit(capsys, test_policies, scenario_file):
    args = ("--scenario", scenario_file, "--controllers", "test-pd", "--format", "json",
            "--metrics", "all", "--seed", "3")
    assert run_cli(capsys, *args).out == run_cli(capsys, *args).out


def test_out_writes_tables_trajectories_figures_and_record(capsys, test_policies,
                                                           scenario_file, tmp_path):
    out_dir = tmp_path / "results"
    assert puma_eval.main(["--scenario", scenario_file, "--controllers", "test-pd,test-unstable",
                     "--out", str(out_dir), "--compare-paper"]) == 0
    captured = capsys.readouterr()
    printed = captured.out
    assert "Ref. [38]" in printed and "Not comparable: this run is scenario 'one-second'" in (
        out_dir / "compare_paper.md").read_text()
    for name in ("table.md", "table.csv", "table.json", "table.tex", "table.mat",
                 "record.json", "compare_paper.md", "trajectories/test-pd.mat",
                 "trajectories/test-unstable.mat"):
        assert (out_dir / name).is_file(), name
    # The progress bar counts every file written after the study, and names the last one;
    # the claim (run.json), the journal (episodes.jsonl), the lock and the manifest of the
    # files written were written before and during it.
    assert len((out_dir / "episodes.jsonl").read_text().splitlines()) == 2
    assert json.loads((out_dir / "run.json").read_text())["episodes"] == 2
    written = sum(1 for path in out_dir.rglob("*") if path.is_file()
                  and path.name not in ("run.json", "episodes.jsonl", ".puma-eval.lock",
                                        "written.json"))
    bar = captured.err.replace("\r", "\n").splitlines()
    assert any(re.search(rf"writing --out: 100%.* {written}/{written} .*record\.json", line)
               for line in bar)
    assert (out_dir / "table.md").read_text() in printed
    assert sorted(p.name for p in (out_dir / "figures").iterdir()) == sorted(FIGURE_FILES)
    trajectory = Trajectory.load(out_dir / "trajectories" / "test-unstable.npz")
    assert trajectory.status == "diverged" and trajectory.scenario["name"] == "one-second"
    record = json.loads((out_dir / "record.json").read_text())
    assert record["command"].startswith("puma-eval --scenario ")
    assert record["seed"] == 0 and record["episodes"] == 1
    assert {"numpy", "gymnasium", "python"} <= set(record["versions"])
    assert record["controllers"][0]["config"]["gains"] == {"kp": 2000.0, "kd": 100.0}
    assert record["scenarios"][0]["scenario"]["faults"][1]["onset"] == 0.6
    assert [r["status"] for r in record["results"]] == ["ok", "diverged"]
    assert set(record["results"][0]["metrics"]) >= set(METRICS)


def test_no_figures_with_out(capsys, test_policies, scenario_file, tmp_path):
    run_cli(capsys, "--scenario", scenario_file, "--controllers", "test-pd",
            "--out", str(tmp_path / "r"), "--no-figures")
    assert not (tmp_path / "r" / "figures").exists()


def test_monte_carlo_with_two_workers_matches_one(capsys, test_policies, tmp_path):
    args = ("--episodes", "2", "--duration", "1.5", "--controllers", "test-pd,test-unstable",
            "--format", "json", "--seed", "11")
    one = run_cli(capsys, *args, "--workers", "1").out
    two = run_cli(capsys, *args, "--workers", "2", "--out", str(tmp_path / "mc")).out
    assert one == two
    data = json.loads(two)
    assert data["scenario"] == "randomized" and data["episodes"] == 2
    pd, unstable = data["controllers"]
    assert pd["n_episodes"] == 2 and pd["status"] == "2/2 ok"
    assert unstable["n_diverged"] == 2 and all(c["partial"] for c in unstable["metrics"]["iae"])
    assert pd["metrics"]["iae"][0]["std"] > 0.0
    record = json.loads((tmp_path / "mc" / "record.json").read_text())
    assert record["monte_carlo"] and [s["scenario"]["name"] for s in record["scenarios"]] == [
        "randomized-0", "randomized-1"]
    assert record["scenarios"][0]["scenario"]["duration"] == 1.5
    assert [p.name for p in (tmp_path / "mc" / "figures").iterdir()] == ["fig8_indices.png"]
    assert not (tmp_path / "mc" / "trajectories").exists()


def test_markdown_monte_carlo_shows_mean_interval_and_tests(capsys, test_policies):
    out = run_cli(capsys, "--episodes", "2", "--duration", "0.5", "--controllers",
                  "test-pd,test-unstable").out
    assert "mean [95 % CI] over episodes" in out and "bootstrap confidence interval" in out
    number = r"[0-9.e+-]+"
    assert re.search(rf"\| test-pd \| \*\*{number}\*\* \[{number}, {number}\] \|", out)
    assert re.search(rf"\| test-unstable \| {number}† \|", out)  # no interval: no completed run
    assert "| Friedman p | n/a | n/a |" in out
    assert "- Friedman test, every column: needs at least 3 controllers, got 2" in out
    assert "ep 0: diverged at t = " in out


#: The table's rows by default: the paper's baselines, its controller, then the other shipped
#: laws (DOB, CTC+FF); no ablation.
SHIPPED_LAWS = ["ctc", "pid", "pid_smc", "nftsmc", "aft2ftsmc", "dob", "ctc_ff"]


def test_default_controllers_are_every_shipped_law_but_the_ablation():
    assert eval_options.default_controllers() == SHIPPED_LAWS


def test_registered_default_controllers_smoke(capsys):
    """Every default controller and the shipped SAC model on 0.3 s of the paper's scenario."""
    data = json.loads(run_cli(capsys, "--duration", "0.3", "--format", "json").out)
    assert [c["name"] for c in data["controllers"]] == [*SHIPPED_LAWS, "sac"]
    for row in data["controllers"]:
        assert row["status"] == "ok"
        assert all(math.isfinite(c["mean"]) for cells in row["metrics"].values()
                   for c in cells)


class Labelled(PD):
    """A user's controller that names its label and colour."""

    name = "labelled"
    label = "My PD"
    color = "tab:olive"


class Ablated(PD):
    """A user's ablation: run only when named."""

    name = "ablated"
    group = "ablation"


def test_a_users_controller_brings_its_label_colour_and_group(capsys, monkeypatch,
                                                              scenario_file):
    for factory in (Labelled, PD, Ablated):
        monkeypatch.setitem(agents.registry._REGISTRY, factory.name, factory)
    # no ablation
    assert eval_options.default_controllers() == [*SHIPPED_LAWS, "labelled", "test-pd"]
    data = json.loads(run_cli(capsys, "--scenario", scenario_file, "--controllers",
                              "labelled,test-pd,ablated", "--format", "json").out)
    assert [c["label"] for c in data["controllers"]] == ["My PD", "test-pd", "ablated"]
    assert colours(["labelled", "test-pd", "pid", "ablated"]) == {
        "labelled": "tab:olive", "test-pd": EXTRA_COLOURS[0], "pid": "tab:green",
        "ablated": EXTRA_COLOURS[1]}


def test_a_missing_sac_model_asked_for_is_a_usage_error_naming_the_model(
        capsys, test_policies, scenario_file, tmp_path):
    missing = tmp_path / "missing.zip"
    for args in (["--sac-model", str(missing)], ["--quiet", "--sac-model", str(missing)],
                 ["--controllers", "sac,test-pd", "--sac-model", str(missing)]):
        with pytest.raises(SystemExit) as exc:
            puma_eval.main(["--scenario", scenario_file, "--controllers", "test-pd", *args])
        error = capsys.readouterr().err.splitlines()[-1]
        assert exc.value.code == 2 and error == (
            f"puma-eval: error: SAC cannot be evaluated: FileNotFoundError: no learned model "
            f"{missing} (nor its exported actor missing.actor.npz)")


def test_a_shipped_sac_model_that_does_not_load_is_skipped_with_the_reason(
        capsys, monkeypatch, tmp_path):
    broken = tmp_path / "sac_puma.zip"
    broken.write_bytes(b"not a model")
    monkeypatch.setattr(eval_options, "DEFAULT_MODEL_PATH", broken)
    assert puma_eval.main(["--duration", "0.05", "--format", "json"]) == 0
    captured = capsys.readouterr()
    assert "puma-eval: SAC skipped: FileNotFoundError: no metadata " in captured.err
    assert [c["name"] for c in json.loads(captured.out)["controllers"]] == SHIPPED_LAWS


def test_controllers_run_in_the_order_given(capsys, test_policies, scenario_file):
    data = json.loads(run_cli(capsys, "--scenario", scenario_file, "--controllers",
                              "sac,test-pd,test-unstable", "--format", "json").out)
    assert [c["name"] for c in data["controllers"]] == ["sac", "test-pd", "test-unstable"]


def test_the_rank_sentence_on_aft2ftsmc_only_when_it_ran(capsys, test_policies):
    without = run_cli(capsys, "--duration", "0.1", "--controllers", "test-pd,pid").out
    with_it = run_cli(capsys, "--duration", "0.1", "--controllers", "test-pd,aft2ftsmc").out
    assert "AFT2FTSMC" not in without
    assert "AFT2FTSMC is best in " in with_it and "; mean rank " in with_it


@pytest.mark.parametrize("args, warning", [
    (["--scenario", "nominal", "--duration", "1"], "scenario 'nominal', 1 s, no faults"),
    (["--duration", "2.5"], "scenario 'paper', 2.5 s, 2 faults"),
    (["--episodes", "2", "--duration", "0.2"], "a Monte Carlo study of 2 randomized scenarios"),
])
def test_compare_paper_warns_when_the_run_is_not_the_papers_scenario(capsys, test_policies,
                                                                    args, warning):
    out = run_cli(capsys, *args, "--controllers", "test-pd", "--compare-paper").out
    assert f"**Not comparable: this run is {warning}, not the paper's scenario**" in out
    assert "Ref. [38]" in out


@pytest.mark.parametrize("name", ["paper", "paper-literal"])
def test_the_papers_scenarios_compare_without_a_warning(name):
    assert puma_eval._unlike_paper([(scenarios.get(name), 0)], monte_carlo=False) is None


def test_compile_notice_says_one_line_when_numba_compiles_and_nothing_otherwise():
    numba = pytest.importorskip("numba")
    if not jit.NUMBA_AVAILABLE:
        pytest.skip("numba is disabled")
    said = io.StringIO()
    with eval_compile.compile_notice(said):
        first, second = numba.njit(lambda x: x + 1), numba.njit(lambda x: x * 2)
        assert first(1) == 2 and second(2) == 4
    lines = said.getvalue().splitlines()
    assert lines[0] == "puma-eval: compiling numba kernels (first run only)..."
    assert len(lines) == 2 and re.fullmatch(r"puma-eval: compiled in \d+ s; .*", lines[1])
    with eval_compile.compile_notice(said := io.StringIO()):
        assert first(2) == 3  # compiled already: nothing to say
    assert said.getvalue() == ""


def _warm_cache_without(target: Path, left_out: str) -> None:
    """Copy this checkout's numba cache to ``target``, laid out as ``NUMBA_CACHE_DIR=target``
    reads it, without the kernels whose file names contain ``left_out``: a cache that lacks
    one controller, as after an upgrade of that controller alone. (numba's own
    ``get_suitable_cache_subpath`` names the folders; should a numba release lay the cache out
    otherwise, the first run below compiles everything, slower but the same test.)"""
    from numba.core.caching import _CacheLocator

    own = os.environ.get("NUMBA_CACHE_DIR")
    if own is not None:
        shutil.copytree(own, target, ignore=lambda _, names: [n for n in names if left_out in n])
        return
    folders = {index.parent for package in ("agents", "evaluate", "puma_env")
               for index in (ROOT / package).rglob("__pycache__/*.nbi")}
    for folder in folders:
        copy = target / _CacheLocator.get_suitable_cache_subpath(str(folder.parent / "any.py"))
        copy.mkdir(parents=True)
        for entry in folder.glob("*.nb[ic]"):
            if left_out not in entry.name:
                shutil.copy2(entry, copy / entry.name)


def test_a_first_run_says_numba_is_compiling_and_the_next_does_not(tmp_path):
    """The first run with a cache that lacks PID's law compiles it and says so first; the
    second loads it and says nothing. (The notice itself, on any compilation, is the test
    above; an empty cache would cost 40 s of compiling the same notice.)"""
    if not jit.NUMBA_AVAILABLE:
        pytest.skip("numba is disabled")
    cache = tmp_path / "numba"
    _warm_cache_without(cache, left_out="pid_law")
    assert not [f for f in cache.rglob("*pid_law*")]
    command = [sys.executable, "-m", "evaluate", "--controllers", "pid", "--duration", "0.01",
               "--format", "json"]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    first, second = (subprocess.run(command, cwd=ROOT, env=env, capture_output=True,
                                    text=True, timeout=600, check=True) for _ in range(2))
    notice = "puma-eval: compiling numba kernels (first run only)..."
    assert notice in first.stderr
    assert first.stderr.index(notice) < first.stderr.index("simulated episode-seconds")
    assert "compiling" not in second.stderr and "simulated episode-seconds" in second.stderr
    assert list(cache.rglob("*pid_law*.nbi"))  # the first run wrote what it compiled


@pytest.mark.parametrize("args, message", [
    (["--figures"], "--figures needs --out"),
    (["--episodes", "2", "--scenario", "paper"], "leave out --scenario"),
    (["--controllers", "nope"], "unknown controller"),
    (["--scenario", "randomized"], "use --episodes"),
    (["--metrics", "iae,xyz"], "--metrics"),
    (["--workers", "0"], "--workers must be >= 1"),
])
def test_argument_errors(capsys, args, message):
    with pytest.raises(SystemExit) as exc:
        puma_eval.main(args)
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_python_dash_m_evaluate_help():
    result = subprocess.run([sys.executable, "-m", "evaluate", "--help"], capture_output=True,
                            text=True, check=True)
    assert "--compare-paper" in result.stdout and "--episodes" in result.stdout


def test_duration_shortens_the_named_scenario(capsys, test_policies):
    data = json.loads(run_cli(capsys, "--duration", "2.5", "--controllers", "test-pd",
                              "--format", "json").out)
    assert data["scenario"] == "paper" and data["controllers"][0]["status"] == "ok"
    assert np.isfinite(data["controllers"][0]["metrics"]["isv"][0]["mean"])


PLUGIN = '''
import numpy as np
import agents
from agents.controller import Controller
from agents.gains import Gains
from agents.registry import register
from dataclasses import dataclass
from puma_env.envs.observation import split_observation


@dataclass(frozen=True)
class PluginGains(Gains):
    kp: tuple = (2000.0, 2000.0, 2000.0)
    kd: tuple = (100.0, 100.0, 100.0)


@register("plugin-pd")
class PluginPD(Controller):
    name = "plugin-pd"
    gains_class = PluginGains

    def act(self, obs):
        p = split_observation(obs)
        return (self.model.gravity(p.q) + np.multiply(self.gains.kp, p.error)
                + np.multiply(self.gains.kd, p.error_rate))
'''


def test_import_option_registers_a_users_controller_from_a_file(capsys, tmp_path):
    plugin = tmp_path / "my_controller.py"
    plugin.write_text(PLUGIN)
    data = json.loads(run_cli(capsys, "--import", str(plugin), "--controllers",
                              "plugin-pd,pid", "--duration", "0.3", "--format", "json").out)
    assert [c["name"] for c in data["controllers"]] == ["plugin-pd", "pid"]
    assert all(row["status"] == "ok" for row in data["controllers"])


def test_import_option_reports_a_broken_module(capsys):
    with pytest.raises(SystemExit):
        puma_eval.main(["--import", "no_such_module_here"])
    assert "--import no_such_module_here: ModuleNotFoundError" in capsys.readouterr().err


@pytest.mark.parametrize("signum, status", [(2, 130), (15, 143)])
def test_an_interrupt_while_compiling_exits_with_its_status_and_no_traceback(
        capsys, monkeypatch, tmp_path, signum, status):
    """SIGINT or SIGTERM during the compile probe (before the study and its --out begin):
    the exit status of the signal and a one-line message, as at any other moment."""
    from evaluate.running.workers import StudyInterrupted

    def interrupted(*args, **kwargs):
        raise StudyInterrupted(signum, [None])

    monkeypatch.setattr(puma_eval, "compile_kernels", interrupted)
    for argv in (["--duration", "0.1", "--out", str(tmp_path / "table")],
                 ["--suite", "ftc-v1", "--duration", "0.05", "--controllers", "pid"]):
        assert puma_eval.main(argv) == status
        assert capsys.readouterr().err.strip() == "puma-eval: interrupted before the study started"
    assert not (tmp_path / "table").exists()
