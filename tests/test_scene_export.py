"""`gopt-cell scene`: the exported MJCF folder loads on its own, simulates like the cell
(same collision groups), and starts with the boxes where the cell settled them; a failed
or refused export leaves no folder behind."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

import cell.export
from cell.cli import main
from cell.config import CellConfig
from cell.export import KEYFRAME, SCENE_FILE
from cell.sim import Cell
from cli_helpers import cli_rejection

SEED = 2
SPARSE_PILE = "[pile]\nmin_boxes = 8\nfill_ratio = 0.0\n"
POS_TOL = 1e-5  # m: the MJCF's printed precision


@pytest.fixture(scope="module")
def sparse(tmp_path_factory):
    config = tmp_path_factory.mktemp("config") / "sparse.toml"
    config.write_text(SPARSE_PILE)
    return config


@pytest.fixture(scope="module")
def exported(tmp_path_factory, sparse):
    out = tmp_path_factory.mktemp("export") / "scene"
    argv = ["scene", "--out", str(out), "--config", str(sparse), "--seed", str(SEED), "--json"]
    assert main(argv) == 0
    reference = Cell(CellConfig.from_toml(sparse), seed=SEED)
    return out, reference


def _box_positions(model: mujoco.MjModel, qpos: np.ndarray, n: int) -> np.ndarray:
    adr = [model.jnt_qposadr[model.body_jntadr[model.body(f"box_{i:02d}").id]] for i in range(n)]
    return np.array([qpos[a:a + 3] for a in adr])


@pytest.mark.slow
def test_exported_scene_loads_and_starts_settled(exported):
    out, ref = exported
    n = len(ref.boxes_spec)
    assert n == 8
    model = mujoco.MjModel.from_xml_path(str(out / SCENE_FILE))
    assert sum(model.body(b).name.startswith("box_") for b in range(model.nbody)) == n
    assert (model.nq, model.ngeom, model.nu) == (ref.model.nq, ref.model.ngeom, ref.model.nu)
    # the cell's collision groups are in the file, not only in the cell's compiled model
    np.testing.assert_array_equal(model.geom_contype, ref.model.geom_contype)
    np.testing.assert_array_equal(model.geom_conaffinity, ref.model.geom_conaffinity)
    settled = _box_positions(ref.model, ref.data.qpos, n)
    assert np.all(settled[:, 2] > ref.config.bins.table_height)  # in the source bin, not the parking row
    # the boxes' default pose (body pos) is the settled one ...
    data = mujoco.MjData(model)
    np.testing.assert_allclose(_box_positions(model, data.qpos, n), settled, atol=POS_TOL)
    # ... and the keyframe is the whole start state, the arm at home
    assert model.nkey == 1 and model.key(0).name == KEYFRAME
    mujoco.mj_resetDataKeyframe(model, data, 0)
    np.testing.assert_allclose(data.qpos, ref.data.qpos, atol=POS_TOL)
    np.testing.assert_allclose(data.ctrl, ref.data.ctrl, atol=1e-6)
    mujoco.mj_step(model, data, nstep=100)
    assert np.all(np.isfinite(data.qpos))
    np.testing.assert_allclose(_box_positions(model, data.qpos, n), settled, atol=1e-3)  # still at rest


@pytest.mark.slow
def test_a_second_export_replaces_the_first(exported, sparse, capsys):
    out, _ = exported
    capsys.readouterr()
    assert main(["scene", "--out", str(out), "--config", str(sparse), "--seed", "0", "--json"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["seed"] == 0 and result["boxes"] == 8 and result["mjcf"] == str(out / SCENE_FILE)
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # nothing left aside
    mujoco.MjModel.from_xml_path(str(out / SCENE_FILE))


@pytest.mark.slow
def test_a_failed_export_leaves_no_folder(tmp_path, sparse, monkeypatch):
    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(cell.export.os, "chmod", fail)  # after every file is written, before the rename
    with pytest.raises(OSError, match="disk full"):
        main(["scene", "--out", str(tmp_path / "scene"), "--config", str(sparse)])
    assert list(tmp_path.iterdir()) == []  # neither the folder nor its temporary twin


def test_a_folder_that_is_no_export_is_refused(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    line = cli_rejection(["scene", "--out", str(tmp_path)], capsys)
    assert "not empty" in line and "no scene export" in line
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("extra, message", [
    (["--cell", "nope"], "preset"),
    (["--seed", "-1"], "seed"),
    (["--catalog", "nope"], "catalog"),
])
def test_bad_cell_flags_are_one_line(tmp_path, capsys, extra, message):
    line = cli_rejection(["scene", "--out", str(tmp_path / "scene"), *extra], capsys, extra)
    assert message in line
    assert not (tmp_path / "scene").exists()
