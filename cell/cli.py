"""`gopt-cell`: one console command, one subcommand per module in `cell.commands`."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from typing import Any, Sequence

from policy.bounds import SEEDS, arg_type
from policy.errors import InputError

SUBCOMMANDS = ("eval", "train", "bench", "run", "sweep", "video", "scene", "dataset")
# what str.splitlines splits at, each to its escape
_LINE_BREAKS = {ord(c): c.encode("unicode_escape").decode() for c in "\n\r\v\f\x1c\x1d\x1e\x85\u2028\u2029"}


def one_line(message: str) -> str:
    """`message` with its line breaks escaped: a value quoted in it (a flag's text, a name from a
    file) may hold them, and an error stays one line."""
    return message.translate(_LINE_BREAKS)


class _Parser(argparse.ArgumentParser):
    """argparse that reports errors as one line and exit code 2 (its default code)."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        sys.stderr.write(f"gopt-cell: error: {one_line(message)}\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="gopt-cell", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name in SUBCOMMANDS:
        module = importlib.import_module(f"cell.commands.{name}")
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


# argparse type for seeds: numpy and torch take only non-negative integers
seed_arg = arg_type(int, SEEDS, "a seed")


def int_at_most(hi: int, lo: int = 1):
    """argparse type for a size or count whose upper bound keeps what it allocates in memory;
    argparse's one-line error names the flag. Values below `lo` pass through to the
    command's own check, which says what they mean (the message here names the range)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if value > hi:
            raise argparse.ArgumentTypeError(f"must be between {lo} and {hi}, got {value}")
        return value

    return parse


def finite_float(lo: float, hi: float):
    """argparse type for a number in (lo, hi]: finite, above `lo`, at most `hi` (nan, inf
    and the bounds' outside are one-line errors naming the flag)."""
    return arg_type(float, f"({lo:g}, {hi:g}]")


def print_json(obj: Any) -> None:
    """The `--json` contract: the last line printed is one JSON object."""
    sys.stdout.write(json.dumps(obj, sort_keys=True) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        sys.stderr.write(f"gopt-cell {args.command}: error: {one_line(str(exc))}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("gopt-cell: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
