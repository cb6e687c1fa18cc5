"""The cell's scene as a standalone MJCF folder (`gopt-cell scene`): `cell.xml` and the asset
files it names, loadable with `python -m mujoco.viewer --mjcf=DIR/cell.xml`.

The scene is the one an episode starts from: `Cell(config, seed)` draws the seed's pile,
drops it and lets it settle; each box body's pose in the file is its settled pose (the free
joints' default `qpos0`), and the keyframe `settled` holds the whole start state (boxes
settled, the arm at home with its actuators holding it there). The collision groups
`compile_model` assigns on the compiled model (robot vs. static vs. boxes) are written into
the geoms, so the file simulates like the cell does.

The folder is written next to its final place and renamed into it, so a failed export leaves
no half folder; an existing export at `out_dir` is replaced, any other non-empty folder refused.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from cell.config import CellConfig
from cell.records import check_out_dir
from cell.scene.compose import compose
from cell.sim import Cell
from policy.errors import InputError

SCENE_FILE = "cell.xml"
KEYFRAME = "settled"


@dataclass(frozen=True)
class SceneExport:
    path: Path  # DIR/cell.xml
    seed: int
    boxes: int
    assets: int  # asset files written next to the MJCF
    box_qpos: np.ndarray  # (boxes, 7): each box's settled position and quaternion (wxyz)


def check_scene_dir(out_dir: str | Path) -> Path:
    """InputError unless `out_dir` can take an export: a new or empty folder, or an earlier
    export (a folder with `cell.xml`), which the new one replaces."""
    out = check_out_dir(out_dir)
    if out.exists() and any(out.iterdir()) and not (out / SCENE_FILE).is_file():
        raise InputError(f"output folder {out} is not empty and holds no scene export ({SCENE_FILE}); "
                         "choose a new folder")
    return out


def scene_xml(cell: Cell) -> tuple[str, dict[str, bytes], np.ndarray]:
    """The MJCF of `cell` as it stands (boxes where they are, arm where it is), its assets, and
    the boxes' (n, 7) free-joint poses."""
    config = cell.config
    arena, names = compose(config, cell.boxes_spec)  # deterministic: the model the cell compiled
    xml, assets = arena.to_xml_string(), arena.get_assets()
    spec = mujoco.MjSpec.from_string(xml, assets=assets)
    compiled = spec.compile()
    m, d = cell.model, cell.data
    if (compiled.nq, compiled.ngeom, compiled.nu) != (m.nq, m.ngeom, m.nu):
        raise RuntimeError("the recomposed scene does not match the cell's model")
    for geom in spec.geoms:  # compile_model's collision groups, from the cell's own model
        g = compiled.bind(geom).id
        geom.contype, geom.conaffinity = int(m.geom_contype[g]), int(m.geom_conaffinity[g])
    poses = []
    for name, body_id in zip(names.boxes, cell.box_bodies):
        a = m.jnt_qposadr[m.body_jntadr[body_id]]
        pos, quat = d.qpos[a:a + 3].copy(), d.qpos[a + 3:a + 7].copy()
        body = spec.body(name)
        body.pos, body.quat = pos, quat
        poses.append(np.r_[pos, quat])
    key = spec.add_key()
    key.name, key.qpos, key.ctrl = KEYFRAME, d.qpos.copy(), d.ctrl.copy()
    return spec.to_xml(), assets, np.array(poses).reshape(-1, 7)


def export_scene(config: CellConfig, seed: int, out_dir: str | Path) -> SceneExport:
    """Build the cell for `seed` (the pile dropped and settled) and write it to `out_dir`."""
    out = check_scene_dir(out_dir)
    cell = Cell(config, seed=seed)
    xml, assets, poses = scene_xml(cell)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        for name, data in assets.items():
            target = tmp / name
            if target.resolve().parent != tmp.resolve():
                raise RuntimeError(f"asset name {name!r} leaves the export folder")
            target.write_bytes(data)
        (tmp / SCENE_FILE).write_text(xml)
        os.chmod(tmp, 0o755)  # mkdtemp's folder is private; an export is an ordinary folder
        if out.exists():  # an earlier export (checked above): moved aside, then removed
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
            os.rename(out, old / "scene")
            try:
                os.rename(tmp, out)
            except BaseException:
                os.rename(old / "scene", out)  # the earlier export back in its place
                raise
            finally:
                shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return SceneExport(out / SCENE_FILE, seed, len(cell.boxes_spec), len(assets), poses)
