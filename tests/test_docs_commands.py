"""The README and the documentation pages (issue 27, item 6): every ``reedrl`` command they show
uses a subcommand and flags that exist in the real argparse parser (checked, never run), and the
README stays short and opens with the two commands CI and reviewers rely on."""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from reedrl.interfaces.cli import _parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOC_FILES = [README, *sorted((ROOT / "docs").rglob("*.md"))]
README_MAX_LINES = 250

# Code blocks whose lines are shell commands; python, yaml, pycon and the like are not.
SHELL_LANGUAGES = {"", "bash", "sh", "shell", "console", "text"}
_FENCE = re.compile(r"^\s*(```+|~~~+)\s*([\w+-]*)")
_INLINE = re.compile(r"(?<!`)`([^`]+)`(?!`)")
# A line worth parsing: reedrl (or .../reedrl, or python -m reedrl) as a word followed by an argument.
_MENTIONS_REEDRL = re.compile(r"(^|[\s;&|(])(\S*/)?(reedrl|python3?\s+-m\s+reedrl)\s+\S")
_SEPARATORS = {"|", "||", "&&", ";", "&"}
_ENV_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")


def split_markdown(text: str) -> tuple[list[str], str]:
    """``(lines of the shell code blocks, the text outside every code block)``."""
    shell_lines: list[str] = []
    prose: list[str] = []
    fence: str | None = None
    shell = False
    for line in text.splitlines():
        match = _FENCE.match(line)
        if fence is None and match:
            fence, shell = match.group(1), match.group(2).lower() in SHELL_LANGUAGES
            continue
        if fence is not None and line.strip().startswith(fence) and line.strip().strip(fence[0]) == "":
            fence = None
            continue
        if fence is None:
            prose.append(line)
        elif shell:
            shell_lines.append(line)
    return shell_lines, "\n".join(prose)


def block_commands(lines: list[str]) -> list[str]:
    """Command lines of a code block: backslash continuations joined, a ``$ `` prompt dropped."""
    joined: list[str] = []
    pending = ""
    for line in lines:
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        joined.append(pending + line)
        pending = ""
    if pending:
        joined.append(pending)
    return [re.sub(r"^\s*\$\s+", "", line) for line in joined if _MENTIONS_REEDRL.search(line)]


def inline_commands(prose: str) -> list[str]:
    """Inline code spans that are reedrl commands (``reedrl train TASK --print-config``)."""
    spans = (" ".join(span.split()) for span in _INLINE.findall(prose))
    return [span for span in spans if re.match(r"(python3? -m )?reedrl [a-z-]", span)]


def reedrl_argvs(line: str) -> list[list[str]]:
    """The argument lists after ``reedrl`` (or ``python -m reedrl``) in a shell line: one per
    pipeline or ``&&`` part that runs reedrl; comments and leading ``VAR=value`` dropped."""
    tokens = shlex.split(line, comments=True)
    parts: list[list[str]] = [[]]
    for token in tokens:
        if token in _SEPARATORS:
            parts.append([])
        else:
            parts[-1].append(token)
    argvs = []
    for part in parts:
        while part and _ENV_ASSIGNMENT.match(part[0]):
            part = part[1:]
        if part and (part[0] == "reedrl" or part[0].endswith("/reedrl")):
            argvs.append(part[1:])
        elif len(part) >= 3 and re.fullmatch(r"(\S*/)?python3?", part[0]) and part[1:3] == ["-m", "reedrl"]:
            argvs.append(part[3:])
    return argvs


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def unknown_names(argv: list[str]) -> list[str]:
    """Problems with ``argv``'s subcommand and option names, exactly as spelled (argparse would
    accept an abbreviation such as ``--feed``; a page should not print one)."""
    parser = _parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    if not argv:
        return ["no subcommand"]
    if argv[0] in ("-h", "--help"):
        return []
    if argv[0] not in commands:
        return [f"unknown subcommand {argv[0]!r} (valid: {', '.join(commands)})"]
    options = commands[argv[0]]._option_string_actions
    problems = []
    for token in argv[1:]:
        if token == "--":
            break
        if token.startswith("-") and not _is_number(token):
            name = token.split("=", 1)[0]
            if name not in options:
                problems.append(f"reedrl {argv[0]}: unknown flag {name}")
    return problems


def parse_error(argv: list[str]) -> str | None:
    """What the real parser says of ``argv`` (missing arguments, bad integers, ...), or None."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            _parser().parse_args(argv)
        except SystemExit as exit:
            if exit.code not in (0, None):
                return err.getvalue().strip() or f"exit code {exit.code}"
    return None


def check_markdown(text: str) -> tuple[int, list[str]]:
    """``(commands checked, problems)`` of one Markdown text. Code-block commands are whole
    commands and go through the parser as well; inline spans may be fragments
    (``reedrl report --from-step 10000``), so only their names are checked."""
    shell_lines, prose = split_markdown(text)
    problems: list[str] = []
    checked = 0
    for source, lines, whole in (("block", block_commands(shell_lines), True), ("inline", inline_commands(prose), False)):
        for line in lines:
            try:
                argvs = reedrl_argvs(line)
            except ValueError as exc:  # unbalanced quotes
                problems.append(f"{source}: {line.strip()}: cannot be split ({exc})")
                continue
            for argv in argvs:
                checked += 1
                found = unknown_names(argv)
                if whole and not found and (error := parse_error(argv)):
                    found = [error]
                problems += [f"{source}: {line.strip()}: {problem}" for problem in found]
    return checked, problems


@pytest.mark.parametrize("path", DOC_FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_documented_command_uses_existing_flags(path):
    _, problems = check_markdown(path.read_text())
    assert not problems, "\n".join(problems)


def test_the_docs_show_many_commands():
    # The extraction finds the commands at all (a broken pattern would pass every page).
    counts = {path.name: check_markdown(path.read_text())[0] for path in DOC_FILES}
    assert sum(counts.values()) >= 100, counts
    assert counts["README.md"] >= 10, counts


FIXTURE = """\
Prose with `reedrl train walker-walk --print-config`, a fragment `reedrl report --from-step 10000`
and a wrong one `reedrl report runs/ --no-such-option`.

```bash
reedrl train walker-walk --aux reed-contrastive --feedback 50   # fine; a quote's ' in a comment
reedrl train walker-walk --made-up-flag 3
reedrl trian walker-walk
python -m reedrl sweep spec.yaml --workers 2 --wrokers 2
reedrl train walker-walk --feed 50
reedrl train walker-walk --feedback fifty
cd /tmp && MUJOCO_GL=egl reedrl report runs/ --strict | tail -1
reedrl train walker-walk \\
    --seed 1 --made-up-too
```

```python
run = reedrl.train("walker-walk", made_up_flag=3)   # Python, not a shell command
```

```yaml
command: reedrl train walker-walk --made-up-in-yaml
```
"""


def test_made_up_flags_and_subcommands_fail():
    checked, problems = check_markdown(FIXTURE)
    assert checked == 11
    text = "\n".join(problems)
    for expected in ("unknown flag --no-such-option", "unknown flag --made-up-flag", "unknown subcommand 'trian'",
                     "unknown flag --wrokers", "unknown flag --feed", "invalid int value: 'fifty'",
                     "unknown flag --made-up-too"):
        assert expected in text, text
    assert len(problems) == 7, text
    assert "--from-step" not in text and "--print-config" not in text and "--strict" not in text
    assert "made_up_flag" not in text and "made-up-in-yaml" not in text


def test_a_documented_command_with_a_made_up_flag_fails():
    good = "```bash\nreedrl train walker-walk --reward-trainer surf --bonus rune\n```\n"
    assert check_markdown(good) == (1, [])
    _, problems = check_markdown(good.replace("--bonus rune", "--bonus rune --reward-bonus rune"))
    assert problems == ["block: reedrl train walker-walk --reward-trainer surf --bonus rune --reward-bonus rune: "
                        "reedrl train: unknown flag --reward-bonus"]


def test_readme_is_short():
    lines = README.read_text().splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


def test_readme_opens_with_the_two_commands():
    lines = README.read_text().splitlines()
    assert lines[:3] == ["# reedrl", "", "```bash"], lines[:3]
    end = lines.index("```", 3)
    block = [line for line in lines[3:end] if line.strip()]
    assert len(block) == 2, block
    assert block[0].startswith("bash scripts/demo.sh ") and block[1].startswith("bash scripts/test.sh "), block
