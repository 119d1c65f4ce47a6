"""A griffe extension for the API reference: the few reST habits of our docstrings as Markdown.

The docstrings are Markdown (tables, ``` fences, ``## Section`` headings), with two reST
habits left in them: cross-reference roles (:class:`~safety.filter.SafetyFilter`) and
literal blocks introduced by ``::``. mkdocstrings renders Markdown only, so this extension
rewrites them when the docs are built, leaving the source untouched:

* a role becomes a code span that links to the object's page where the API reference has
  one (an optional autoref: no link, and no warning, where it has none). ``~`` keeps only
  the last part of the name, as Sphinx does; a bare name is looked up in the module.
* ``Example::`` and an indented block after it become "Example:" and a fenced Python block.

Loaded by mkdocs.yml (``extensions: - docs/_griffe/rst_markup.py:RstMarkup``).
"""

from __future__ import annotations

import re
import textwrap
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(class|func|meth|mod|data|attr|exc|obj|const):`(~?)([^`<>]+?)`")
TITLE_ONLY = re.compile(r"^(\s*)(\w[\w ]*)::\s*$")


def _role(match: re.Match[str], module: str) -> str:
    tilde, target = match.group(2), match.group(3).strip()
    text = target.rsplit(".", 1)[-1] if tilde else target
    if match.group(1) in ("func", "meth"):
        text += "()"
    identifier = target if "." in target else f"{module}.{target}"
    return f'<autoref identifier="{identifier}" optional><code>{text}</code></autoref>'


def _literal_blocks(text: str) -> str:
    """Turn ``intro::`` + an indented block into ``intro:`` + a fenced block."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if not line.rstrip().endswith("::"):
            out.append(line)
            i += 1
            continue
        base = len(line) - len(line.lstrip())
        j = i + 1
        while j < len(lines) and not lines[j].strip():
            j += 1
        block_end = j
        while block_end < len(lines) and (
            not lines[block_end].strip()
            or len(lines[block_end]) - len(lines[block_end].lstrip()) > base
        ):
            block_end += 1
        if j == i + 1 or j >= block_end:  # no blank line or no indented block: not reST
            out.append(line)
            i += 1
            continue
        title = TITLE_ONLY.match(line)
        # "Example::" alone: a bold label, so that a Google-style parser takes no section
        out.append(f"{title.group(1)}**{title.group(2)}**" if title else line.rstrip()[:-1])
        block = textwrap.dedent("\n".join(lines[j:block_end])).strip("\n")
        indent = " " * base
        out += ["", f"{indent}```python"]
        out += [f"{indent}{row}" if row else "" for row in block.splitlines()]
        out += [f"{indent}```", ""]
        i = block_end
    return "\n".join(out)


class RstMarkup(griffe.Extension):
    """Rewrite reST roles and literal blocks of every docstring as Markdown."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        docstring = obj.docstring
        if docstring is None or obj.is_alias:
            return
        module = obj.module.path if not obj.is_module else obj.path
        value = ROLE.sub(lambda m: _role(m, module), docstring.value)
        docstring.value = _literal_blocks(value)
