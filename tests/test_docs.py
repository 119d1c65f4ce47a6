"""The documentation stays honest: README.md and the pages under docs/.

- every ``auv-safe SUB ...`` command in a shell block (and in an inline code span) parses
  with the real parser;
- every ``python benchmarks/NAME.py`` it shows exists;
- every relative link and image resolves to a file;
- the example scenario file loads;
- ``mkdocs build --strict`` passes (skipped only where mkdocs is not installed).
"""

from __future__ import annotations

import functools
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
SHELL_FENCE = re.compile(r"^```(?:bash|sh|shell|console)[^\n]*\n(.*?)^```", re.S | re.M)
ANY_FENCE = re.compile(r"^```.*?^```", re.S | re.M)
INLINE_CODE = re.compile(r"(?<!`)`([^`]+)`(?!`)")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
SEPARATORS = {"&&", "||", ";", "|"}
ENV_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
ELIDED = re.compile(r"\.\.\.|\[|<|(?:^|\s)[A-Z][A-Z_]*(?=\s|$)")
"""Marks of an inline span that shows a command in part or with a placeholder
(``--agents ppo+filter ...``, ``--seed S``): such spans are left out; the fenced blocks
must be whole commands."""


def _rel(page: Path) -> str:
    return str(page.relative_to(ROOT))


def _shell_lines(block: str) -> list[str]:
    """The block's commands: continuations joined, prompts ("$ ") dropped."""
    lines, current = [], ""
    for raw in block.splitlines():
        line = raw.rstrip()
        if not current and line.lstrip().startswith("$ "):
            line = line.lstrip()[2:]
        if line.endswith("\\"):
            current += line[:-1] + " "
            continue
        lines.append(current + line)
        current = ""
    if current:
        lines.append(current)
    return [line for line in lines if line.strip()]


def _segments(line: str) -> list[list[str]]:
    """The simple commands of a line (comments stripped, split at && || ; |)."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    segments: list[list[str]] = [[]]
    for token in lexer:
        if token in SEPARATORS:
            segments.append([])
        elif segments[-1] or not ENV_ASSIGNMENT.match(token):  # VAR=value auv-safe ...
            segments[-1].append(token)
    return [s for s in segments if s]


def _commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every shell command the pages show, fenced or inline."""
    found = []
    for page in PAGES:
        text = page.read_text()
        for block in SHELL_FENCE.findall(text):
            for line in _shell_lines(block):
                for argv in _segments(line):
                    found.append((f"{_rel(page)}: {line.strip()}", argv))
        prose = ANY_FENCE.sub("", text)
        for span in INLINE_CODE.findall(prose):
            span = " ".join(span.split())  # a span may wrap across lines
            if span.startswith(("auv-safe ", "python benchmarks/")) and not ELIDED.search(span):
                for argv in _segments(span):
                    found.append((f"{_rel(page)}: `{span}`", argv))
    return found


COMMANDS = _commands()
AUV_SAFE = [(where, argv) for where, argv in COMMANDS if argv[0] == "auv-safe"]


def test_the_pages_show_commands():
    subcommands = {argv[1] for _, argv in AUV_SAFE if len(argv) > 1}
    assert {"paper", "compare", "train", "sweep"} <= subcommands


@functools.cache
def _parser():
    from agents.cli import build_parser

    return build_parser()  # parse_args leaves it as it was: one serves every command


@pytest.mark.parametrize("where,argv", AUV_SAFE, ids=[w for w, _ in AUV_SAFE])
def test_every_auv_safe_command_parses(where, argv):
    try:
        _parser().parse_args(argv[1:])
    except SystemExit as exc:  # argparse exits on an unknown flag or a bad value
        assert exc.code == 0, f"{where}\n  does not parse: auv-safe {shlex.join(argv[1:])}"


def test_every_benchmark_shown_exists():
    missing = [
        where
        for where, argv in COMMANDS
        for token in argv[:2]
        if token.startswith("benchmarks/") and not (ROOT / token).is_file()
    ]
    assert not missing, "\n".join(missing)


def _links(page: Path) -> list[str]:
    text = ANY_FENCE.sub("", page.read_text())
    text = re.sub(r"`[^`\n]*`", "", text)  # code spans hold no links
    return LINK.findall(text) + re.findall(r"<img[^>]+src=\"([^\"]+)\"", text)


def test_every_relative_link_resolves():
    broken = []
    for page in PAGES:
        for target in _links(page):
            if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
                continue  # http(s), mailto: and anchors within the page
            path = target.split("#", 1)[0]
            if not (page.parent / path).exists():
                broken.append(f"{_rel(page)}: {target}")
    assert not broken, "broken links:\n" + "\n".join(broken)


def test_the_link_checker_sees_links():
    readme = _links(ROOT / "README.md")
    assert "docs/video/sandwich.gif" in readme and "docs/design.md" in readme


def test_the_readmes_headline_table_is_the_committed_one():
    """The README copies docs/paper_rti/table.md (GitHub renders no includes): keep them equal."""
    table = (ROOT / "docs" / "paper_rti" / "table.md").read_text().strip()
    assert table in (ROOT / "README.md").read_text(), (
        "README.md's table of the paper's result differs from docs/paper_rti/table.md"
    )


def test_the_example_scenario_loads():
    from auv_gym.scenario import make_scenario

    scenario = make_scenario(ROOT / "docs" / "examples" / "scenario.yaml")
    assert scenario.name == "corridor"
    assert len(scenario.obstacles) == 3 and scenario.goal == (10.0, 0.0, 1.0)


def test_the_docs_build_strict(tmp_path):
    pytest.importorskip("mkdocs", reason="mkdocs is not installed: pip install -e '.[docs]'")
    pytest.importorskip("mkdocstrings", reason="mkdocstrings is not installed: '.[docs]'")
    pytest.importorskip("material", reason="mkdocs-material is not installed: '.[docs]'")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert (tmp_path / "index.html").is_file()
    assert (tmp_path / "api" / "auv_gym" / "index.html").is_file()
