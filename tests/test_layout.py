"""The house's rules, checked on the source: one home and one import path per public name.

A name's *home* is the module that defines it (a ``def``, ``class`` or assignment at its top
level). Every module lists in ``__all__`` only names it defines, and no file of the project
(code, tests, benchmarks, tools, docs, README) imports a project name from a module other than
its home, nor reaches it as ``module.name`` through one: a re-export is a second path.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("puma_env", "agents", "evaluate")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def _defined(tree: ast.Module) -> set[str]:
    """Top-level names a module binds itself (inside ``if``/``try`` blocks too)."""
    names: set[str] = set()
    for node in tree.body:
        nodes = list(ast.walk(node)) if isinstance(node, (ast.If, ast.Try)) else [node]
        for item in nodes:
            if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                names.add(item.name)
            elif isinstance(item, (ast.Assign, ast.AnnAssign, ast.AugAssign)):
                targets = item.targets if isinstance(item, ast.Assign) else [item.target]
                names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
    return names


TREES = {name: ast.parse(path.read_text()) for name, path in MODULES.items()}
DEFINED = {name: _defined(tree) for name, tree in TREES.items()}


def _resolves(module: str, name: str) -> bool:
    return name.startswith("__") or name in DEFINED[module] or f"{module}.{name}" in MODULES


def _source_files() -> Iterator[Path]:
    for pattern in ("puma_env/**/*.py", "agents/**/*.py", "evaluate/**/*.py", "tests/*.py",
                    "benchmarks/*.py", "tools/*.py"):
        yield from sorted(ROOT.glob(pattern))


def _python_blocks(path: Path) -> Iterator[tuple[int, str]]:
    """The Python code of a file: all of a .py file; the ```python blocks of a .md file."""
    text = path.read_text()
    if path.suffix == ".py":
        yield 1, text
        return
    for match in re.finditer(r"^```python\n(.*?)^```", text, re.M | re.S):
        yield text.count("\n", 0, match.start()) + 2, match.group(1)


def _second_paths(path: Path) -> Iterator[str]:
    """Every ``from M import n`` and ``alias.n`` of ``path`` where M holds n but is not its home."""
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    for first_line, code in _python_blocks(path):
        try:
            tree = ast.parse(code)
        except SyntaxError:  # a doc block of shell-like pseudo-code
            continue
        aliases: dict[str, str] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and not node.level and node.module in MODULES:
                for item in node.names:
                    if not _resolves(node.module, item.name):
                        yield (f"{where}:{first_line + node.lineno - 1}: "
                               f"from {node.module} import {item.name}")
                    elif f"{node.module}.{item.name}" in MODULES:
                        aliases[item.asname or item.name] = f"{node.module}.{item.name}"
            elif isinstance(node, ast.Import):
                for item in node.names:
                    if item.name in MODULES:
                        aliases[item.asname or item.name] = item.name
                        for depth in range(1, item.name.count(".") + 1):
                            prefix = item.name.rsplit(".", depth)[0]
                            aliases.setdefault(prefix, prefix)
        for node in ast.walk(tree):
            chain = _dotted(node)
            if chain is None or chain[0] not in aliases:
                continue
            module = aliases[chain[0]]
            for part in chain[1:]:
                if f"{module}.{part}" in MODULES:
                    module = f"{module}.{part}"
                    continue
                if not _resolves(module, part):
                    yield f"{where}:{first_line + node.lineno - 1}: {module}.{part}"
                break


def _dotted(node: ast.AST) -> list[str] | None:
    """``a.b.c`` as ["a", "b", "c"] for the outermost attribute of a chain of names."""
    if not isinstance(node, ast.Attribute):
        return None
    parts = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return None
    return [node.id, *reversed(parts)]


MENTION = re.compile(r"(?<![\w./-])((?:puma_env|agents|evaluate)(?:\.\w+)+)")


def _stale_mentions(path: Path) -> Iterator[str]:
    """Dotted names in prose and docstrings (``evaluate.scoring.cost.episode_cost``) that name no
    module, or a name its module does not define."""
    where = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path.name
    text = path.read_text()
    for match in MENTION.finditer(text):
        parts = match.group(1).split(".")
        module = parts[0]
        for part in parts[1:]:
            if f"{module}.{part}" in MODULES:
                module = f"{module}.{part}"
                continue
            if not _resolves(module, part) and part not in ("py", "md", "json"):
                line = text.count("\n", 0, match.start()) + 1
                yield f"{where}:{line}: {match.group(1)}"
            break


def test_every_module_lists_only_its_own_names_in_all():
    wrong = {}
    for name, tree in TREES.items():
        for node in tree.body:
            if (isinstance(node, ast.Assign) and len(node.targets) == 1
                    and getattr(node.targets[0], "id", None) == "__all__"):
                foreign = [n for n in ast.literal_eval(node.value) if not _resolves(name, n)]
                if foreign:
                    wrong[name] = foreign
    assert wrong == {}


@pytest.mark.parametrize("path", [*_source_files(), *sorted(ROOT.glob("docs/*.md")),
                                  ROOT / "README.md"], ids=lambda p: str(p.relative_to(ROOT)))
def test_no_name_is_reached_through_a_second_path(path):
    assert list(_second_paths(path)) == []


@pytest.mark.parametrize("path", [*_source_files(), *sorted(ROOT.glob("docs/*.md")),
                                  ROOT / "README.md"], ids=lambda p: str(p.relative_to(ROOT)))
def test_every_dotted_name_in_prose_and_docstrings_exists_where_it_says(path):
    assert list(_stale_mentions(path)) == []


def test_the_checks_can_fail(tmp_path):
    """A re-export, a dotted reach through a module and a stale name in prose are reported."""
    reporting = "evaluate.reporting"  # the probe's names, kept out of this file's own prose
    probe = tmp_path / "probe.py"
    probe.write_text(f"from {reporting}.summary import METRICS\n"
                     f"from {reporting} import summary\n"
                     "summary.compare_to_best\n"
                     f"# {reporting}.summary.no_such_name\n")
    assert [line.split(": ", 1)[1] for line in _second_paths(probe)] == [
        f"from {reporting}.summary import METRICS", f"{reporting}.summary.compare_to_best"]
    assert [line.split(": ", 1)[1] for line in _stale_mentions(probe)] == [
        f"{reporting}.summary.no_such_name"]


def test_puma_eval_loads_no_tuning_code_and_no_optimizer():
    """``puma-eval`` scores with :mod:`evaluate.scoring.cost`; the tuning studies and Optuna
    are ``puma-tune``'s alone."""
    code = ("import sys, evaluate.cli.puma_eval\n"
            "print([m for m in sys.modules if m.startswith(('evaluate.studies.tuning', "
            "'evaluate.cli.puma_tune', 'optuna'))])")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True, cwd=ROOT).stdout.strip()
    assert loaded == "[]"
