"""Atomic file writes: readers see the old file or the whole new one, never a partial one."""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import re
import secrets
from pathlib import Path
from typing import Callable, Iterator


@contextlib.contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it over `path` only if the block succeeds.

    The temporary name is unique per call and keeps the suffix, so tools that infer a
    format from it (ffmpeg, matplotlib) still work; it is created by the writer, so it
    gets the usual permissions.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}.partial{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


_PARTIAL = re.compile(r"\..*\.(\d+)-[0-9a-f]{8}\.partial(\.\w+)?")  # atomic_output's temporary names


def remove_stale_partials(folder: str | Path, suffix: str) -> list[Path]:
    """Delete the temporary files of `atomic_output` with `suffix` in `folder` whose writer is
    no longer running (killed with SIGKILL, its `finally` never ran); returns them."""
    removed = []
    for tmp in Path(folder).glob(f".*.partial{suffix}"):
        match = _PARTIAL.fullmatch(tmp.name)
        if match and not _running(int(match[1])):
            tmp.unlink(missing_ok=True)
            removed.append(tmp)
    return removed


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        pass
    return True


def atomic_write(path: str | Path, write: Callable[[Path], object]) -> None:
    """`write(tmp_path)` then rename onto `path`."""
    with atomic_output(path) as tmp:
        write(tmp)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes: what a record names a checkpoint or catalog by. Hashed
    once per version of the file (a sweep keys every job by its weights file)."""
    st = os.stat(path)
    return _sha256_version(str(Path(path).resolve()), st.st_ino, st.st_mtime_ns, st.st_size)


@functools.lru_cache(maxsize=32)
def _sha256_version(path: str, *version: int) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
