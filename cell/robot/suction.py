"""The suction cup: a weld equality per box, switched through `data.eq_active`.

Sealing (`try_seal`) needs the cup to touch a box (a physical contact between the cup
pad and the box), the touched face to be a top face (normal within `max_face_tilt_deg`
of world up, within `max_tilt_deg` of the cup axis) and the cup's circular footprint
to lie on that face.
At activation the weld's `eq_data` is written with the current relative pose
(anchor = cup centre in the box frame, relpose = that point in the tool frame and the
relative orientation), so the box is held where it is, without a jump; the pad's own
contact is switched off while the weld holds (it would fight the weld).

While holding, `track_load` low-passes the weld's constraint force (pull along the cup axis
and moment at the cup) over `seal_response_s` every physics step, and `check_hold` drops
the box when that load passes the cup's pull or peel-moment limit, as a real cup lets go.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from cell.config import SuctionConfig
from cell.robot.force_torque import norm3
from cell.scene.compose import SceneNames


@dataclass(frozen=True)
class SealResult:
    box: int | None  # index of the held box, None if no seal
    reason: str  # "sealed" or why not


class Suction:
    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, names: SceneNames, config: SuctionConfig):
        self.model, self.data, self.config = model, data, config
        self.cup_geom = model.geom(names.cup_geom).id
        self.tool_body = model.body(names.tool_body).id
        self.tcp_site = model.site(names.tcp_site).id
        self.lip_radius = float(model.geom(names.cup_geom.replace("/cup", "/cup_lip")).size[0])
        self.box_geoms = np.array([model.geom(n).id for n in names.boxes])
        self.box_bodies = np.array([model.body(n).id for n in names.boxes])
        self.welds = np.array([model.equality(n).id for n in names.welds])
        self.pad_collision = (int(model.geom_contype[self.cup_geom]), int(model.geom_conaffinity[self.cup_geom]))
        self.held: int | None = None
        self.load = (0.0, 0.0)  # (pull N, moment N m) the seal feels: `track_load`
        tau = config.seal_response_s
        self._load_alpha = 1.0 - float(np.exp(-model.opt.timestep / tau)) if tau > 0 else 1.0

    def touching(self) -> list[int]:
        """Indices of boxes in contact with the cup pad now."""
        d = self.data
        geoms = d.contact.geom[: d.ncon]
        pairs = geoms[(geoms == self.cup_geom).any(axis=1)]
        if not pairs.size:
            return []
        return [int(i) for i in np.flatnonzero(np.isin(self.box_geoms, pairs))]

    def seal_problem(self, box: int) -> str | None:
        """Why the cup cannot seal on `box` right now, or None if it can."""
        d, cfg = self.data, self.config
        body = self.box_bodies[box]
        rot = d.xmat[body].reshape(3, 3)
        half = self.model.geom_size[self.box_geoms[box]]
        cup_axis = d.site_xmat[self.tcp_site].reshape(3, 3)[:, 2]
        normals = np.concatenate([rot.T, -rot.T])  # outward face normals, rows: +x +y +z -x -y -z
        face = int(np.argmax(normals @ -cup_axis))
        normal = normals[face]
        if normal[2] < np.cos(np.deg2rad(cfg.max_face_tilt_deg)):
            return f"touched face is not a top face (tilt {np.rad2deg(np.arccos(np.clip(normal[2], -1, 1))):.0f} deg)"
        if normal @ -cup_axis < np.cos(np.deg2rad(cfg.max_tilt_deg)):
            return "cup axis not normal to the face"
        axis = face % 3
        local = rot.T @ (d.site_xpos[self.tcp_site] - d.xpos[body])
        gap = abs(local[axis]) - half[axis]
        if gap > cfg.touch_distance:
            return f"cup {gap * 1e3:.1f} mm off the face"
        in_plane = [k for k in range(3) if k != axis]
        if any(abs(local[k]) > half[k] - self.lip_radius for k in in_plane):
            return "cup footprint not on the face"
        return None

    def try_seal(self) -> SealResult:
        touched = self.touching()
        if not touched:
            return SealResult(None, "cup touches no box")
        problems = []
        for box in touched:
            problem = self.seal_problem(box)
            if problem is None:
                self._activate(box)
                return SealResult(box, "sealed")
            problems.append(f"box {box}: {problem}")
        return SealResult(None, "; ".join(problems))

    def _activate(self, box: int) -> None:
        d, m = self.data, self.model
        body, weld = self.box_bodies[box], self.welds[box]
        p1, r1, q1 = d.xpos[self.tool_body], d.xmat[self.tool_body].reshape(3, 3), d.xquat[self.tool_body]
        p2, r2, q2 = d.xpos[body], d.xmat[body].reshape(3, 3), d.xquat[body]
        cup = d.site_xpos[self.tcp_site]
        anchor = r2.T @ (cup - p2)  # weld point in the box frame
        rel_quat, q1_inv = np.zeros(4), np.zeros(4)
        mujoco.mju_negQuat(q1_inv, q1)
        mujoco.mju_mulQuat(rel_quat, q1_inv, q2)
        m.eq_data[weld, 0:3] = anchor
        m.eq_data[weld, 3:6] = r1.T @ (p2 + r2 @ anchor - p1)
        m.eq_data[weld, 6:10] = rel_quat
        m.eq_data[weld, 10] = 1.0  # torquescale
        d.eq_active[weld] = 1
        self.load = (0.0, 0.0)
        # the weld now carries the box: the pad's contact with it would only fight the weld
        m.geom_contype[self.cup_geom] = m.geom_conaffinity[self.cup_geom] = 0
        self.held = box

    def enable_pad(self) -> None:
        """Let the cup pad touch boxes again (call once the tool has left the released box)."""
        self.model.geom_contype[self.cup_geom], self.model.geom_conaffinity[self.cup_geom] = self.pad_collision

    def release(self) -> int | None:
        box, self.held = self.held, None
        if box is not None:
            self.data.eq_active[self.welds[box]] = 0
            # A box held still would be put to sleep the moment the weld lets go, hanging in
            # the air; restart its awake countdown (MuJoCo's value for a fully awake tree)
            # so gravity gets it moving first.
            tree = self.model.body_treeid[self.box_bodies[box]]
            self.data.tree_asleep[tree] = min(int(self.data.tree_asleep[tree]), -(1 + mujoco.mjMINAWAKE))
        return box

    def hold_load(self) -> tuple[float, float]:
        """Pull (N, along the cup axis; negative when the box is pressed into the cup) and moment (N m) at the cup."""
        if self.held is None:
            return 0.0, 0.0
        d = self.data
        if d.ne < 6:  # equality rows come first in the constraint arrays; one weld is active
            return 0.0, 0.0
        f = d.efc_force[:6]
        (fx, fy, fz), (ax, ay, az) = f[:3].tolist(), d.site_xmat[self.tcp_site, 2::3].tolist()  # the cup axis: z column
        # rotational rows act on the quaternion residual (half the angle): their force is 2x the torque.
        # The dot product written out, the same bits as `f[:3] @ cup_axis` (it sums in order)
        return fx * ax + fy * ay + fz * az, norm3(f[3:6]) / 2

    def track_load(self) -> None:
        """One physics step of the load the seal feels (`load`): the weld's force, low-passed."""
        a, (pull, moment) = self._load_alpha, self.hold_load()
        self.load = (self.load[0] + a * (pull - self.load[0]), self.load[1] + a * (moment - self.load[1]))

    def check_hold(self) -> str | None:
        """Drop the box if the load the seal feels exceeds the cup's limits; returns why, or None.

        A pressed cup (box pushed into it) does not peel; pull and peel moment break the seal.
        """
        pull, moment = self.load
        force, peel = self.config.force_limit, self.config.moment_limit
        if pull > force:
            self.release()
            return f"suction pull {pull:.0f} N > {force:.0f} N"
        if pull > 0 and moment > peel:
            self.release()
            return f"suction moment {moment:.2f} N m > {peel:.2f} N m"
        return None
