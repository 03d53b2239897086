"""Every relative link of README.md and docs/ (its Markdown files) resolves: its file exists and its ``#anchor``
is the GitHub slug of a heading of the target (a Markdown file; the same file for ``#anchor``
alone). Links with a scheme (``https:``, ``mailto:``) are not followed: the tests have no
network.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
#: An inline link or image ``[text](target "title")``, and a reference definition
#: ``[x]: target "title"`` alone on its line.
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)"
                  r"|^ {0,3}\[[^\]]+\]:[ \t]*<?([^\s>]+)>?"
                  r"(?:[ \t]+(?:\"[^\"]*\"|'[^']*'|\([^)]*\)))?[ \t]*$", re.M)
HTML_LINK = re.compile(r"<(?:a|img)\s[^>]*?(?:href|src)=\"([^\"]+)\"", re.I)
FENCE = re.compile(r"^ {0,3}(```|~~~).*?^ {0,3}\1[^\n]*$", re.M | re.S)
CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.S)


def _blank(match: re.Match[str]) -> str:
    """The match as spaces, its newlines kept (line numbers stay right)."""
    return re.sub(r"[^\n]", " ", match.group(0))


def _prose(text: str, *, spans: bool = True) -> str:
    """``text`` with its fenced blocks blanked (a ``# comment`` in a shell block is no
    heading) and, with ``spans``, its code spans (their brackets are no links)."""
    text = FENCE.sub(_blank, text)
    return CODE_SPAN.sub(_blank, text) if spans else text


def slug(heading: str) -> str:
    """The anchor GitHub gives a heading (github-slugger): the text of its inline markup,
    lower-cased, every character but letters, digits, marks, ``_``, ``-`` and spaces dropped,
    spaces turned into hyphens.

    Examples
    --------
    >>> slug("`--out DIR`")
    '--out-dir'
    >>> slug("PID-SMC: PID-based sliding-mode control (`pid_smc`)")
    'pid-smc-pid-based-sliding-mode-control-pid_smc'
    """
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link's text
    text = re.sub(r"<[^>]+>", "", text).strip().lower()
    kept = (c for c in text if c in "_- " or unicodedata.category(c)[0] in "LMN")
    return "".join(kept).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    """The heading anchors of a Markdown file, a repeated slug numbered ``-1``, ``-2``, ... as
    GitHub numbers it; explicit ``<a name=...>`` / ``id=...`` anchors too."""
    text = _prose(path.read_text(encoding="utf-8"), spans=False)
    seen: dict[str, int] = {}
    found = set(re.findall(r"<a\s+(?:name|id)=\"([^\"]+)\"", text))
    for match in re.finditer(r"^ {0,3}#{1,6}\s+(.*?)\s*#*\s*$", text, re.M):
        base = slug(match.group(1))
        count = seen.get(base, 0)
        seen[base] = count + 1
        found.add(base if count == 0 else f"{base}-{count}")
    return found


def links(path: Path) -> Iterator[tuple[int, str]]:
    """(line, target) of every link of a Markdown file outside code."""
    text = _prose(path.read_text(encoding="utf-8"))
    for pattern in (LINK, HTML_LINK):
        for match in pattern.finditer(text):
            target = next(g for g in match.groups() if g)
            yield text.count("\n", 0, match.start()) + 1, target


def broken(path: Path, root: Path = ROOT) -> Iterator[str]:
    """One line per link of ``path`` that does not resolve, ``path:line: target: why`` with
    paths relative to ``root``."""
    for line, target in links(path):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):
            continue
        name, _, anchor = target.partition("#")
        where = f"{path.relative_to(root)}:{line}: {target}"
        file = (path.parent / unquote(name)).resolve() if name else path
        if not file.exists():
            yield f"{where}: no such file"
        elif anchor and file.suffix == ".md" and unquote(anchor) not in anchors(file):
            yield f"{where}: no heading with anchor #{anchor} in {file.name}"


@pytest.mark.parametrize("path", DOCUMENTS, ids=lambda p: str(p.relative_to(ROOT)))
def test_links_resolve(path: Path) -> None:
    assert not list(broken(path))


def test_the_check_sees_links_anchors_and_code(tmp_path: Path) -> None:
    (tmp_path / "other.md").write_text("# A title\n\n## Same\n\n## Same\n\n```sh\n# not one\n```\n")
    page = tmp_path / "page.md"
    page.write_text("# Top\n[ok](other.md#a-title) [ok](other.md#same-1) [ok](#top)\n"
                    "[bad](other.md#not-one) [bad](missing.md) `[code](missing.md)`\n"
                    "[web](https://example.org/x)\n\n[ref]: other.md#nope\n")
    found = [line.split(": ")[1] for line in broken(page, tmp_path)]
    assert found == ["other.md#not-one", "missing.md", "other.md#nope"]
