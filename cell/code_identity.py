"""Which code made a record: the package version, the git commit of the source tree the
`cell` package was imported from, and whether its tracked files differed from that commit.

Every episode record carries it (`commit`, through `cell.records.provenance`) and so does the
sweep key, so a sweep folder resumed after a code change re-runs the episodes other code made
instead of mixing them, and a sweep table can say which commit it measured. Computed once per
process with two cheap git calls; where git is missing or the package is not a checkout (an
installed wheel), `commit` and `dirty` are None and nothing fails.
"""

from __future__ import annotations

import functools
import os
import subprocess
import tomllib
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGE = "gopt-cell"
GIT_TIMEOUT_S = 10.0
# the source tree `cell` was imported from: the repository root in a checkout or an editable install
SOURCE_ROOT = Path(__file__).resolve().parent.parent


def code_identity() -> dict[str, Any]:
    """{"version": str | None, "commit": full sha | None, "dirty": bool | None}, a fresh copy."""
    return dict(_identity())


def adopt(identity: dict[str, Any]) -> None:
    """Take `identity` as this process's (a sweep's pool worker takes its parent's, so a
    record states the code its key was made with)."""
    global _adopted
    _adopted = dict(identity)


def short_label(identity: dict[str, Any] | None) -> str:
    """How a table names the code: `1a2b3c4`, `1a2b3c4+dirty`, `v0.1.0` without a commit,
    `unknown` for a record written before the field."""
    identity = identity or {}
    if identity.get("commit"):
        return identity["commit"][:7] + ("+dirty" if identity.get("dirty") else "")
    return f"v{identity['version']}" if identity.get("version") else "unknown"


_adopted: dict[str, Any] | None = None


def _identity() -> dict[str, Any]:
    return _adopted if _adopted is not None else _measured()


@functools.cache
def _measured() -> dict[str, Any]:
    commit = dirty = None
    top_and_head = _git("rev-parse", "--show-toplevel", "HEAD")
    if top_and_head is not None:
        lines = top_and_head.splitlines()
        # only the tree `cell` itself lies in: not a repository the package was merely installed under
        if len(lines) == 2 and Path(lines[0]).resolve() == SOURCE_ROOT:
            commit = lines[1].strip()
            status = _git("status", "--porcelain", "--untracked-files=no")
            dirty = None if status is None else bool(status.strip())
    return {"version": _version(), "commit": commit, "dirty": dirty}


def _git(*args: str) -> str | None:
    """git's stdout in SOURCE_ROOT, None where git is missing or fails."""
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # status must not take the index lock from a user's git
    try:
        done = subprocess.run(["git", "-C", str(SOURCE_ROOT), *args], capture_output=True, text=True,
                              timeout=GIT_TIMEOUT_S, env=env, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout if done.returncode == 0 else None


def _version() -> str | None:
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        pass
    try:
        with open(SOURCE_ROOT / "pyproject.toml", "rb") as f:
            return str(tomllib.load(f)["project"]["version"])
    except (OSError, KeyError, TypeError, tomllib.TOMLDecodeError):
        return None
