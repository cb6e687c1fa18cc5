"""The CLI's contract for bad input, checked in one place: exit code 2 and exactly one line on
stderr, never a traceback."""

from __future__ import annotations


def rejection_line(rc: int | None, err: str, context: object = None) -> str:
    """Assert `rc`/`err` are a clean rejection and return the one stderr line."""
    assert rc == 2, (context, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, (context, err)
    return lines[0]


def cli_rejection(argv: list[str], capsys, context: object = None) -> str:
    """Run the CLI on `argv` and return its one stderr line, asserting a clean rejection
    (argparse's own rejections leave by SystemExit, the commands' by exit code 2)."""
    from cell.cli import main

    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    return rejection_line(rc, capsys.readouterr().err, context)
