"""The scene's truth (true boxes, contacts, MuJoCo's warnings): read only to judge and to record."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from cell.scene.bins import footprint_extent_xy, on_shelf, over_bin

if TYPE_CHECKING:
    from cell.config import CellConfig
    from cell.robot.suction import Suction

# `SceneTruth.physics_warnings` kinds for NaN or huge positions, velocities or accelerations: the
# simulation went unstable and MuJoCo reset it, so what followed is no episode
UNSTABLE_WARNINGS = ("badqpos", "badqvel", "badqacc")


@dataclass(frozen=True)
class TrueBox:
    """Ground truth for one box. `size` is along the box frame's axes."""

    index: int
    pos: np.ndarray  # centre, world
    quat: np.ndarray  # wxyz
    size: np.ndarray  # full edges (3,)
    up_axis: int  # box axis closest to world up
    footprint: tuple[float, float]  # edges along the other two axes, in axis order
    height: float
    yaw: float  # rad, of the first footprint axis, in [-pi/2, pi/2)
    tilt_deg: float  # angle between up_axis and world z
    speed: float  # m/s of the centre
    location: str  # "source", "packing", "held", "staging" (on the shelf), "elsewhere"

    @property
    def up(self) -> np.ndarray:
        """Outward normal of the top face (world)."""
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, self.quat)
        axis = rot.reshape(3, 3)[:, self.up_axis]
        return axis if axis[2] > 0 else -axis

    @property
    def extent_xy(self) -> np.ndarray:
        """World-axis footprint of the box seen from above (its yaw taken into account)."""
        return footprint_extent_xy(self.footprint, self.yaw)

    @property
    def top_center(self) -> np.ndarray:
        """Centre of the top face (on the face, also when the box is tilted)."""
        return self.pos + self.up * self.height / 2

    @property
    def bottom_center(self) -> np.ndarray:
        """Centre of the bottom face (opposite the top face)."""
        return self.pos - self.up * self.height / 2


class SceneTruth:
    """The simulator's true state of the boxes (a part of `cell.sim.Cell`): the judges' and the
    records' reads, never the cell's decisions (tests/test_truth_reads.py)."""

    config: CellConfig
    suction: Suction
    model: mujoco.MjModel
    data: mujoco.MjData
    box_bodies: np.ndarray
    box_geoms: np.ndarray
    box_vadr: np.ndarray

    def true_boxes(self) -> list[TrueBox]:
        return [self.true_box(i) for i in range(len(self.box_bodies))]

    def true_box(self, i: int) -> TrueBox:
        d = self.data
        body = self.box_bodies[i]
        rot = d.xmat[body].reshape(3, 3)
        size = 2 * self.model.geom_size[self.box_geoms[i]].copy()
        up = int(np.argmax(np.abs(rot[2])))
        a1, a2 = [k for k in range(3) if k != up]
        axis = rot[:, a1]
        yaw = float((np.arctan2(axis[1], axis[0]) + np.pi / 2) % np.pi - np.pi / 2)
        v = self.box_vadr[i]
        return TrueBox(
            index=i, pos=d.xpos[body].copy(), quat=d.xquat[body].copy(), size=size, up_axis=up,
            footprint=(float(size[a1]), float(size[a2])), height=float(size[up]), yaw=yaw,
            tilt_deg=float(np.rad2deg(np.arccos(min(1.0, abs(rot[2, up]))))),
            speed=float(np.linalg.norm(d.qvel[v : v + 3])), location=self._location(i),
        )

    def _location(self, i: int) -> str:
        if self.suction.held == i:
            return "held"
        p = self.data.xpos[self.box_bodies[i]]
        for name in ("source", "packing"):
            if over_bin(self.config, name, p):
                return name
        return "staging" if on_shelf(self.config, p) else "elsewhere"

    def box_contacts(self, i: int) -> list[tuple[str, float]]:
        """(other geom name, normal force N) for every contact of box i now."""
        d, out, wrench = self.data, [], np.zeros(6)
        g = self.box_geoms[i]
        for k in range(d.ncon):
            c = d.contact[k]
            if g in (c.geom1, c.geom2):
                mujoco.mj_contactForce(self.model, d, k, wrench)
                other = c.geom2 if c.geom1 == g else c.geom1
                out.append((self.model.geom(other).name, float(abs(wrench[0]))))
        return out

    def max_penetration(self) -> float:
        """Deepest interpenetration (m) between a box and anything, now.

        Sleeping bodies skip collision detection, so the contacts are recomputed on a
        scratch copy of the state with sleeping off; the simulation is not touched.
        """
        m, scratch = self.model, copy.copy(self.data)
        flags = m.opt.enableflags
        m.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        try:
            mujoco.mj_kinematics(m, scratch)
            mujoco.mj_collision(m, scratch)
        finally:
            m.opt.enableflags = flags
        geoms = scratch.contact.geom[: scratch.ncon]
        involves_box = np.isin(geoms, self.box_geoms).any(axis=1)
        dist = scratch.contact.dist[: scratch.ncon][involves_box]
        return float(max(0.0, -dist.min())) if dist.size else 0.0

    def physics_warnings(self) -> dict[str, int]:
        """MuJoCo's warnings (`mjData.warning`) since the cell was built, by kind, only those
        that fired: e.g. {"contactfull": 3}. The bad-value kinds (UNSTABLE_WARNINGS) mean the
        simulation went unstable and MuJoCo reset it, which also cleared the earlier counts."""
        return {mujoco.mjtWarning(i).name.removeprefix("mjWARN_").lower(): int(w.number)
                for i, w in enumerate(self.data.warning) if w.number}


def instability(warnings: dict[str, int]) -> str:
    """What an episode's end detail says of `SceneTruth.physics_warnings()` that went unstable ("" if none did)."""
    bad = [f"{kind} x{n}" for kind, n in warnings.items() if kind in UNSTABLE_WARNINGS]
    return f"physics went unstable ({', '.join(bad)}): MuJoCo reset the simulation" if bad else ""
