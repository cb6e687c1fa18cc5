"""The episode's senses: the cameras' looks (each bin, the look after a lift), the station's measurement and check.

The station measures the box in the cup without the arm's own links (`measure_in_hand`). It
holds the box `motion.station_box_gap` above the camera from the catalog's longest edge
(`scene.bins.station_height`): with a 30 cm catalog the TCP stands 1.26 m up and the arm's
shoulder (the base on its 1 m pedestal) 10 cm under the cup plane, in the view's corner, where
`measure_box` took it for the box reaching the image border (every large catalog's
`unmeasurable`, the seeds 0-4 run of docs/big-boxes.md). The robot knows its links' depth in
that view from its model at its joints (`CameraRenderer.own_depth` of `Cell.arm_links`, the arm
without the tool), and `measure_box` takes them out. A box that still reaches the image border,
or the arm's pixels, is shown `further_m` higher (half that where the arm does not reach so
high), where the view is wider; what the station says then is the measurement, or why it could
not measure (both looks named).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

from cell.cameras import camera_id, camera_intrinsics, camera_pose
from cell.ground_truth import SLIVER_M, true_heightmap
from cell.robot.payload import measured_payload
from cell.robot.placing import Grasp
from cell.scene.bins import rim_z, source_interior
from cell.episode.recording import mm
from perception.bin_map import build_map
from perception.camera import DepthFrame, Pose, region_mask
from perception.carry import came_along
from perception.heightmap import HeightmapResult, build_heightmap, close_gaps
from perception.measure import BORDER, HIDDEN, BoxMeasurement, measure_box
from perception.picking import TopFace
from perception.station_check import StationCorrection, lip_centre
from perception.temporal import expose
from perception.tool_path import SeenSurface, tube_meets


# the arm's check of the source camera's view before a look (`EpisodeSensing.source_clear`):
# its silhouette at this fraction of the camera's resolution, widened by these pixels (4-7 mm
# each, from a heaped pile's top to the bin's floor)
CLEAR_VIEW_SCALE = 4
CLEAR_VIEW_PAD_PX = 2


@dataclass(frozen=True)
class BinView:
    """The packing bin as one look saw it, and what the judge reads beside it."""

    packing: list[DepthFrame]
    hm: HeightmapResult
    planned_on: np.ndarray  # the map the policy plans on (gaps closed)
    truth: np.ndarray  # the true heightmap (judging only)
    deep: np.ndarray  # the same of the boxes reaching more than `SLIVER_M` into a cell: under-reads are judged on it
    memory_record: dict[str, Any] | None


class EpisodeSensing:
    """What the episode sees and measures (a part of `Episode`): every frame through the sensor
    noise, the robot's own pixels filtered out where asked."""

    def look(self, camera: str, self_filter: bool = False) -> DepthFrame:
        """A depth frame from `camera`: exposures of the still scene averaged until the depth
        noise falls to the cameras' target (each exposure with fresh sensor noise). With
        `self_filter`, the pixels where the robot sees itself are missing."""
        cams = self.cell_config.cameras
        c = getattr(cams, camera)
        scene = self.cameras.render(self.cell.data, camera, c.width, c.height)
        frame = expose(lambda: self.noise.frame(scene), cams.exposure_target_noise_m, cams.max_exposures)
        if not self_filter:
            return frame
        own = self.cameras.silhouette(self.cell.data, camera, c.width, c.height, self.cell.robot_geoms,
                                      self.perception.carry.self_padding_px)
        return replace(frame, depth=np.where(own, 0.0, frame.depth).astype(frame.depth.dtype))

    def pile_reach(self) -> float:
        """m beyond the source bin's inner walls that a look at the pile reads: the walls, and a
        box perched on one (`perception.picking.pile_top`)."""
        return self.cell_config.bins.source.wall_thickness + self.cell.catalog.max_edge / 2

    def source_clear(self, q: np.ndarray) -> bool:
        """Whether the arm at joint angles `q` leaves the source camera's view clear for a look
        at the pile: its own model rendered there (`CameraRenderer.silhouette`, at
        1/`CLEAR_VIEW_SCALE` of the camera's resolution, padded by `CLEAR_VIEW_PAD_PX`) covers no
        pixel of what the look reads (the bin and `pile_reach` around it), up to the catalog's
        longest edge over the pile's top as last measured (a box put back may lie on it). The
        arm just beside the wall, read as a box perched on it, raised every transfer over the
        pile out of reach (e-commerce, 15 `ik` attempts in 60 episodes against 4)."""
        c = self.cell_config.cameras.source
        width, height = c.width // CLEAR_VIEW_SCALE, c.height // CLEAR_VIEW_SCALE
        own = self.cameras.silhouette(self.cell.arm_at(q), "source", width, height, self.cell.robot_geoms, CLEAR_VIEW_PAD_PX)
        lo, hi = source_interior(self.cell_config)
        lo, hi = lo - self.pile_reach(), hi + self.pile_reach()
        top = max(rim_z(self.cell_config, "source"), self.cell.pile_top) + self.cell.catalog.max_edge
        top = min(top, c.pos[2] - 0.1)  # nothing the look needs lies nearer the camera
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (self.cell_config.bins.table_height, top)])
        cam = camera_id(self.cell.model, "source")
        seen = region_mask(corners, camera_intrinsics(self.cell.model, cam, width, height), camera_pose(self.cell.data, cam))
        return not np.any(own & seen)

    def look_after_lift(self, before: DepthFrame, face: TopFace, moved: np.ndarray) -> str:
        """The look down after a lift: what rose with the box in the cup since `before`, the
        look its `face` was picked on ("" for nothing); the cup has moved it `moved` (world)
        sideways since its first look."""
        cup_z = float(self.cell.tcp_pose()[0][2] - self.source_grid.pose.t[2])  # from the joints
        return came_along(before, self.look("source", self_filter=True), self.source_grid, face, cup_z,
                          self.cell.catalog.max_edge, self.perception.carry,
                          moved=self.source_grid.pose.R.T @ moved).reason

    def tube_clear(self, frame: DepthFrame, cup: np.ndarray) -> Callable[[np.ndarray], bool] | None:
        """Whether the tool's tube, its cup at `cup` (world) along an axis (world, from the cup
        up), stays out of the pile `frame` saw; None with the check off."""
        cfg = self.perception.tool_path
        if not cfg.check:
            return None
        surface, tube = SeenSurface(frame, self.source_grid, cfg.cell_m), self.cell.tube()
        return lambda axis: tube_meets(surface, cup, axis, tube, cfg) < cfg.min_points

    def look_again_at(self, cup: np.ndarray, higher_at: np.ndarray | None) -> np.ndarray | None:
        """Where (world xy) to hold a box picked at `cup` for a second look, with something
        higher against its face at `higher_at`: `again_offset_m` from the source camera's
        nadir, on the side away from it; None for no second look."""
        carry = self.perception.carry
        if higher_at is None or not carry.look_again:
            return None
        side = np.asarray(higher_at[:2]) - np.asarray(cup[:2])
        nadir = np.asarray(self.cell_config.cameras.source.pos[:2], dtype=float)
        return nadir - carry.again_offset_m * side / max(float(np.linalg.norm(side)), 1e-9)

    def look_into_packing_bin(self) -> list[DepthFrame]:
        """A frame from each packing-bin camera (`cameras.packing_views`), fused by the heightmap."""
        return [self.look(name) for name in self.cell_config.cameras.packing_views]

    def look_at_bin(self) -> BinView | str:
        """The packing cameras' look fused into the map (with the placement memory where on), or
        why the episode ends (`no_heightmap`)."""
        packing = self.look_into_packing_bin()
        memory_record = None
        if self.heightmap_config.memory:  # the frames fused with the robot's placement memory (perception.bin_map)
            mapped = build_map(packing, self.grid, self.memory, self.heightmap_config)
            hm, self.memory, memory_record = mapped.heightmap, mapped.memory, mapped.record()
        else:
            hm = build_heightmap(packing, self.grid, self.heightmap_config)
        if not hm.ok:
            return f"no_heightmap: {hm.reason}"
        truth = true_heightmap(self.cell.true_boxes(), self.frame)
        deep = true_heightmap(self.cell.true_boxes(), self.frame, SLIVER_M)
        if memory_record is not None:  # judging: how far the map reads below the truth (beyond its rounding)
            memory_record["under_max_mm"] = mm(max(0.0, -float((hm.heightmap * self.frame.cell - deep).min())
                                                    - hm.round_margin_m))
        planned_on = close_gaps(hm.heightmap, self.heightmap_config.close_gaps_cells, self.bin_size[2])
        return BinView(packing, hm, planned_on, truth, deep, memory_record)

    def check_station(self) -> None:
        """The empty cup shown to the station camera as far from it as a box face is measured
        (the usual height) and as near (lowered by the largest box edge): where it sees the lip's
        centre is its calibration's error at those distances (`perception.station_check`). Where
        it sees too little of the lip, offsets stay as measured and the record says why."""
        cam_z, looks = self.cell_config.cameras.station.pos[2], []
        for lower in (self.cell.catalog.max_edge, 0.0):
            self.cell.present_at_station(lower)
            pos, rot = self.cell.tcp_pose()
            centre = lip_centre(self.look("station"), Pose(rot, pos), self.cell_config.suction.cup_diameter / 2)
            if centre is None:
                self.station_check = {"failed": f"the station camera saw too little of the cup's lip "
                                                f"{1000 * (pos[2] - cam_z):.0f} mm away"}
                return
            looks.append((pos[2] - cam_z, centre))
        self.station = StationCorrection.from_looks(*looks)
        self.station_check = {"shift_mm": [mm(v) for v in self.station.shift],
                              "tilt_mm_per_m": [mm(v) for v in self.station.tilt]}

    def tell_measured(self, m: BoxMeasurement) -> None:
        """The controller told the measured box's payload (cell.robot.payload)."""
        self.cell.tell_payload(measured_payload(self.cell.catalog, self.cell_config.pile.density,
                                                (m.length, m.width, m.height), m.offset))

    def grasp(self, m: BoxMeasurement) -> Grasp:
        """The box in the cup as the station measured it; measure_box's yaw is in the cup's xy
        plane, whose y axis is the world's yaw - 90 deg."""
        return Grasp(offset=np.array([m.offset[0], m.offset[1], m.height]), yaw=-m.yaw, footprint=(m.length, m.width))

    def measure(self) -> BoxMeasurement:
        m = measure_in_hand(self)  # the arm's links out of the view, a box the view cuts shown from further away
        if not (m.ok and self.station):
            return m
        error = self.station.at(self.face_distance(m))
        return replace(m, offset=m.offset - error[:2], height=m.height - error[2])

    def face_distance(self, m: BoxMeasurement) -> float:
        """From the station camera to the bottom face of the box it measured (m)."""
        return self.station_tcp[2] - m.height - self.cell_config.cameras.station.pos[2]


def look_and_measure(ep: EpisodeSensing, cfg) -> BoxMeasurement:
    """The box in the cup as the station camera sees it from where the arm holds it now."""
    pos, rot = ep.cell.tcp_pose()  # the robot knows its TCP from its joint encoders
    ep.station_tcp = pos
    cam = ep.cell_config.cameras.station
    own = None
    if cfg.self_filter_m > 0:
        own = ep.cameras.own_depth(ep.cell.data, "station", cam.width, cam.height, ep.cell.arm_links())
    return measure_box(ep.look("station"), Pose(rot, pos), cfg, own=own)


def measure_in_hand(ep: EpisodeSensing) -> BoxMeasurement:
    """Show the box in the cup to the station at the usual height and measure it; a box the
    view cut (the image border, the arm) is shown again `further_m` higher, or half that where
    the arm does not reach so high; where it is still cut the reason names each look."""
    cfg = ep.perception.measure
    ep.cell.present_at_station()
    m = look_and_measure(ep, cfg)
    if m.ok or cfg.further_m <= 0 or not m.reason.startswith((BORDER, HIDDEN)) or ep.cell.held is None:
        return m
    first, tried = m.reason, []
    for further in (cfg.further_m, cfg.further_m / 2):  # as far as the arm reaches, up to `further_m`
        try:
            ep.cell.present_at_station(-further)
        except RuntimeError as e:  # the arm cannot hold it that high there (it has not moved)
            tried.append(f"{1000 * further:.0f} mm further the arm cannot reach ({e})")
            continue
        m = look_and_measure(ep, cfg)
        if m.ok or ep.cell.held is None:
            return m
        tried.append(f"{1000 * further:.0f} mm further: {m.reason}")
        break
    return BoxMeasurement(False, "; ".join([first, *tried]))
