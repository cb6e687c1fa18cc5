"""Measure a box held by the suction cup from the up-looking station camera.

Everything happens in the cup (TCP) frame: origin at the centre of the cup's seal on
the box's top face, z pointing out of the cup into the box, so the box fills
0 <= z <= height and its bottom face, the one the camera sees, lies at z = height.
The TCP pose comes from the robot's kinematics, the camera pose from calibration.

- tilt: a box hanging askew on the cup (sealed on a slope, slipped) has its bottom face
  tilted to the cup plane and no single height; a robust plane fit of the seen points
  tells, and such a box is reported (ok False, "tilted") for the cell to re-grasp
  rather than measured wrong;
- height: the bottom face's distance from the cup plane (median over its pixels);
- length, width, yaw, offset: a minimum-area rectangle (cv2.minAreaRect) around the
  bottom face's silhouette, the contour pixels cast onto the face plane. The hull of
  the contour pixel centres falls short of the true edges by up to one pixel pitch
  (edges along the pixel grid) and by almost nothing at other yaws, so half a pitch is
  added to each side length.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numba import njit

from perception.camera import DepthFrame, Pose, pixel_rays
from perception.fitting import min_area_rect, plane_fit, robust_sigma
from perception.self_filter import own_pixels
from perception.surface import surface_normals
from policy.bounds import check_fields, within


@dataclass(frozen=True)
class MeasureConfig:
    cup_clearance_m: float = within(0.003, "[0, 0.1]")  # pixels at least this far below the cup plane are box
    max_box_m: float = within(0.4, "(0, 2]")  # and at most this far (beyond is the camera's housing or floor)
    face_band_m: float = within(0.002, "(0, 0.1]")  # bottom-face pixels lie within this of the face plane
    min_face_px: int = within(100, "[1, 1000000]")
    max_tilt_deg: float = within(3.0, "(0, 90)")  # bottom face tilted more than this to the cup plane: not measured
    normal_px: int = within(6, "[1, 50]")  # half-width of the pixel differences the tilt's normals come from (noise)
    # the station checks its calibration on the empty cup at the start of an episode and
    # takes the error it sees out of every offset (perception.station_check; the cell does it)
    check_station: bool = True
    # the robot's own links are taken out of the station's frame by depth (its model at its
    # joints, `perception.self_filter`): a pixel seen within this of the depth its model shows
    # there is the arm (the shoulder stands 10 cm under the cup plane at a 30 cm catalog's
    # station height, in the view's corner, and was the box that "reached the image border")
    self_filter_m: float = within(0.01, "[0, 0.2]")
    # a box that reaches the image border (or the arm's pixels) is shown again this much
    # further from the camera, where the view is wider (0: not)
    further_m: float = within(0.15, "[0, 0.5]")

    def __post_init__(self) -> None:
        check_fields(self, "perception.measure")


@dataclass(frozen=True)
class BoxMeasurement:
    """`ok` False (with `reason`) when no box could be measured; sizes are then 0."""

    ok: bool
    reason: str
    length: float = 0.0  # m, the longer side of the bottom face
    width: float = 0.0  # m
    height: float = 0.0  # m, from the cup plane to the bottom face
    yaw: float = 0.0  # rad, angle of the length axis from the cup's x axis, in (-pi/2, pi/2]
    offset: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m, box centre in the cup's xy plane
    face_px: int = 0
    # m, one sigma of a side's fitted position: the edge points' RMS distance from the fitted
    # rectangle over the root of a side's share of them, and the pixel pitch's quantisation
    # (what the adaptive clearance sizes from)
    edge_sigma: float = 0.0

    def center_in_tcp(self) -> np.ndarray:
        return np.array([self.offset[0], self.offset[1], self.height / 2.0])


@njit(cache=True, nogil=True)
def _cup_heights(depth, u, v, a0, a1, a2, b, lo, hi):  # pragma: no cover - compiled
    """Valid depth (0 where missing), height below the cup plane along each pixel ray
    (z = d * float32(a . ray) + b), and the pixels whose height lies in (lo, hi): one
    pass instead of five full-image numpy expressions, with the same float32 results."""
    h, w = depth.shape
    d = np.empty((h, w), dtype=np.float32)
    z = np.empty((h, w), dtype=np.float32)
    box = np.empty((h, w), dtype=np.bool_)
    for i in range(h):
        for j in range(w):
            raw = depth[i, j]
            dij = np.float32(raw) if np.isfinite(raw) and raw > 0.0 else np.float32(0.0)
            zij = dij * np.float32(a0 * u[j] + a1 * v[i] + a2) + b
            d[i, j] = dij
            z[i, j] = zij
            box[i, j] = dij > 0.0 and zij > lo and zij < hi
    return d, z, box


def _largest_component(mask: np.ndarray) -> tuple[np.ndarray, tuple[int, int, int, int]] | None:
    """(mask of the largest 8-connected blob inside its bounding box, (x0, y0, w, h) of
    that box in the image); the labelling runs on the crop around all set pixels."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if not rows.size:
        return None
    r0, c0 = rows[0], cols[0]
    crop = mask[r0 : rows[-1] + 1, c0 : cols[-1] + 1].astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(crop, connectivity=8)
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x0, y0, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
    return labels[y0 : y0 + h, x0 : x0 + w] == k, (x0 + int(c0), y0 + int(r0), w, h)


def wrap_half_turn(angle: float) -> float:
    """Angle of an undirected axis, in (-pi/2, pi/2]."""
    a = (angle + np.pi / 2) % np.pi - np.pi / 2
    return float(np.pi / 2 if np.isclose(a, -np.pi / 2) else a)


def face_tilt_deg(pts: np.ndarray, k: int, max_turn_deg: float = 15.0, band_m: float = 0.002) -> float:
    """Angle (deg) between the cup axis and the bottom face's normal, from the organised
    points (H, W, 3) of the box (NaN elsewhere). Normals come from `k`-pixel differences;
    the face is the largest connected patch of pixels whose normal lies within
    `max_turn_deg` of the median normal (the face fills most of the view; the sides, seen
    at grazing angles, drop out, and so do stray bits of the tool beside a small box),
    and its plane is fitted to those points within `band_m` (or 3 robust sigmas) of it."""
    planes = np.moveaxis(pts, -1, 0)
    n = surface_normals(planes, k)[:, k:-k, k:-k]
    q = planes[:, k:-k, k:-k]
    seen = np.isfinite(n).all(axis=0) & np.isfinite(q).all(axis=0)
    if seen.sum() < 3:
        return 0.0
    n_seen = n[:, seen]
    mid = np.median(n_seen, axis=1)
    near = np.zeros(seen.shape, dtype=np.uint8)
    near[seen] = (mid / np.linalg.norm(mid)) @ n_seen > np.cos(np.radians(max_turn_deg))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(near, connectivity=8)
    if count < 2:
        return 0.0
    x, y, z = q[:, labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))]
    if len(z) < 3:
        return 0.0
    keep = np.ones(len(z), dtype=bool)
    for _ in range(3):  # points just past an edge have blended normals: refit without them
        a, b, c = plane_fit(x[keep], y[keep], z[keep])
        res = np.abs(z - (a * x + b * y + c))
        keep = res < max(3.0 * 1.4826 * float(np.median(res[keep])), band_m)
    return float(np.degrees(np.arctan(np.hypot(a, b))))


SELF_PAD_PX = 2  # the links' own depth widened by this (their edge pixels mix with what is behind)
BORDER = "the box reaches the image border"  # a measurement's reason starts so where the view cut the box
HIDDEN = "the arm hides part of the box"


def measure_box(frame: DepthFrame, tcp: Pose, cfg: MeasureConfig = MeasureConfig(),
                own: np.ndarray | None = None) -> BoxMeasurement:
    """Length, width, height, yaw and offset of the box under the cup; never raises on
    bad frames. `own` (the image's shape): the depth the robot's links show there by its model
    at its joints (0 elsewhere, `cell.cameras.own_depth`); where given, the links' pixels are
    taken out (`perception.self_filter`), and a box touching those of them below the cup plane
    is not seen whole."""
    intr = frame.intrinsics
    depth = np.asarray(frame.depth)
    if depth.size == 0 or depth.shape != (intr.height, intr.width):
        return BoxMeasurement(False, f"depth image of shape {depth.shape} does not match the camera")
    # z in the cup frame is affine in the depth along each pixel ray: z = s * (a . ray) + b
    to_tcp = tcp.inverse().compose(frame.pose)
    a, b = to_tcp.R[2], to_tcp.t[2]
    u, v = pixel_rays(intr)
    hidden = None
    if own is not None and np.shape(own) == depth.shape:
        robot, own = own_pixels(depth, own, cfg.self_filter_m, SELF_PAD_PX)
        if robot.any():
            depth = np.where(robot, 0.0, depth).astype(depth.dtype)
            # the links' own surfaces in the box's window below the cup: where they could hide part of it
            _, _, low = _cup_heights(own, u, v, a[0], a[1], a[2], np.float32(b),
                                     np.float32(cfg.cup_clearance_m), np.float32(cfg.max_box_m))
            hidden = robot & low
    d, z, box = _cup_heights(depth, u, v, a[0], a[1], a[2], np.float32(b),
                             np.float32(cfg.cup_clearance_m), np.float32(cfg.max_box_m))
    blob = _largest_component(box)
    if blob is None:
        return BoxMeasurement(False, "no box below the cup in the station camera's view")
    comp, (x0, y0, w, h) = blob
    if x0 == 0 or y0 == 0 or x0 + w == intr.width or y0 + h == intr.height:
        sides = [name for name, cut in (("left", x0 == 0), ("top", y0 == 0), ("right", x0 + w == intr.width),
                                        ("bottom", y0 + h == intr.height)) if cut]
        return BoxMeasurement(False, f"{BORDER} ({', '.join(sides)}, {w} x {h} px of {intr.width} x {intr.height}); "
                                     "the station camera does not see all of it")
    if hidden is not None and hidden.any():  # the box's own pixels next to ones the robot took out as its own
        beside = cv2.dilate(np.asarray(hidden, dtype=np.uint8), np.ones((3, 3), np.uint8))[y0:y0 + h, x0:x0 + w]
        if (beside.astype(bool) & comp).any():
            return BoxMeasurement(False, f"{HIDDEN} from the station camera")
    roi = (slice(y0, y0 + h), slice(x0, x0 + w))
    # the tilt is a plane fit: every other pixel is plenty and costs a quarter
    dc = np.where(comp, d[roi], np.nan)[::2, ::2]
    pts = to_tcp.apply(np.stack([u[None, x0:x0 + w:2] * dc, v[y0:y0 + h:2, None] * dc, dc], axis=-1))
    tilt = face_tilt_deg(pts, max(1, cfg.normal_px // 2))
    if tilt > cfg.max_tilt_deg:
        return BoxMeasurement(False, f"the box hangs tilted {tilt:.0f} deg on the cup; re-grasp it")
    zc = z[roi][comp]
    top = np.percentile(zc, 99.0)
    height = float(np.median(zc[zc > top - cfg.face_band_m]))
    # the band follows the depth noise: 3 robust sigmas of the face, at least face_band_m
    near = zc[np.abs(zc - height) < 5 * cfg.face_band_m]
    band = max(cfg.face_band_m, 3 * robust_sigma(near))
    height = float(np.median(zc[zc > height - band]))
    face = comp & (np.abs(z[roi] - height) < band)
    face_px = int(face.sum())
    if face_px < cfg.min_face_px:
        return BoxMeasurement(False, f"bottom face too small in the image ({face_px} px)")
    contours, _ = cv2.findContours(face.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cnt = max(contours, key=len).reshape(-1, 2)
    cu = cnt[:, 0] + x0
    cv = cnt[:, 1] + y0
    # cast the contour pixels onto the plane z = height (cup frame): less noisy than depth
    s = (height - b) / (a[0] * u[cu] + a[1] * v[cv] + a[2]).astype(np.float32)
    cam_pts = np.stack([u[cu] * s, v[cv] * s, s], axis=-1)
    xy = to_tcp.apply(cam_pts)[:, :2].astype(np.float32)
    center, e1, e2 = min_area_rect(xy)
    pitch = float(np.median(s)) / intr.fx
    local = np.abs((xy - center) @ np.stack([e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2)], axis=1))
    to_edge = np.minimum(np.linalg.norm(e1) / 2 - local[:, 0], np.linalg.norm(e2) / 2 - local[:, 1])
    return BoxMeasurement(
        ok=True,
        reason="",
        length=float(np.linalg.norm(e1)) + pitch / 2,
        width=float(np.linalg.norm(e2)) + pitch / 2,
        height=height,
        yaw=wrap_half_turn(float(np.arctan2(e1[1], e1[0]))),
        offset=center,
        face_px=face_px,
        # a side is fitted to its quarter of the contour's points; the pixel grid stays
        edge_sigma=float(np.sqrt(np.mean(to_edge**2) / max(1.0, len(to_edge) / 4) + pitch**2 / 12)),
    )
