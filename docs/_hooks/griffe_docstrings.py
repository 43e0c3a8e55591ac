"""Griffe extension for the API reference: reedrl's docstrings keep two reST habits that
Markdown would render literally, Sphinx roles (``:func:`train```) and ``>>>`` examples (which
Markdown reads as nested quotes). Roles become code spans, example lines a ``pycon`` block."""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|meth|data|attr|mod|exc|obj|const):`~?([^`]+)`")


def convert(text: str) -> str:
    """A docstring with its roles as code spans and its ``>>>`` runs fenced."""
    text = _ROLE.sub(r"`\1`", text)
    lines, out, i = text.splitlines(), [], 0
    while i < len(lines):
        stripped = lines[i].lstrip()
        if not stripped.startswith(">>>"):
            out.append(lines[i])
            i += 1
            continue
        indent = lines[i][: len(lines[i]) - len(stripped)]
        block = []
        while i < len(lines) and lines[i].lstrip().startswith((">>>", "...")):
            block.append(lines[i])
            i += 1
        if out and out[-1].strip():
            out.append("")
        out += [f"{indent}```pycon", *block, f"{indent}```"]
        if i < len(lines) and lines[i].strip():
            out.append("")
    return "\n".join(out)


class ReedrlDocstrings(griffe.Extension):
    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if not obj.is_alias and obj.docstring is not None:
            obj.docstring.value = convert(obj.docstring.value)
