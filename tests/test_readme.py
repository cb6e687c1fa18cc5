"""The README's commands are real: every `gopt-cell` line in a ```bash block names a
subcommand that exists and only flags that subcommand's `--help` lists.

A command counts wherever it stands in a line (after `MUJOCO_GL=egl`, inside a
`bash scripts/setup.sh && ...` chain) and in every spelling: `.venv/bin/gopt-cell`,
`gopt-cell`, `python -m cell`. Lines continued with a backslash are joined first.
"""

from __future__ import annotations

import contextlib
import functools
import io
import re
import shlex
from pathlib import Path

import pytest

from cell import cli

README = Path(__file__).resolve().parents[1] / "README.md"
OPERATORS = {"&&", "||", ";", "|", "&"}
FLAG = re.compile(r"^\[?(--[A-Za-z0-9][A-Za-z0-9-]*)")


def bash_blocks(text: str) -> list[str]:
    """The bodies of the ```bash fenced blocks, in order."""
    return re.findall(r"^```bash[ \t]*\n(.*?)^```[ \t]*$", text, flags=re.M | re.S)


def command_lines(block: str) -> list[str]:
    """One string per shell line, backslash continuations joined."""
    return [line for line in block.replace("\\\n", " ").splitlines() if line.strip()]


def split_commands(line: str) -> list[list[str]]:
    """The simple commands of one shell line, as token lists (comments dropped)."""
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    commands: list[list[str]] = [[]]
    for token in lexer:
        if token in OPERATORS:
            commands.append([])
        else:
            commands[-1].append(token)
    return [c for c in commands if c]


def gopt_cell_args(tokens: list[str]) -> list[str] | None:
    """The arguments after the program when this command runs gopt-cell, else None."""
    for i, tok in enumerate(tokens):
        name = tok.rsplit("/", 1)[-1]
        if name == "gopt-cell":
            return tokens[i + 1:]
        if re.fullmatch(r"python(3(\.\d+)?)?", name) and tokens[i + 1:i + 3] == ["-m", "cell"]:
            return tokens[i + 3:]
    return None


def readme_invocations() -> list[tuple[str, list[str]]]:
    """(the README line, its gopt-cell arguments) for every invocation in a bash block."""
    found = []
    for block in bash_blocks(README.read_text(encoding="utf-8")):
        for line in command_lines(block):
            for tokens in split_commands(line):
                args = gopt_cell_args(tokens)
                if args is not None:
                    found.append((line.strip(), args))
    return found


@functools.lru_cache(maxsize=None)
def help_text(sub: str) -> str:
    """What `gopt-cell SUB --help` prints."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exit_info:
        cli.main([sub, "--help"])
    assert exit_info.value.code in (0, None)
    return out.getvalue()


INVOCATIONS = readme_invocations()


def test_the_readme_shows_every_subcommand():
    shown = {args[0] for _, args in INVOCATIONS if args}
    assert set(cli.SUBCOMMANDS) <= shown, f"no example of {sorted(set(cli.SUBCOMMANDS) - shown)}"


def test_the_setup_chain_counts():
    # the main job is `bash scripts/setup.sh && ... gopt-cell run ...`: the chain is split
    assert any(line.startswith("bash scripts/setup.sh &&") and args[:1] == ["run"] for line, args in INVOCATIONS)


@pytest.mark.parametrize("line,args", INVOCATIONS, ids=[line[:80] for line, _ in INVOCATIONS])
def test_readme_command_uses_real_subcommand_and_flags(line, args):
    assert args, f"no subcommand in: {line}"
    sub = args[0]
    assert sub in cli.SUBCOMMANDS, f"unknown subcommand {sub!r} in: {line}"
    text = help_text(sub)
    for arg in args[1:]:
        m = FLAG.match(arg)
        if not m:
            continue
        flag = m.group(1).split("=", 1)[0]
        assert re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", text), (
            f"`gopt-cell {sub}` has no flag {flag} (README line: {line})"
        )


def test_the_checker_sees_what_it_should():
    # the parsing itself, on lines of the shapes the README uses
    line = "bash scripts/setup.sh && MUJOCO_GL=egl .venv/bin/gopt-cell run --episodes 1 --video  # note --nope"
    assert [gopt_cell_args(c) for c in split_commands(line)] == [None, ["run", "--episodes", "1", "--video"]]
    assert gopt_cell_args(split_commands(".venv/bin/python -m cell eval --policy gopt")[0]) == ["eval", "--policy", "gopt"]
    assert gopt_cell_args(split_commands(".venv/bin/python -m pytest tests")[0]) is None
    assert command_lines("a \\\n  --b\nc\n") == ["a    --b", "c"]
    assert "--episodes" in help_text("run") and "--nope" not in help_text("run")
