"""Run (or continue) an RL study of docs/rl.md and write its results: the runs, their suite
scores, the tables between the study's markers in docs/rl.md and its learning-curve figure.

Two studies (:data:`evaluate.studies.learning_designs.STUDIES`): ``ftc-v1``, the first, small one on
the ideal plant (``<!-- rl-study:begin -->``), and ``ftc-v2``, PPO at a million decisions on
the real arm (``<!-- rl-study-v2:begin -->``), whose PPO hyperparameters come first from one
pass over two candidates on validation (``docs/results/rl-v2/hyperparameters.json``) and whose
SAC runs follow the PPO runs, on the configuration most promising on validation
(``docs/results/rl-v2/sac-choice.json``).

The runs live in ``docs/results/<rl or rl-v2>/runs/<configuration>/seed-<k>/`` (a finished
run keeps its result, validation log, selected model's metadata and numpy actor, and those
of its milestones; its checkpoints are deleted), so a later session continues the study where
this one stopped and never redoes a finished run. Usage, from the repository root::

    python tools/update_rl_study.py                      # ftc-v1: train what is missing, write
    python tools/update_rl_study.py --study ftc-v2 --workers 2   # two runs at a time (Dask)
    python tools/update_rl_study.py --study ftc-v2 --train-only  # train, write nothing else
    python tools/update_rl_study.py --finished-only      # score and write the finished runs only
    python tools/update_rl_study.py --finished-only --ship   # and ship the validation-chosen run
    python tools/update_rl_study.py --figure-only        # redraw the figure from study.json

``--ship`` copies the run chosen on validation alone (:func:`evaluate.studies.learning.
shipped_choice`) into ``agents/models/`` as a registered policy (its numpy actor and its
metadata, with ``register_as``), which the leaderboard then scores beside the classical laws.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # this checkout's packages, whatever else is installed

from evaluate.reporting.learning import (curves_figure, hyperparameter_markdown,  # noqa: E402
                                         profiles_figure, study_markdown)
from evaluate.reporting.style import DPI  # noqa: E402
from evaluate.running.executors import open_executor  # noqa: E402
from evaluate.running.journal import machine  # noqa: E402
from evaluate.studies import (fingerprints, learning, learning_designs,  # noqa: E402
                              provenance)
from evaluate.studies.training import (TrainingConfig, TrainingInterrupted,  # noqa: E402
                                       run_directory)

MODELS = ROOT / "agents" / "models"
LABELS = {"sac": "SAC", "ppo": "PPO", "td3": "TD3", "pid_smc": "PID-SMC", "ctc": "CTC",
          "pid": "PID", "nftsmc": "NFTSMC", "aft2ftsmc": "AFT2FTSMC"}
DOC = ROOT / "docs" / "rl.md"


@dataclass(frozen=True)
class StudyFiles:
    """Where a study keeps its runs and writes its results."""

    runs: Path
    kept: Path
    figure: Path
    block: str
    hyperparameters: Path | None = None
    profiles: Path | None = None


FILES = {"ftc-v1": StudyFiles(ROOT / "docs/results/rl/runs", ROOT / "docs/results/rl/study.json",
                              ROOT / "docs/figures/rl_learning_curves.png", "rl-study"),
         "ftc-v2": StudyFiles(ROOT / "docs/results/rl-v2/runs",
                              ROOT / "docs/results/rl-v2/study.json",
                              ROOT / "docs/figures/rl_v2_learning_curves.png", "rl-study-v2",
                              ROOT / "docs/results/rl-v2/hyperparameters",
                              ROOT / "docs/figures/rl_v2_profiles.png")}


def finished_results(design: learning_designs.StudyDesign, files: StudyFiles) -> list[dict]:
    """The results of the study's runs that have finished, in the study's order."""
    results = []
    for config in learning_designs.configurations(design):
        path = run_directory(files.runs, config) / "result.json"
        if path.is_file():
            results.append(json.loads(path.read_text()))
    return results


def with_sac(design: learning_designs.StudyDesign, files: StudyFiles, executor: Any, *,
             train: bool) -> learning_designs.StudyDesign:
    """The design with its SAC runs, once every PPO run has finished: on the PPO configuration
    most promising on validation (chosen once, kept in ``sac-choice.json`` beside the runs),
    trained when ``train``. Unchanged for a study without SAC (ftc-v1 has its own)."""
    if files.hyperparameters is None:
        return design
    path = files.runs.parent / "sac-choice.json"
    if not path.is_file():
        results = finished_results(design, files)
        if len(results) < len(learning_designs.configurations(design)):
            print(f"update_rl_study: {len(results)} of "
                  f"{len(learning_designs.configurations(design))} PPO runs finished; SAC "
                  f"starts when all have", file=sys.stderr)
            return design
        path.write_text(json.dumps(learning.most_promising(results, design), indent=2) + "\n")
    choice = json.loads(path.read_text())
    design = learning_designs.with_sac(design, choice["base"], choice["base_gains"])
    if train:
        learning.run_study(files.runs, design, executor=executor, progress=executor is None)
    return design


def write_block(name: str, content: str) -> None:
    """Replace the block ``<!-- name:begin -->`` ... ``<!-- name:end -->`` of docs/rl.md."""
    text = DOC.read_text()
    new, count = re.subn(rf"<!-- {name}:begin -->.*?<!-- {name}:end -->",
                         lambda _: f"<!-- {name}:begin -->\n{content}<!-- {name}:end -->",
                         text, flags=re.DOTALL)
    if count != 1:
        raise SystemExit(f"{DOC} has no <!-- {name}:begin --> ... :end --> block")
    DOC.write_text(new)


def chosen_design(design: learning_designs.StudyDesign, files: StudyFiles,
                  executor: Any) -> learning_designs.StudyDesign:
    """The design with the hyperparameter pass's choice (running what is missing of it)."""
    if files.hyperparameters is None:
        return design
    summary = learning.hyperparameter_pass(files.hyperparameters, executor=executor,
                                           progress=executor is None)
    files.hyperparameters.with_suffix(".json").write_text(json.dumps(summary, indent=2) + "\n")
    scores = ", ".join(f"{name} {candidate['validation_iqm']:.5g}"
                       for name, candidate in summary["candidates"].items())
    print(f"hyperparameter pass: {summary['chosen']} chosen on validation ({scores})")
    return learning_designs.with_chosen_hyperparameters(design, summary["chosen"])


def ship(result: dict, files: StudyFiles) -> str:
    """Copy a run's selected model into agents/models/ as a registered policy; its name."""
    config = result["config"]
    name = f"rl-{config['algo']}-{config['base'] or 'direct'}"
    label = LABELS[config["algo"]] + (f"+{LABELS.get(config['base'], config['base'])}"
                                      if config["base"] else " (direct)")
    run = run_directory(files.runs, TrainingConfig.from_dict(config))
    metadata = json.loads((run / "selected.json").read_text())
    metadata["register_as"] = {"name": name, "label": label}
    metadata["shipped_from"] = {"run": str(run.relative_to(ROOT)), "seed": config["seed"],
                                "chosen": "the validation-best seed of the configuration with "
                                          "the best validation IQM over seeds"}
    (MODELS / f"{name}.json").write_text(json.dumps(metadata, indent=2) + "\n")
    (MODELS / f"{name}.actor.npz").write_bytes((run / "selected.actor.npz").read_bytes())
    return name


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--study", choices=sorted(learning_designs.STUDIES), default="ftc-v1")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--finished-only", action="store_true")
    parser.add_argument("--train-only", action="store_true")
    parser.add_argument("--ship", action="store_true")
    parser.add_argument("--figure-only", action="store_true")
    args = parser.parse_args(argv)
    design, files = learning_designs.STUDIES[args.study], FILES[args.study]
    if args.figure_only:
        curves_figure(json.loads(files.kept.read_text())["configurations"]).savefig(
            files.figure, dpi=DPI)
        print(f"wrote {files.figure.relative_to(ROOT)} from {files.kept.relative_to(ROOT)}")
        return 0
    kind = "local" if args.workers == 1 else "dask-local"
    with open_executor(kind, None, args.workers, "update_rl_study") as executor:
        if files.hyperparameters is not None and args.finished_only:
            summary = json.loads(files.hyperparameters.with_suffix(".json").read_text())
            design = learning_designs.with_chosen_hyperparameters(design, summary["chosen"])
        else:
            design = chosen_design(design, files, executor)
        try:
            if not args.finished_only:
                learning.run_study(files.runs, design, executor=executor,
                                   progress=executor is None)
            design = with_sac(design, files, executor, train=not args.finished_only)
        except TrainingInterrupted as stop:
            print(f"update_rl_study: {stop}; run again to continue", file=sys.stderr)
            return 128 + stop.signal_number
    if args.train_only:
        return 0
    results = finished_results(design, files)
    if not results:
        raise SystemExit("no finished run to report")
    if args.ship:
        print(f"shipped {ship(dict(learning.shipped_choice(results)), files)} to {MODELS}")
    scores = learning.suite_scores(files.runs, results, design, workers=1)
    analysis = learning.analyse(results, scores, design)
    planned = len(learning_designs.configurations(design))
    files.kept.parent.mkdir(parents=True, exist_ok=True)
    files.kept.write_text(json.dumps({
        "suite": scores["suite"], "suite_checksum": scores["checksum"],
        "budget_decisions": design.budget, "machine": machine(), "runs_finished": len(results),
        "runs_planned": planned, "configurations": analysis}, indent=2) + "\n")
    curves_figure(analysis).savefig(files.figure, dpi=DPI)
    outputs = [files.figure]
    if files.profiles is not None:
        profiles_figure(analysis).savefig(files.profiles, dpi=DPI)
        outputs.append(files.profiles)
    kept = files.kept.relative_to(ROOT)
    command = "python tools/update_rl_study.py" + (
        "" if args.study == "ftc-v1" else f" --study {args.study}")
    block = (f"Generated by `{command}` from [{kept}]({kept.relative_to('docs')}): "
             f"{len(results)} of {planned} planned runs finished, {design.budget:,} "
             f"decisions each, on {machine()}.\n\n" + study_markdown(analysis, design.suite))
    write_block(files.block, block)
    blocks = [f"docs/rl.md#{files.block}"]
    if files.hyperparameters is not None:
        path = files.hyperparameters.with_suffix(".json")
        write_block("rl-hyperparameters", f"Generated by `{command}` into "
                    f"[{path.relative_to(ROOT)}]({path.relative_to(ROOT / 'docs')}).\n\n"
                    + hyperparameter_markdown(json.loads(path.read_text())))
        blocks.append("docs/rl.md#rl-hyperparameters")
        outputs.append(path)
        if (files.runs.parent / "sac-choice.json").is_file():
            outputs.append(files.runs.parent / "sac-choice.json")
    runs = str(files.runs.relative_to(ROOT))
    shipped = sorted(p.stem for p in MODELS.glob("*.json")  # the models this study shipped
                     if json.loads(p.read_text()).get("shipped_from", {}).get(
                         "run", "").startswith(runs + "/"))
    bases = {fingerprints.closed_loop(c["config"]["base"], c["config"]["base_gains"])
             if c["config"]["base"] else fingerprints.closed_loop(*design.best_law)
             for c in analysis.values()}
    provenance.record(
        files.block, command=f"{command} --finished-only",
        components=[*bases, *(fingerprints.closed_loop(json.loads(
            (MODELS / f"{m}.json").read_text())["register_as"]["name"]) for m in shipped),
                    f"suite:{design.suite}", "statistics", "sampler"],
        files=[str(p.relative_to(ROOT)) for p in (files.kept, *outputs)]
        + [f"agents/models/{m}{ext}" for m in shipped for ext in (".json", ".actor.npz")],
        blocks=blocks)
    print(f"wrote {DOC.relative_to(ROOT)}, {kept}, "
          f"{', '.join(str(p.relative_to(ROOT)) for p in outputs)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
