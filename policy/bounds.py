"""Each config field's type and range, declared with the field, and the one check of them.

A config dataclass says what each field may hold where the field is declared, and checks
them all on construction:

    @dataclass(frozen=True)
    class PhysicsConfig:
        iterations: int = within(50, "[1, 1000]")
        solver: str = one_of("Newton", ("Newton", "CG", "PGS"))

        def __post_init__(self) -> None:
            check_fields(self, "physics")

So a value is judged alike whether it came from a TOML table, a CLI flag or Python, and a
bad one is a `FieldError` (an `InputError`, one line) naming the key, the value and what is
allowed: `physics.iterations must be an integer in [1, 1000], got 0`. Every field is held
to its type hint too, bounded or not: an int field takes no bool or float, a float field
any finite number (an int is stored as a float), a tuple field a list or tuple of the
right length whose every element meets the bound, `X | None` also None, a `Literal` one of
its values. Nested config dataclasses check themselves. `arg_type` is the same check as an
argparse type, for a flag that sets no config field (the type keeps its `kind` and `bound`,
so tests/test_fuzz_cli.py holds the CLI to them; `allows` is the check as a yes or no);
`read_toml` the one way a config file is read.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import math
import numbers
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from policy.errors import InputError

_INTERVAL = re.compile(r"([\[(])([^,]+),([^\])]+)([\])])")
_KINDS = {bool: "true or false", int: "an integer", float: "a finite number", str: "a string"}


@dataclasses.dataclass(frozen=True)
class Interval:
    """A range as written, `[lo, hi]` or with `(` / `)` for open ends; messages show `text`.
    `kind` names the values where the field's type alone would say less (seeds)."""

    text: str
    kind: str = ""

    def __post_init__(self) -> None:
        match = _INTERVAL.fullmatch(self.text.replace(" ", ""))
        if match is None:  # a typo in a declaration fails when its module loads
            raise ValueError(f"not an interval: {self.text!r}")
        object.__setattr__(self, "_ends", (match[1] == "(", float(match[2]), float(match[3]), match[4] == ")"))

    def __contains__(self, value: Any) -> bool:
        lo_open, lo, hi, hi_open = self._ends
        return (lo < value if lo_open else lo <= value) and (value < hi if hi_open else value <= hi)


REQUIRED = dataclasses.MISSING  # `within(REQUIRED, ...)`: a bounded field without a default
# seeds numpy and torch both take (torch.manual_seed: below 2**64), with room for a sweep's seed + episode
SEEDS = Interval("[0, 4294967295]", "a non-negative integer")


class FieldError(InputError):
    """A value its field's declaration does not allow. `section` and `name` are kept apart so
    that a loader that knows where the section sits in its file can name the key in full."""

    def __init__(self, section: str, name: str, problem: str) -> None:
        super().__init__(f"{section + '.' if section else ''}{name} {problem}")
        self.section, self.name, self.problem = section, name, problem

    def at(self, section: str) -> "FieldError":
        return FieldError(section, self.name, self.problem)


def within(default: Any, interval: str | Interval) -> Any:
    """A dataclass field with its default and the range every value (or tuple element) must lie in."""
    bound = interval if isinstance(interval, Interval) else Interval(interval)
    return dataclasses.field(default=default, metadata={"bound": bound})


def one_of(default: Any, choices: tuple) -> Any:
    """A dataclass field with its default and the values it may take."""
    return dataclasses.field(default=default, metadata={"choices": tuple(choices)})


def check_fields(obj: Any, section: str) -> None:
    """FieldError for the first field of the dataclass `obj` its declaration does not allow;
    stores the field's canonical value (an int of a float field as a float, a list as a tuple)."""
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        try:
            stored = _checked(hints[f.name], value, f.metadata.get("bound"), f.metadata.get("choices"))
        except _Refused as refused:
            raise FieldError(section, f.name, f"must be {refused.allowed}, got {value!r}") from None
        if stored is not value:
            object.__setattr__(obj, f.name, stored)


def check_value(value: Any, kind: type, interval: Interval, what: str) -> Any:
    """`value` if it is a `kind` in `interval`, else InputError naming `what`."""
    try:
        return _checked(kind, value, interval, None)
    except _Refused as refused:
        raise InputError(f"{what} must be {refused.allowed}, got {value!r}") from None


def check_seed(seed: Any) -> int:
    """`seed` as an int; InputError unless it is an integer in SEEDS (what numpy and torch both take)."""
    return check_value(seed, int, SEEDS, "a seed")


def allows(hint: Any, value: Any, bound: Interval | None = None, choices: tuple | None = None) -> bool:
    """Whether a field typed `hint`, declared with `bound` or `choices`, takes `value` (what
    `check_fields` would say of it)."""
    try:
        _checked(hint, value, bound, choices)
    except _Refused:
        return False
    return True


def arg_type(kind: type, interval: str | Interval, what: str = ""):
    """argparse type: the flag's text as a `kind` in `interval` (argparse's one-line error names
    the flag; `what` names the value in it, e.g. "a seed")."""
    bound = interval if isinstance(interval, Interval) else Interval(interval)

    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid {kind.__name__} value: {text!r}") from None
        try:
            return _checked(kind, value, bound, None)
        except _Refused as refused:
            raise argparse.ArgumentTypeError(f"{what + ' ' if what else ''}must be {refused.allowed}, got {text}") from None

    parse.kind, parse.bound = kind, bound  # the declaration, for whoever checks the checks (tests/test_fuzz_cli.py)
    return parse


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML file at `path` as a dict; InputError, one line, if it cannot be read, is not
    UTF-8 or is not TOML."""
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as exc:
        raise InputError(f"cannot read config {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise InputError(f"config {path} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"config {path} is not valid TOML: {exc}") from None


class _Refused(Exception):
    def __init__(self, allowed: str) -> None:
        self.allowed = allowed


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _checked(hint: Any, value: Any, bound: Interval | None, choices: tuple | None) -> Any:
    """`value` as a field typed `hint` stores it; _Refused(what is allowed) if it may not hold it."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        arms = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is None and len(arms) < len(typing.get_args(hint)):
            return value
        if len(arms) != 1:
            return value  # a union of several types: no check here
        hint, origin = arms[0], typing.get_origin(arms[0])
    if origin is tuple:
        return _checked_tuple(typing.get_args(hint), value, bound, choices)
    if origin is typing.Literal:
        choices = typing.get_args(hint)
        hint = type(choices[0])
    if hint is bool:
        ok = isinstance(value, bool)
    elif hint is int:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
        value = int(value) if ok and type(value) is not int else value
    elif hint is float:
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
        value = float(value) if ok and type(value) is not float else value
    elif hint is str:
        ok = isinstance(value, str)
    else:
        return value  # a nested config (checked by its own class) or a type with no check here
    if not (ok and (bound is None or value in bound) and (choices is None or value in choices)):
        raise _Refused(_allowed(hint, bound, choices))
    return value


def _checked_tuple(args: tuple, value: Any, bound: Interval | None, choices: tuple | None) -> tuple:
    """A tuple field's value, element by element (`tuple[X, ...]`: any length)."""
    any_length = len(args) == 2 and args[1] is Ellipsis
    count = "" if any_length else f"{len(args)} "
    if not isinstance(value, (tuple, list)) or (not any_length and len(value) != len(args)):
        raise _Refused(f"a list of {count}entries, each {_allowed(args[0], bound, choices)}")
    hints = (args[0],) * len(value) if any_length else args
    try:
        return tuple(_checked(h, v, bound, choices) for h, v in zip(hints, value))
    except _Refused as refused:
        raise _Refused(f"a list of {count}entries, each {refused.allowed}") from None


def _allowed(hint: Any, bound: Interval | None, choices: tuple | None) -> str:
    if choices is not None:
        return f"one of {', '.join(map(repr, choices))}"
    if typing.get_origin(hint) is tuple:
        return "a list"
    kind = bound.kind if bound is not None and bound.kind else _KINDS.get(hint, str(hint))
    return f"{kind} in {bound.text}" if bound is not None else kind
