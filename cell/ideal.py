"""Ideal sensing: the simulator's truth as the cell's senses (`IdealSensing`), and a flat-support packer on it.

Not the episode loop (that one perceives and plans with the policy); this one hands the
simulator's truth to the motion layer, so what it measures is the cell itself: where a
commanded placement really ends up, how long it takes, what collides.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from cell.robot.payload import Payload
from cell.robot.picking import PickOutcome
from cell.robot.placing import Grasp, PlaceOutcome
from cell.scene.bins import BinFrame
from cell.scene.truth import TrueBox

if TYPE_CHECKING:
    from cell.robot.suction import Suction
    from cell.sim import Cell

GAP = 0.006  # m between placed boxes
SUPPORT = 0.5  # share of the footprint resting on the top it sits on (the centre always does)
LEVEL = 0.002  # m: cells this close to the resting height count as support


class IdealSensing:
    """What perception would see were it perfect (a part of `cell.sim.Cell`): the pickable boxes,
    the grasp and the payload from the truth, for tests, `bench cell` and `run_cycles` only."""

    model: mujoco.MjModel
    data: mujoco.MjData
    suction: Suction
    box_bodies: np.ndarray
    box_geoms: np.ndarray

    def true_pick_candidates(self, max_tilt_deg: float = 30.0) -> list[TrueBox]:
        """Ideal sensing's choice of pickable boxes in the source bin, best first.

        Top face within `max_tilt_deg` of level (picked along its normal, `TrueBox.up`) and
        nothing above the cup's footprint; boxes with nothing over them at all first, then
        those without side contacts (not wedged against walls or neighbours), then by how
        much lies under other boxes, then the highest.
        """
        d = self.data
        wedged = set()
        for k in range(d.ncon):
            c = d.contact[k]
            if abs(c.frame[2]) < 0.7:
                wedged.update(int(i) for i in np.flatnonzero(np.isin(self.box_geoms, (c.geom1, c.geom2))))
        scored = []
        for b in self.true_boxes():
            if b.location != "source" or b.tilt_deg > max_tilt_deg:
                continue
            cup_covered, face_covered = self._covered(b)
            if not cup_covered:
                scored.append(((face_covered > 0, b.index in wedged, face_covered, -b.top_center[2]), b))
        return [b for _, b in sorted(scored, key=lambda sb: sb[0])]

    def _covered(self, box: TrueBox) -> tuple[bool, int]:
        """(cup footprint covered, other points covered): rays cast down that hit another body
        above the point first.

        The cup's footprint is its centre and four points on the lip; the other points are
        a 3 x 3 grid over the top face and the bottom face's corners (inset 1 cm), so a
        neighbour lying over the low side of a tilted box counts too.
        """
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, box.quat)
        rot = rot.reshape(3, 3)
        a1, a2 = [rot[:, k] for k in range(3) if k != box.up_axis]
        half = np.maximum(np.array(box.footprint) / 2 - 0.01, 0.0)
        r, up = self.suction.lip_radius, box.up
        top, bottom = box.pos + up * box.height / 2, box.pos - up * box.height / 2
        cup = [top + du * a1 + dv * a2 for du, dv in ((0, 0), (r, 0), (-r, 0), (0, r), (0, -r))]
        face = [top + u * half[0] * a1 + v * half[1] * a2 for u in (-1, 0, 1) for v in (-1, 0, 1)]
        low = [bottom + u * half[0] * a1 + v * half[1] * a2 for u in (-1, 1) for v in (-1, 1)]
        blocked = [self._blocked(box, p, up) for p in cup]  # along the cup's approach
        blocked += [self._blocked(box, p, np.array([0.0, 0.0, 1.0])) for p in face + low]
        return any(blocked[: len(cup)]), sum(blocked[len(cup) :])

    def _blocked(self, box: TrueBox, point: np.ndarray, up: np.ndarray) -> bool:
        """Whether a ray coming down along -up onto `point` hits another body before it."""
        geomid = np.zeros(1, dtype=np.int32)
        dist = mujoco.mj_ray(self.model, self.data, point + up, -up, None, 1, -1, geomid)
        if geomid[0] < 0 or self.model.geom_bodyid[geomid[0]] == self.box_bodies[box.index]:
            return False
        return dist < 1.0 - 1e-3

    def true_grasp(self) -> Grasp:
        """Ideal sensing: the held box's true pose in the hand."""
        if self.suction.held is None:
            raise RuntimeError("true_grasp: no box is held")
        box = self.true_box(self.suction.held)
        pos, rot = self.tcp_pose()
        tool_yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        return Grasp(offset=rot.T @ (box.bottom_center - pos), yaw=box.yaw - tool_yaw, footprint=box.footprint)

    def true_payload(self) -> Payload:
        """Ideal sensing: the held box's true mass and centre of mass (TCP frame)."""
        if self.suction.held is None:
            raise RuntimeError("true_payload: no box is held")
        pos, rot = self.tcp_pose()
        body = self.box_bodies[self.suction.held]
        return Payload(float(self.model.body_mass[body]), rot.T @ (self.data.xipos[body] - pos))


@dataclass(frozen=True)
class Slot:
    bottom_center: np.ndarray  # world
    yaw: float  # 0 or pi/2


class FlatPacker:
    """Lowest, then front-most, then left-most slot with mostly flat support, yaw 0 or 90 deg."""

    def __init__(self, frame: BinFrame):
        self.frame = frame
        self.height = np.zeros(frame.grid[:2])  # m above the bin floor, from true final poses

    def slot(self, footprint: tuple[float, float], height: float) -> Slot | None:
        best = None
        for yaw, (l, w) in ((0.0, footprint), (np.pi / 2, footprint[::-1])):
            found = self._lowest(l, w, height)
            if found is not None and (best is None or found[0] < best[0]):
                best = (found[0], found[1], l, w, yaw)
        if best is None:
            return None
        (z, y, x), _, l, w, yaw = best
        cell = self.frame.cell
        corner = self.frame.origin + np.array([x * cell, y * cell, z])
        return Slot(corner + np.array([(GAP + l) / 2, (GAP + w) / 2, 0.0]), yaw)

    def _lowest(self, l: float, w: float, height: float) -> tuple[tuple, None] | None:
        cell = self.frame.cell
        nl, nw = (int(np.ceil((e + GAP) / cell)) for e in (l, w))
        if nl > self.height.shape[0] or nw > self.height.shape[1]:
            return None
        windows = np.lib.stride_tricks.sliding_window_view(self.height, (nl, nw))  # (x, y, nl, nw)
        z = windows.max(axis=(2, 3))
        resting = windows >= z[:, :, None, None] - LEVEL
        ok = (z + height <= self.frame.inner_size[2]) & (resting.mean(axis=(2, 3)) >= SUPPORT) & resting[:, :, nl // 2, nw // 2]
        if not ok.any():
            return None
        xs, ys = np.nonzero(ok)
        keys = sorted(zip(np.round(z[xs, ys], 3).tolist(), ys.tolist(), xs.tolist()))
        return (tuple(keys[0]), None)

    def record(self, bottom_center: np.ndarray, extent_xy: np.ndarray, height: float) -> None:
        """Mark the true footprint (world-axis extent) of a placed box as occupied up to its top."""
        cell = self.frame.cell
        lo = bottom_center[:2] - extent_xy / 2 - GAP / 2 - self.frame.origin[:2]
        hi = bottom_center[:2] + extent_xy / 2 + GAP / 2 - self.frame.origin[:2]
        x0, y0 = np.maximum(np.floor(lo / cell + 1e-6).astype(int), 0)
        x1, y1 = np.ceil(hi / cell - 1e-6).astype(int)
        top = bottom_center[2] - self.frame.origin[2] + height
        self.height[x0:x1, y0:y1] = np.maximum(self.height[x0:x1, y0:y1], top)


@dataclass(frozen=True)
class Cycle:
    box: int
    pick: PickOutcome
    place: PlaceOutcome
    target: Slot
    failed_picks: tuple[str, ...]  # kinds of the picks so far that did not hold (e.g. "drop": the cup let go)
    cell_wall_s: float  # wall-clock seconds inside the cell (IK + physics) for this cycle, failed picks included
    position_error: float  # m, true bottom-face centre after settling vs target
    yaw_error_deg: float  # modulo 180 deg
    penetration: float  # m, deepest box interpenetration in the scene at rest


def run_cycles(cell: Cell, n: int, max_attempts: int = 6) -> list[Cycle]:
    """n pick -> station -> place cycles of different boxes with ideal sensing."""
    packer = FlatPacker(cell.packing_bin_frame())
    cycles: list[Cycle] = []
    failed: list[str] = []
    while len(cycles) < n:
        wall = 0.0
        tried: set[int] = set()
        for _ in range(max_attempts):  # a failed pick moves the pile: look again, at other boxes
            fitting = []
            for b in cell.true_pick_candidates():
                slot = packer.slot(b.footprint, b.height)
                if b.index not in tried and slot is not None and cell.can_reach(b.top_center, b.yaw, b.up):
                    top = float(slot.bottom_center[2]) + b.height
                    fitting.append((round(top, 2), b.footprint[0] * b.footprint[1], b))
            if not fitting:
                raise RuntimeError(f"after {len(cycles)} cycles no pickable box fits the packing bin")
            box = min(fitting, key=lambda f: f[:2])[2]  # lowest resulting top, then smallest: flat layers
            t0 = time.perf_counter()
            pick = cell.pick(box.index, box.top_center, box.yaw, box.up)
            wall += time.perf_counter() - t0
            if pick.ok:
                break
            failed.append(str(pick.failure))
            tried.add(box.index)
        else:
            raise RuntimeError(f"{max_attempts} picks in a row failed, last: {pick}")
        t0 = time.perf_counter()
        cell.present_at_station()
        wall += time.perf_counter() - t0
        grasp = cell.true_grasp()
        cell.tell_payload(cell.true_payload())
        slot = packer.slot(grasp.footprint, grasp.height)
        if slot is None:
            raise RuntimeError("the held box fits nowhere")
        t0 = time.perf_counter()
        place = cell.place(slot.bottom_center, slot.yaw, grasp)
        wall += time.perf_counter() - t0
        final = place.final
        packer.record(final.bottom_center, final.extent_xy, final.height)
        yaw_err = abs((final.yaw - slot.yaw + np.pi / 2) % np.pi - np.pi / 2)
        cycles.append(Cycle(
            box=int(pick.box), pick=pick, place=place, target=slot, failed_picks=tuple(failed), cell_wall_s=wall,
            position_error=float(np.linalg.norm(final.bottom_center - slot.bottom_center)),
            yaw_error_deg=float(np.rad2deg(yaw_err)), penetration=cell.max_penetration(),
        ))
    return cycles
