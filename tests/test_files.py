"""Atomic writes: a failed write leaves the old file and no partial one."""

import pytest

from policy.files import atomic_output, atomic_write_text


def test_atomic_output_leaves_old_file_on_failure_and_nothing_partial(tmp_path):
    path = tmp_path / "sweep.csv"
    path.write_text("old\n")
    with pytest.raises(RuntimeError):
        with atomic_output(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert path.read_text() == "old\n" and list(tmp_path.iterdir()) == [path]
    with atomic_output(path) as tmp:
        tmp.write_text("new\n")
    assert path.read_text() == "new\n" and list(tmp_path.iterdir()) == [path]


def test_two_writers_get_their_own_temporary_files_with_the_suffix(tmp_path):
    path = tmp_path / "clip.mp4"
    with atomic_output(path) as a, atomic_output(path) as b:
        assert a != b and a.suffix == b.suffix == ".mp4" and a.parent == tmp_path
        a.write_text("a")
        b.write_text("b")
    assert path.read_text() == "a" and list(tmp_path.iterdir()) == [path]  # the outer block renames last


def test_atomic_write_text_makes_the_folder(tmp_path):
    atomic_write_text(tmp_path / "new" / "log.csv", "x\n")
    assert (tmp_path / "new" / "log.csv").read_text() == "x\n"
