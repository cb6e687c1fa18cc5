"""`gopt-cell`: one console command, one subcommand per module in `cell.commands`."""

from __future__ import annotations

import argparse
import functools
import importlib
import json
import os
import sys
import warnings
from typing import Any, MutableMapping, Sequence

from policy.bounds import SEEDS, Interval, arg_type
from policy.errors import InputError

SUBCOMMANDS = ("eval", "train", "bench", "run", "sweep", "video", "scene", "dataset", "calibrate")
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

    parse.kind, parse.bound = int, Interval(f"[{lo}, {hi}]")  # declared as arg_type's are: values outside exit 2
    return parse


def finite_float(lo: float, hi: float):
    """argparse type for a number in (lo, hi]: finite, above `lo`, at most `hi` (nan, inf
    and the bounds' outside are one-line errors naming the flag)."""
    return arg_type(float, f"({lo:g}, {hi:g}]")


# what renders (MuJoCo's off-screen GL): these commands, and these bench subjects
RENDERING_COMMANDS = ("run", "sweep", "video", "calibrate")
RENDERING_BENCHES = ("episode", "video")
GL_HELP = ("set MUJOCO_GL=egl (a GPU driver's or Mesa's libEGL) or MUJOCO_GL=osmesa (libOSMesa), "
           "with PYOPENGL_PLATFORM unset or the same, or run where a display is")


def choose_gl_backend(environ: MutableMapping[str, str] = os.environ, platform: str = sys.platform) -> str | None:
    """Where MUJOCO_GL is unset on Linux with no display (no DISPLAY, no WAYLAND_DISPLAY), set it to
    an off-screen backend before anything imports mujoco: `egl` (`osmesa` where PYOPENGL_PLATFORM
    already says so), PYOPENGL_PLATFORM to match. MuJoCo's own default there, GLFW, has no window
    to open. Returns the backend set, None where it left the environment alone."""
    if environ.get("MUJOCO_GL") or not platform.startswith("linux"):
        return None
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return None
    backend = "osmesa" if environ.get("PYOPENGL_PLATFORM", "").lower() == "osmesa" else "egl"
    environ["MUJOCO_GL"] = backend
    environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend


def one_blas_thread(environ: MutableMapping[str, str] = os.environ) -> None:
    """OpenBLAS (numpy's) at one thread unless OPENBLAS_NUM_THREADS says otherwise, set before
    anything imports numpy (the pool is sized then). The cell's products are small, one frame's
    points by a 3 x 3 rotation: the pool's threads cost more waking than they share (110 ms for
    2 ms on a loaded two-core machine), and pinned to one core (`bench episode`) took turns on it
    (docs/profile.md, where episode records came out the same bits either way)."""
    environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def renders(args: argparse.Namespace) -> bool:
    """Whether the command parsed into `args` renders in this process (a sweep on a Ray
    cluster renders on its nodes)."""
    if args.command == "bench":
        return getattr(args, "subject", None) in RENDERING_BENCHES
    if args.command == "sweep" and getattr(args, "ray_address", None):
        return False
    return args.command in RENDERING_COMMANDS


@functools.cache
def render_problem() -> str:
    """'' where MuJoCo renders off-screen in this process (one 8 x 8 frame of an empty
    model, once per process), else what went wrong, in one line."""
    try:
        with warnings.catch_warnings():  # GLFW's "no display" warnings: the error says it
            warnings.simplefilter("ignore")
            import mujoco

            model = mujoco.MjModel.from_xml_string("<mujoco/>")
            renderer = mujoco.Renderer(model, height=8, width=8)
            try:
                renderer.update_scene(mujoco.MjData(model))
                renderer.render()
            finally:
                renderer.close()
    except Exception as exc:  # noqa: BLE001 - any failure to render is the answer
        return one_line(f"{type(exc).__name__}: {exc}")
    return ""


def check_rendering() -> None:
    """InputError, one line saying what to set, where MuJoCo cannot render here."""
    if problem := render_problem():
        backend = os.environ.get("MUJOCO_GL") or "unset"
        raise InputError(f"cannot render off-screen with MUJOCO_GL={backend} ({problem}); {GL_HELP}")


def all_crashed(command: str, records: Sequence[dict[str, Any]]) -> int:
    """1, with one line on stderr naming the first error, where every episode of `run` or
    `sweep` ended in `error` (the records and tables are written all the same); else 0."""
    if not records or not all(r.get("error") for r in records):
        return 0
    sys.stderr.write(f"gopt-cell {command}: error: every episode ({len(records)}) ended in error; "
                     f"the first: {one_line(str(records[0]['error']))}\n")
    return 1


def print_json(obj: Any) -> None:
    """The `--json` contract: the last line printed is one JSON object."""
    sys.stdout.write(json.dumps(obj, sort_keys=True) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    choose_gl_backend()  # before the commands' modules import mujoco
    one_blas_thread()  # ... and numpy
    try:
        parser = build_parser()
    except RuntimeError as exc:  # mujoco's import refuses a MUJOCO_GL it does not know
        if "MUJOCO_GL" not in str(exc):
            raise
        sys.stderr.write(f"gopt-cell: error: {one_line(str(exc))}; {GL_HELP}\n")
        return 2
    args = parser.parse_args(argv)
    try:
        if renders(args):
            check_rendering()
        return int(args._run(args) or 0)
    except InputError as exc:
        sys.stderr.write(f"gopt-cell {args.command}: error: {one_line(str(exc))}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("gopt-cell: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
