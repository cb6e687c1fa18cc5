"""Pick detection in the source bin: top faces from depth, the box to pick, where to suck.

Top faces are the connected regions of non-steep points separated by depth steps
(two touching faces at different heights split along the step) and by creases (two
touching faces at different tilts split where the normal turns); each region gets a
plane fit (height, tilt) and a minimum-area rectangle (cv2.minAreaRect, size and
yaw). Regions that are not rectangular enough (two equal-height boxes touching, a
partly covered face) are skipped rather than guessed. The highest face whose cup
footprint fits on the face, keeps clear of the bin walls, has no higher surface over
the cup (above the face's plane) and is reachable is chosen; the suction point is the point of the face
(inset by the cup radius) nearest its centre that satisfies all that.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable

import cv2
import numpy as np

from perception.camera import DepthFrame, valid_depth
from perception.heightmap import BinGrid
from perception.measure import wrap_half_turn
from perception.surface import surface_points


@dataclass(frozen=True)
class PickConfig:
    median_px: int = 5
    steep_slope: float = 1.0  # faces steeper than 45 degrees are sides, not tops
    edge_step_m: float = 0.004  # height step between neighbouring pixels that splits faces
    crease_deg: float = 15.0  # normal change between neighbouring pixels that splits faces
    normal_px: int = 4  # half-width of the pixel differences the normals come from (noise)
    min_height_m: float = 0.02  # points lower than this above the bin floor are floor
    min_face_px: int = 300
    min_rectangularity: float = 0.85  # face pixels / pixels of its fitted rectangle
    max_tilt_deg: float = 20.0
    cup_radius_m: float = 0.02
    wall_clearance_m: float = 0.005  # from the cup's rim to an inner wall
    head_radius_m: float = 0.035  # around the suction point nothing may stand higher ...
    head_clearance_m: float = 0.005  # ... than the face plus this (tool clearance)


@dataclass(frozen=True)
class TopFace:
    """A candidate top face, in the bin frame."""

    center: np.ndarray  # (3,) centre of the fitted rectangle on the face plane
    normal: np.ndarray  # (3,) unit normal, pointing up
    length: float  # m (long side of the rectangle, projected on the bin floor)
    width: float
    yaw: float  # rad, long side's angle from the bin's x axis, in (-pi/2, pi/2]
    tilt_deg: float
    rectangularity: float
    pixels: int
    rejected: str = ""  # why it cannot be picked ("" = pickable)

    def plane_z(self, xy: np.ndarray) -> np.ndarray:
        """Height of the face plane above points (..., 2) of the bin floor."""
        n = self.normal
        return self.center[2] - ((xy[..., 0] - self.center[0]) * n[0] + (xy[..., 1] - self.center[1]) * n[1]) / n[2]


@dataclass(frozen=True)
class PickTarget:
    """Where and how to pick, in world coordinates."""

    position: np.ndarray  # (3,) suction point on the face
    approach: np.ndarray  # (3,) unit direction of the cup's motion onto the face (-normal)
    yaw: float  # rad, world yaw of the face's long side, in (-pi/2, pi/2]
    face: TopFace


@dataclass(frozen=True)
class PickResult:
    """`ok` False (with `reason`) means nothing can be picked; not an error."""

    ok: bool
    reason: str
    target: PickTarget | None = None
    faces: list[TopFace] = field(default_factory=list)


def _step_edges(z: np.ndarray, step: float) -> np.ndarray:
    """Pixels with a 4-neighbour more than `step` higher or lower."""
    edge = np.zeros(z.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        dz = np.abs(np.diff(z, axis=1)) > step
        edge[:, 1:] |= dz
        edge[:, :-1] |= dz
        dz = np.abs(np.diff(z, axis=0)) > step
        edge[1:, :] |= dz
        edge[:-1, :] |= dz
    return edge


def _creases(xyz: np.ndarray, k: int, max_deg: float) -> np.ndarray:
    """Pixels where the surface normal turns by more than `max_deg` towards a neighbour:
    the edge between two touching faces at the same height but different tilts."""
    h, w = xyz.shape[1:]
    n = np.full((3, h, w), np.nan, dtype=np.float32)
    du = xyz[:, k:-k, 2 * k:] - xyz[:, k:-k, : -2 * k]
    dv = xyz[:, 2 * k:, k:-k] - xyz[:, : -2 * k, k:-k]
    n[:, k:-k, k:-k] = np.cross(du, dv, axis=0)
    n /= np.linalg.norm(n, axis=0, keepdims=True)
    cos = np.cos(np.radians(max_deg))
    crease = np.zeros((h, w), dtype=bool)
    with np.errstate(invalid="ignore"):
        c = np.abs(np.sum(n[:, :, 1:] * n[:, :, :-1], axis=0)) < cos
        crease[:, 1:] |= c
        crease[:, :-1] |= c
        c = np.abs(np.sum(n[:, 1:, :] * n[:, :-1, :], axis=0)) < cos
        crease[1:, :] |= c
        crease[:-1, :] |= c
    return crease


def _fit_face(pts: np.ndarray, region: np.ndarray) -> TopFace:
    """Plane (least squares) and rectangle of one region's points; `region` is its image
    mask (holes from missing pixels do not count against its rectangularity)."""
    c = pts.mean(axis=0)
    A = np.column_stack([pts[:, 0] - c[0], pts[:, 1] - c[1], np.ones(len(pts))])
    (a, b, _), *_ = np.linalg.lstsq(A, pts[:, 2] - c[2], rcond=None)
    normal = np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1.0)
    rect = cv2.minAreaRect(pts[:, :2].astype(np.float32))
    corners = cv2.boxPoints(rect)
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    if np.linalg.norm(e1) < np.linalg.norm(e2):
        e1, e2 = e2, e1
    contours, _ = cv2.findContours(region.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    outline = max(contours, key=cv2.contourArea)
    (_, _), (pw, ph), _ = cv2.minAreaRect(outline)
    rectangularity = cv2.contourArea(outline) / max(pw * ph, 1.0)
    center_xy = np.array(rect[0], dtype=np.float64)
    face = TopFace(
        center=np.array([center_xy[0], center_xy[1], c[2]]),
        normal=normal,
        length=float(np.linalg.norm(e1)),
        width=float(np.linalg.norm(e2)),
        yaw=wrap_half_turn(float(np.arctan2(e1[1], e1[0]))),
        tilt_deg=float(np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0)))),
        rectangularity=float(min(rectangularity, 1.0)),
        pixels=len(pts),
    )
    return replace(face, center=np.array([center_xy[0], center_xy[1], float(face.plane_z(center_xy))]))


def detect_top_faces(frame: DepthFrame, grid: BinGrid, cfg: PickConfig = PickConfig()) -> tuple[list[TopFace], np.ndarray]:
    """Candidate top faces (bin frame), highest first, and every seen point (N, 3)."""
    xyz, steep = surface_points(frame, grid.pose, cfg.median_px, cfg.steep_slope)
    x, y, z = xyz
    L, W, _ = grid.inner_size
    with np.errstate(invalid="ignore"):
        inside = (x > 0) & (x < L) & (y > 0) & (y < W) & (z > cfg.min_height_m)
    candidate = inside & ~steep & ~_step_edges(z, cfg.edge_step_m)
    mask = candidate & ~_creases(xyz, cfg.normal_px, cfg.crease_deg)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_16U)
    big = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= cfg.min_face_px // 2]
    labels = np.where(np.isin(labels, big), labels, 0).astype(np.uint16)
    # the crease test blurs over normal_px pixels: give that band back to its faces
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(cfg.normal_px):
        labels = np.where((labels == 0) & candidate, cv2.dilate(labels, kernel), labels)
    faces = []
    g = cfg.normal_px
    for k in big:
        x0, y0 = max(stats[k, cv2.CC_STAT_LEFT] - g, 0), max(stats[k, cv2.CC_STAT_TOP] - g, 0)
        x1 = stats[k, cv2.CC_STAT_LEFT] + stats[k, cv2.CC_STAT_WIDTH] + g
        y1 = stats[k, cv2.CC_STAT_TOP] + stats[k, cv2.CC_STAT_HEIGHT] + g
        region = labels[y0:y1, x0:x1] == k
        vs, us = np.nonzero(region)
        if len(vs) >= cfg.min_face_px:
            faces.append(_fit_face(xyz[:, vs + y0, us + x0].T.astype(np.float64), region))
    faces.sort(key=lambda f: -f.center[2])
    seen = xyz[:, np.isfinite(z)].T.astype(np.float64)
    return faces, seen


def _suction_point(face: TopFace, grid: BinGrid, seen: np.ndarray, cfg: PickConfig,
                   reachable: Callable[[np.ndarray], bool] | None) -> tuple[np.ndarray | None, str]:
    """The valid suction point nearest the face centre (bin frame), or why there is none."""
    r = cfg.cup_radius_m
    if face.width < 2 * r:
        return None, f"face {face.width * 1e3:.0f} mm wide is narrower than the cup"
    c, s = np.cos(face.yaw), np.sin(face.yaw)
    a = np.linspace(-1, 1, 7)
    ga, gb = np.meshgrid(a * (face.length / 2 - r), a * (face.width / 2 - r), indexing="ij")
    offsets = np.column_stack([ga.ravel(), gb.ravel()])
    offsets = offsets[np.argsort(np.hypot(offsets[:, 0], offsets[:, 1]), kind="stable")]
    xy = face.center[:2] + offsets @ np.array([[c, s], [-s, c]])
    L, W, _ = grid.inner_size
    margin = r + cfg.wall_clearance_m
    off_wall = (xy[:, 0] > margin) & (xy[:, 0] < L - margin) & (xy[:, 1] > margin) & (xy[:, 1] < W - margin)
    if not off_wall.any():
        return None, "the cup would touch a bin wall"
    zs = face.plane_z(xy)
    # what stands above the face's own plane (a tilted face rises across the cup itself)
    above = seen[seen[:, 2] - face.plane_z(seen[:, :2]) > cfg.head_clearance_m]
    reason = "something higher stands over the cup"
    for p, zp in zip(xy[off_wall], zs[off_wall]):
        if np.any(np.hypot(above[:, 0] - p[0], above[:, 1] - p[1]) < cfg.head_radius_m):
            continue
        point = np.array([p[0], p[1], zp])
        if reachable is not None and not reachable(grid.pose.apply(point)):
            reason = "out of the robot's reach"
            continue
        return point, ""
    return None, reason


def choose_pick(frame: DepthFrame, grid: BinGrid, cfg: PickConfig = PickConfig(),
                reachable: Callable[[np.ndarray], bool] | None = None) -> PickResult:
    """The box to pick next (highest valid top face) and its suction pose; never raises
    on bad frames. `reachable(world_point)` may veto points the arm cannot reach."""
    depth = np.asarray(frame.depth)
    if depth.size == 0 or depth.shape != (frame.intrinsics.height, frame.intrinsics.width):
        return PickResult(False, f"depth image of shape {depth.shape} does not match the camera")
    if not valid_depth(depth).any():
        return PickResult(False, "depth image has no valid pixels")
    faces, seen = detect_top_faces(frame, grid, cfg)
    if not faces:
        return PickResult(False, "no box top faces in the source bin")
    checked = []
    target = None
    for face in faces:
        if face.rectangularity < cfg.min_rectangularity:
            why = f"not rectangular ({face.rectangularity:.2f}): merged or partly covered faces"
        elif face.tilt_deg > cfg.max_tilt_deg:
            why = f"tilted {face.tilt_deg:.0f} deg"
        else:
            point, why = (None, "a higher face was chosen") if target else _suction_point(face, grid, seen, cfg, reachable)
            if point is not None:
                R = grid.pose.R
                axis = R @ np.array([np.cos(face.yaw), np.sin(face.yaw), 0.0])
                target = PickTarget(
                    position=grid.pose.apply(point),
                    approach=-(R @ face.normal),
                    yaw=wrap_half_turn(float(np.arctan2(axis[1], axis[0]))),
                    face=face,
                )
        checked.append(replace(face, rejected=why))
    if target is None:
        return PickResult(False, "no pickable face: " + "; ".join(sorted({f.rejected for f in checked})), faces=checked)
    return PickResult(True, "", target, faces=checked)
