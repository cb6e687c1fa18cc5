"""Pick detection in the source bin: top faces from depth, the box to pick, where to suck.

Top faces are the connected regions of non-steep points (steep judged on normals from
wide pixel differences, so depth noise does not let box sides through) separated by
depth steps (two touching faces at different heights split along the step) and by
creases (two touching faces at different tilts split where the normal turns); each
region gets a robust plane fit (height, tilt) and a minimum-area rectangle
(cv2.minAreaRect, size and yaw). Faces need not be whole rectangles: a partly covered
or ragged face is pickable where the cup's whole disk fits on its points (a distance
transform on a raster of them). The highest face within `max_tilt_deg` with such a
point that keeps clear of the bin walls, has no higher surface over the tool head
(above the face's plane) and is reachable is chosen; the suction point is the one
nearest the face's centroid. The faces are tried in one order, by `Tier`: those with
something higher against their edge (a box lying across them, lifted with them and shaken
off over the rim) come after every face without, whatever their height, a face against one
the cell has left comes after those, and the faces the cell remembers (where the tool's tube
met the pile, a pick failed in an earlier item, or in this one) come last, in that order.
With `prefer = "pack"` the face that packs best among those as clear as the highest and
within `pack_band_m` below it is picked instead (`pack_score`: the catalog's boxes the face
seen can be, and how tall each would stand on it), since the face picked becomes the box's
top in the packing bin.

Depth noise: the frame's own stereo noise (sigma_z = k z^2, k read off the frame by
`surface.stereo_noise_coefficient`, as a datasheet would give it) sets the thresholds
that noise would otherwise cross: the median filter removes spikes up to `spike_sigmas`
sigmas (a D435-class camera at 1 m has 5 mm sigma, so 2.5-sigma spikes would pass a
fixed 1 cm limit and stand over every face), the crease limit rises above the normals'
own noise, and face points lie within 3 sigmas of the filtered noise of their plane.
Calibration: each frame is referred to the source bin's rim, its height and tilt
(`perception.rim`) and sideways (`perception.rim_shift`), so the pick point lands on the
face also when the camera's pose is a few millimetres off.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from enum import IntEnum
from typing import Callable, Sequence

import cv2
import numpy as np

from perception.camera import DepthFrame, valid_depth
from perception.fitting import min_area_rect, robust_sigma, slope_normal
from perception.heightmap import BinGrid
from perception.measure import wrap_half_turn
from perception.rim import RimConfig, level_to_rim
from perception.rim_shift import RimShiftConfig, rim_shift
from perception.surface import stereo_noise_coefficient, surface_normals, surface_points
from policy.bounds import check_fields, one_of, within


@dataclass(frozen=True)
class PickConfig:
    median_px: int = one_of(5, (0, 3, 5))
    median_max_change_m: float = within(0.01, "[0, 1]")  # a height the median moves further sits on a step and keeps its own ...
    spike_sigmas: float = within(5.0, "[0, 100]")  # ... unless within this many depth-noise sigmas (a noise spike, not a step)
    steep_slope: float = within(1.0, "(0, 100]")  # faces steeper than 45 degrees are sides, not tops
    edge_step_m: float = within(0.004, "(0, 0.5]")  # height step between neighbouring pixels that splits faces
    crease_deg: float = within(15.0, "(0, 180]")  # normal change over normal_px pixels that splits faces ...
    crease_noise_factor: float = within(2.5, "[0, 100]")  # ... or this times the frame's median normal change, if more (noise)
    normal_px: int = within(4, "[1, 50]")  # half-width of the pixel differences the normals come from (noise)
    min_height_m: float = within(0.02, "[0, 1]")  # points lower than this above the bin floor are floor
    min_face_px: int = within(300, "[1, 1000000]")
    # the cell approaches a tilted face square-on up to this: every face that is a top face at
    # all (steeper than steep_slope's 45 deg is a side); whether the arm reaches it with the cup
    # square-on and lifts it out is the cell's to judge (Cell.approach, the lift's load guard)
    max_tilt_deg: float = within(45.0, "[0, 90)")
    cup_radius_m: float = within(0.02, "[0.005, 0.05]")
    wall_clearance_m: float = within(0.005, "[0, 0.1]")  # from the cup's rim to an inner wall
    head_radius_m: float = within(0.035, "[0, 0.5]")  # around the suction point nothing may stand higher ...
    head_clearance_m: float = within(0.005, "[0, 0.5]")  # ... than the face plus this (tool clearance)
    # something higher (than the face plus head_clearance_m) seen this close to a face's edge may
    # lie on it (a box lying across it rode up with it and was shaken off over the rim on the way
    # to the station, seeds 15 and 39 of the 2026-12-18 run); such faces come after every clear one
    touch_m: float = within(0.01, "[0, 0.1]")
    touch_min_points: int = within(20, "[1, 100000]")  # ... this many points, beyond the odd noise spike
    plane_band_m: float = within(0.003, "(0, 0.1]")  # face points lie within this of the face plane, or 3 sigmas of the filtered depth noise
    raster_m: float = within(0.002, "[0.0005, 0.05]")  # cell of the raster on which the cup's disk is fitted into a face
    # the arm's reach is asked of a face's points nearest its centre first; after `reach_near`
    # misses (a point at the edge of reach misses by a hair, its neighbour may not) of none within
    # `reach_spacing_m` of a miss (reach varies little over a few cm, and a miss costs up to four
    # IK solves, the failing one run to its iteration limit), and of at most `reach_checks`
    # points a face: over a heap the arm could not lift out of, it was asked of every 2 mm raster
    # point of every face, 44 min for one pick (the e-commerce catalog, seed 5, docs/big-boxes.md)
    reach_near: int = within(4, "[0, 100000]")
    reach_spacing_m: float = within(0.02, "[0, 0.5]")
    reach_checks: int = within(16, "[1, 100000]")
    register_on_rim: bool = True  # refer each frame to the source bin's rim: heights (perception.rim) and sideways
    rim_wall_m: float = within(0.008, "[0.002, 0.05]")  # the source bin's wall thickness, the rim band's width (perception.rim_shift; the cell sets it from its bin)
    # which of the clear faces to pick: "highest" (the highest face), or "pack": among the
    # faces no more than `pack_band_m` below the one "highest" picks (of its `Tier`), the one
    # whose box will pack best (`pack_score`: large face up, low standing height). "pack"
    # measured no better on the paper's cell (42.2 % against 42.6 % at 0.7 cm, docs/bin-map.md)
    prefer: str = one_of("highest", ("highest", "pack"))
    pack_band_m: float = within(0.05, "[0, 1]")
    pack_size_tol_m: float = within(0.01, "[0, 0.1]")  # a face seen is a catalog box's face within this per side (twice: seen short)

    def __post_init__(self) -> None:
        check_fields(self, "perception.picking")


class Tier(IntEnum):
    """A candidate face's place in the order faces are tried, first to last (highest first
    within one). Perception sees the first three in the frame; the cell remembers the rest by
    where they are (`choose_pick`'s `remembered`), and its one retry policy walks the order
    (`Episode.pick_and_measure`)."""

    CLEAR = 0  # nothing higher against the face's edge
    AGAINST_HIGHER = 1  # something higher against its edge: a box lying across it rides up with it
    AGAINST_LEFT = 2  # a face the cell left lies against it: the box left there may lie on it
    # the cup would hold the heaviest box the face can be near its peel limit there (a heavy box
    # on a steep face or sealed far from its centre, judged by the cell against the catalog: `hold`)
    WEAK_HOLD = 3
    TUBE_BLOCKED = 4  # the tool's tube would meet the pile seen on the way down (the cell's check)
    LATER = 5  # a pick there got stuck, out of reach, ... in an earlier item: the pile has changed since
    FAILED = 6  # a pick there failed in this item

    def __str__(self) -> str:  # as the record names it
        return self.name.lower()


WAITS = {  # why a face waits for the one chosen, by its tier
    Tier.AGAINST_HIGHER: "something higher lies against it",
    Tier.AGAINST_LEFT: "a face left for later lies against it",
    Tier.WEAK_HOLD: "the cup would hold the box it may be near its limit",
    Tier.TUBE_BLOCKED: "the tool's tube would meet the pile seen",
    Tier.LATER: "left for later (a pick failed there)",
    Tier.FAILED: "a pick failed there in this item",
}
HIGHER_CHOSEN = "a higher face was chosen"
PACKS_BETTER = "a face whose box packs better was chosen"
PACK_MARGIN = 0.05  # a face must score this much better than the highest one to be preferred
X_BUCKET_M = 0.005  # m, the columns `PointsByX` sorts a frame's points into


@dataclass(frozen=True)
class TopFace:
    """A candidate top face, in the bin frame."""

    center: np.ndarray  # (3,) centre of the fitted rectangle on the face plane
    normal: np.ndarray  # (3,) unit normal, pointing up
    length: float  # m (long side of the rectangle, projected on the bin floor)
    width: float
    yaw: float  # rad, long side's angle from the bin's x axis, in (-pi/2, pi/2]
    tilt_deg: float
    pixels: int
    spread_m: float  # robust sigma of the face points about the plane (depth noise)
    rejected: str = ""  # why it cannot be picked ("" = pickable)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False, compare=False)  # (N, 3) on the plane

    @functools.cached_property
    def xy_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lowest, highest) x and y of its points: found once, as a pick rasters each face up to
        four times (`_raster_around`)."""
        xy = self.points[:, :2]
        return xy.min(axis=0), xy.max(axis=0)

    def plane_z(self, xy: np.ndarray) -> np.ndarray:
        """Height of the face plane above points (..., 2) of the bin floor."""
        n = self.normal
        return self.center[2] - ((xy[..., 0] - self.center[0]) * n[0] + (xy[..., 1] - self.center[1]) * n[1]) / n[2]


@dataclass(frozen=True)
class PickTarget:
    """Where and how to pick, in world coordinates."""

    position: np.ndarray  # (3,) suction point on the face
    normal: np.ndarray  # (3,) unit normal of the face, pointing up (the cup approaches along -normal)
    approach: np.ndarray  # (3,) unit direction of the cup's motion onto the face (-normal)
    yaw: float  # rad, world yaw of the face's long side, in (-pi/2, pi/2]
    face: TopFace
    tier: Tier = Tier.CLEAR
    # (3,) where something higher touches the face's edge (the middle of its points there): a
    # taller neighbour, or a box lying across it that rides up with it (from above they look
    # alike); None where nothing does
    higher_at: np.ndarray | None = None


@dataclass(frozen=True)
class PickResult:
    """`ok` False (with `reason`) means nothing can be picked; not an error."""

    ok: bool
    reason: str
    target: PickTarget | None = None
    faces: list[TopFace] = field(default_factory=list)


def _both_ends(along_rows: np.ndarray, along_cols: np.ndarray, k: int) -> np.ndarray:
    """(H, W) mask of both pixels of every flagged pair `k` apart: `along_rows` (H, W - k)
    flags pairs in a row, `along_cols` (H - k, W) pairs in a column."""
    mark = np.zeros((along_rows.shape[0], along_cols.shape[1]), dtype=bool)
    mark[:, k:] |= along_rows
    mark[:, :-k] |= along_rows
    mark[k:, :] |= along_cols
    mark[:-k, :] |= along_cols
    return mark


def _step_edges(z: np.ndarray, step: float) -> np.ndarray:
    """Pixels with a 4-neighbour more than `step` higher or lower."""
    with np.errstate(invalid="ignore"):
        return _both_ends(np.abs(np.diff(z, axis=1)) > step, np.abs(np.diff(z, axis=0)) > step, 1)


def _creases(n: np.ndarray, k: int, max_deg: float, noise_factor: float, where: np.ndarray) -> np.ndarray:
    """Pixels whose normal differs by more than the crease limit from the one `k` pixels away:
    the edge between two touching faces at the same height but different tilts (normals from
    `k`-pixel differences turn gradually across an edge, so neighbours differ little). The
    limit is `max_deg`, or `noise_factor` times the median change over the `where` pixels
    (mostly face interiors, so that median is the depth noise's) where that is more: noisy
    normals would otherwise cut every face into crumbs."""
    with np.errstate(invalid="ignore"):
        along_rows = np.sum(n[:, :, k:] * n[:, :, :-k], axis=0)
        along_cols = np.sum(n[:, k:, :] * n[:, :-k, :], axis=0)
        on = along_rows[::4][(where[:, k:] & where[:, :-k])[::4]]  # every 4th row is enough
        on = on[np.isfinite(on)]
        noise_deg = float(np.degrees(np.arccos(np.clip(np.median(on), -1.0, 1.0)))) if on.size else 0.0
        cos = np.cos(np.radians(min(max(max_deg, noise_factor * noise_deg), 89.0)))
        return _both_ends(along_rows < cos, along_cols < cos, k)


def _plane(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane z = c + a (x - cx) + b (y - cy): (centroid, (a, b))."""
    c = pts.mean(axis=0)
    A = np.column_stack([pts[:, 0] - c[0], pts[:, 1] - c[1], np.ones(len(pts))])
    (a, b, dz), *_ = np.linalg.lstsq(A, pts[:, 2] - c[2], rcond=None)
    return c + [0.0, 0.0, dz], np.array([a, b])


def _fit_face(pts: np.ndarray, band: float) -> TopFace:
    """Plane and rectangle of one region's points. The plane is refitted to the points within
    `band` of it (after a first cut at 3 robust sigmas), so that a strip of another surface
    left in the region, or a second face the region spilled onto, does not tilt or lift it."""
    c, ab = _plane(pts)
    for i in range(3):
        res = pts[:, 2] - c[2] - (pts[:, :2] - c[:2]) @ ab
        keep = np.abs(res) < (max(3.0 * robust_sigma(res), band) if i == 0 else band)
        if keep.sum() < 3:
            break
        if keep.all():  # the same points fit the same plane, and a next pass within `band` keeps them all again
            if i > 0:
                break
            continue
        pts = pts[keep]
        c, ab = _plane(pts)
    res = pts[:, 2] - c[2] - (pts[:, :2] - c[:2]) @ ab
    normal = slope_normal(*ab)
    center_xy, e1, e2 = min_area_rect(pts[:, :2].astype(np.float32))
    face = TopFace(
        center=c,  # on the plane, then moved to the rectangle's centre
        normal=normal,
        length=float(np.linalg.norm(e1)),
        width=float(np.linalg.norm(e2)),
        yaw=wrap_half_turn(float(np.arctan2(e1[1], e1[0]))),
        tilt_deg=float(np.degrees(np.arccos(np.clip(normal[2], -1.0, 1.0)))),
        pixels=len(pts),
        spread_m=1.4826 * float(np.median(np.abs(res))),
        points=pts,
    )
    return replace(face, center=np.array([center_xy[0], center_xy[1], float(face.plane_z(center_xy))]))


def detect_top_faces(frame: DepthFrame, grid: BinGrid, cfg: PickConfig = PickConfig()) -> tuple[list[TopFace], np.ndarray]:
    """Candidate top faces (bin frame), highest first, and every seen point (N, 3)."""
    # the worst depth noise in the bin is at its floor, the camera's height above it away
    floor_sigma = stereo_noise_coefficient(frame.depth) * float(grid.pose.inverse().apply(frame.pose.t)[2]) ** 2
    max_change = max(cfg.median_max_change_m, cfg.spike_sigmas * floor_sigma)
    # the median of n samples has sqrt(pi / 2 / n) of their sigma
    filtered_sigma = floor_sigma * (np.sqrt(np.pi / 2) / cfg.median_px if cfg.median_px else 1.0)
    band = max(cfg.plane_band_m, 3.0 * filtered_sigma)
    xyz, steep, raw_z = surface_points(frame, grid.pose, cfg.median_px, cfg.steep_slope, max_change)
    if cfg.register_on_rim:
        _, levelled, rim = level_to_rim(frame, grid.pose, grid.inner_size, xyz, steep, raw_z)
        if rim.points >= RimConfig().min_points:  # its outlier rejection can empty the fit (a 1 mm depth unit)
            xyz = levelled
        dx, dy = rim_shift(xyz, steep, grid.inner_size, RimShiftConfig(wall_thickness_m=cfg.rim_wall_m))
        xyz[0] -= dx
        xyz[1] -= dy
    x, y, z = xyz
    L, W, _ = grid.inner_size
    with np.errstate(invalid="ignore"):
        inside = (x > 0) & (x < L) & (y > 0) & (y < W) & (z > cfg.min_height_m)
    normals = surface_normals(xyz, cfg.normal_px)
    with np.errstate(invalid="ignore"):
        steep |= normals[2] < 1.0 / np.sqrt(1.0 + cfg.steep_slope**2)
    candidate = inside & ~steep & ~_step_edges(z, cfg.edge_step_m)
    mask = candidate & ~_creases(normals, cfg.normal_px, cfg.crease_deg, cfg.crease_noise_factor, candidate)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_16U)
    big = (np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= cfg.min_face_px // 2) + 1).tolist()
    kept = np.zeros(n, dtype=bool)
    kept[big] = True
    labels = np.where(kept[labels], labels, 0).astype(np.uint16)  # a lookup by label: np.isin sorted the image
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
        vs, us = np.nonzero(labels[y0:y1, x0:x1] == k)
        if len(vs) >= cfg.min_face_px:
            faces.append(_fit_face(xyz[:, vs + y0, us + x0].T.astype(np.float64), band))
    faces.sort(key=lambda f: -f.center[2])
    seen = xyz[:, np.isfinite(z)].T.astype(np.float64)
    return faces, seen


def raster_cells(xy: np.ndarray, origin: np.ndarray, shape: tuple[int, int], cell: float) -> tuple[np.ndarray, np.ndarray]:
    """(indices (N, 2), inside (N,)): the cell of a raster of `cell` m from `origin` each of
    the points `xy` (N, 2) falls in, and whether that cell lies within `shape`."""
    ij = np.floor((xy - origin) / cell).astype(int)
    return ij, (ij[:, 0] >= 0) & (ij[:, 0] < shape[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < shape[1])


def raster_mask(xy: np.ndarray, origin: np.ndarray, shape: tuple[int, int], cell: float) -> np.ndarray:
    """uint8 raster (`raster_cells`) of the cells holding any of the points `xy`."""
    occ = np.zeros(shape, dtype=np.uint8)
    ij, ok = raster_cells(xy, origin, shape, cell)
    occ[ij[ok, 0], ij[ok, 1]] = 1
    return occ


def _occupied(xy: np.ndarray, origin: np.ndarray, shape: tuple[int, int], cell: float) -> np.ndarray:
    """`raster_mask` of the points `xy` with small holes from missing pixels closed; the
    border cells are left empty."""
    occ = cv2.morphologyEx(raster_mask(xy, origin, shape, cell), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    occ[[0, -1], :] = 0
    occ[:, [0, -1]] = 0
    return occ


def _distance(mask: np.ndarray, cell: float) -> np.ndarray:
    """Distance (m) from each non-zero cell of `mask` to the nearest zero cell."""
    return cv2.distanceTransform(mask, cv2.DIST_L2, 5) * cell


def _raster_around(face: TopFace, pad: float, cell: float) -> tuple[np.ndarray, tuple[int, int]]:
    """(origin, shape) of a raster of `cell` m covering the face's points and `pad` around them."""
    low, high = face.xy_bounds
    lo = low - pad
    return lo, tuple(int(v) for v in np.ceil((high + pad - lo) / cell))


def _off_walls(xy: np.ndarray, grid: BinGrid, margin: float) -> np.ndarray:
    """Which points (..., 2) of the bin floor lie more than `margin` inside its walls."""
    L, W, _ = grid.inner_size
    return (xy[:, 0] > margin) & (xy[:, 0] < L - margin) & (xy[:, 1] > margin) & (xy[:, 1] < W - margin)


class PointsByX:
    """Points (N, 3) bucketed once into `X_BUCKET_M` columns along x, so those over a box of the
    bin floor are found by bisection: a pick tests each of some 40 faces twice against all the
    frame's points. The buckets' small integer keys sort by radix (a stable sort of the 300 000
    points' float x took a quarter of the pick's time)."""

    def __init__(self, points: np.ndarray):
        self.points = points
        x = points[:, 0]
        self.origin = float(np.nanmin(x)) if len(x) else 0.0
        with np.errstate(invalid="ignore"):
            keys = np.where(np.isfinite(x), np.floor((x - self.origin) / X_BUCKET_M), np.iinfo(np.int16).max)
        keys = np.minimum(keys, np.iinfo(np.int16).max).astype(np.int16)
        self.order = np.argsort(keys, kind="stable")
        self.keys = keys[self.order]
        self.x, self.y = x[self.order], points[self.order, 1]

    def within(self, lo: np.ndarray, size: np.ndarray) -> np.ndarray:
        """The points with lo <= (x, y) < lo + size, in their given order: bisection finds the
        buckets the x range spans, and x and y (kept in the buckets' order) pick among them
        before gathering."""
        hi = lo + size
        first, end = np.searchsorted(self.keys, [np.floor((lo[0] - self.origin) / X_BUCKET_M),
                                                 np.floor((hi[0] - self.origin) / X_BUCKET_M) + 1], side="left")
        x, y = self.x[first:end], self.y[first:end]
        return self.points[np.sort(self.order[first:end][(x >= lo[0]) & (x < hi[0]) & (y >= lo[1]) & (y < hi[1])])]


def _higher_points(face: TopFace, seen: PointsByX, lo: np.ndarray, size: np.ndarray, cfg: PickConfig) -> np.ndarray:
    """The seen points over the box [lo, lo + size) of the bin floor that stand above the face's
    own plane (a tilted face rises across the cup itself) beyond the depth noise seen on it."""
    near = seen.within(lo, size)
    return near[near[:, 2] - face.plane_z(near[:, :2]) > cfg.head_clearance_m + 3.0 * face.spread_m]


def _touching_higher(face: TopFace, grid: BinGrid, points: PointsByX, cfg: PickConfig) -> np.ndarray:
    """Those of `points` higher than the face that touch its edge (within `touch_m`, inside
    the bin); none unless at least `touch_min_points` do."""
    cell = cfg.raster_m
    lo, shape = _raster_around(face, cfg.touch_m + 2 * cell, cell)
    higher = _higher_points(face, points, lo, np.array(shape) * cell, cfg)
    higher = higher[_off_walls(higher, grid, cfg.wall_clearance_m)]  # the walls' own tops and inner faces are not boxes
    if len(higher) < cfg.touch_min_points:
        return higher[:0]
    near = _distance(1 - _occupied(face.points[:, :2], lo, shape, cell), cell) <= cfg.touch_m
    ij = np.floor((higher[:, :2] - lo) / cell).astype(int)
    touching = higher[near[ij[:, 0], ij[:, 1]]]
    return touching if len(touching) >= cfg.touch_min_points else higher[:0]


def _against_higher(face: TopFace, grid: BinGrid, points: PointsByX, cfg: PickConfig) -> bool:
    """Whether something higher touches the face's edge (`_touching_higher`): a box lying
    across it, or a taller neighbour; from above they look alike, and only the first rides up
    with the face, so a face with neither goes first."""
    return len(_touching_higher(face, grid, points, cfg)) > 0


def _suction_point(face: TopFace, grid: BinGrid, seen: PointsByX, cfg: PickConfig,
                   reachable: Callable[[np.ndarray], bool] | None,
                   remembered: Callable[[np.ndarray], Tier | None] | None) -> tuple[np.ndarray | None, Tier | None, str]:
    """The valid suction point (bin frame) and the tier the cell remembers it in (None: none),
    or why there is none: the cup's whole disk on the face's points (a partly covered face
    still seals), off the walls, nothing higher over the tool head, reachable; the point
    nearest the face's centroid among those of the earliest tier (a face that did not seal
    is tried elsewhere on it first)."""
    r, cell = cfg.cup_radius_m, cfg.raster_m
    lo, shape = _raster_around(face, cfg.head_radius_m + 2 * cell, cell)
    on_face = _distance(_occupied(face.points[:, :2], lo, shape, cell), cell) >= r
    if not on_face.any():
        return None, None, "the cup's disk does not fit on the face"
    ij = np.argwhere(on_face)
    xy = lo + (ij + 0.5) * cell
    off_wall = _off_walls(xy, grid, r + cfg.wall_clearance_m)
    if not off_wall.any():
        return None, None, "the cup would touch a bin wall"
    above = _higher_points(face, seen, lo, np.array(shape) * cell, cfg)
    free = np.ones(len(xy), dtype=bool)
    if len(above):
        clear = _distance(1 - _occupied(above[:, :2], lo, shape, cell), cell)  # to the nearest higher point
        free = clear[ij[:, 0], ij[:, 1]] >= cfg.head_radius_m
    ok = off_wall & free
    if not ok.any():
        return None, None, "something higher stands over the cup"
    centroid = face.points[:, :2].mean(axis=0)
    order = np.argsort(np.hypot(*(xy[ok] - centroid).T), kind="stable")
    found, found_tier, missed = None, None, []
    for p in xy[ok][order]:
        point = np.array([p[0], p[1], float(face.plane_z(p))])
        world = grid.pose.apply(point)
        tier = None if remembered is None else remembered(world)
        if found is not None and tier is not None and tier >= found_tier:
            continue  # a nearer point of this tier or an earlier one is already found
        if len(missed) >= cfg.reach_near and any(np.hypot(*(p - q)) < cfg.reach_spacing_m for q in missed):
            continue
        if reachable is None or reachable(world):
            found, found_tier = point, tier
            if tier is None:
                break
        else:
            missed.append(p)
            if len(missed) >= cfg.reach_checks:
                break
    return found, found_tier, "" if found is not None else "out of the robot's reach"


RETRY_GAIN = 0.6  # a retry's cup at most this share as far from where it is sent as the first one was
RETRY_MARGIN_M = 0.008  # the retry's cup keeps this much more of the face around it than a first pick (its edge seen)


def point_toward(target: PickTarget, toward: np.ndarray, grid: BinGrid, cfg: PickConfig = PickConfig()) -> PickTarget | None:
    """`target` moved on its face to the valid suction point (the cup's disk and `RETRY_MARGIN_M`
    on the face's points, off the walls) nearest `toward` (world xy): a heavy box's retry over where the
    wrist put its centre of mass; None where no point of the face seen comes within `RETRY_GAIN`
    of the target's own distance from it."""
    face, cell = target.face, cfg.raster_m
    r = cfg.cup_radius_m + RETRY_MARGIN_M
    lo, shape = _raster_around(face, cfg.head_radius_m + 2 * cell, cell)
    on_face = _distance(_occupied(face.points[:, :2], lo, shape, cell), cell) >= r
    ij = np.argwhere(on_face)
    if not len(ij):
        return None
    xy = lo + (ij + 0.5) * cell
    xy = xy[_off_walls(xy, grid, r + cfg.wall_clearance_m)]
    if not len(xy):
        return None
    goal = grid.pose.inverse().apply(np.array([toward[0], toward[1], target.position[2]]))[:2]
    now = grid.pose.inverse().apply(target.position)[:2]
    best = xy[int(np.argmin(np.hypot(*(xy - goal).T)))]
    if np.hypot(*(best - goal)) > RETRY_GAIN * np.hypot(*(now - goal)) - cell:
        return None  # the face seen does not reach far enough towards it
    point = np.array([best[0], best[1], float(face.plane_z(best))])
    return replace(target, position=grid.pose.apply(point))


def pack_score(face: TopFace, sizes: np.ndarray, probabilities: np.ndarray, tol: float) -> float:
    """How badly the box under `face` will pack, picked by it (the face stays its top): the
    expected standing height over its shortest edge (1: lying flat, on its largest face),
    over the catalog's boxes (`sizes` (N, 3) m, `probabilities` (N,)) whose face the seen
    one is (per side `tol` shorter, or up to twice that longer: a face's edge bands are not
    seen), and that stand no taller than the face is above the bin's
    floor. A face seen smaller than any such face (partly hidden) takes every box it may be
    part of; one that fits none scores as the catalog does on average."""
    sizes = np.asarray(sizes, dtype=np.float64).reshape(-1, 3)
    p = np.asarray(probabilities, dtype=np.float64).reshape(-1)
    shortest = sizes.min(axis=1)
    seen = np.array([face.length, face.width])
    weights, scores = [], []
    for whole in (True, False):
        for up in range(3):
            rest = np.delete(sizes, up, axis=1)
            long, short = rest.max(axis=1), rest.min(axis=1)
            standing = sizes[:, up]
            if whole:
                # a face is seen up to a few millimetres short of its edges (the step and crease bands)
                ok = (long - seen[0] >= -tol) & (long - seen[0] <= 2 * tol) & (short - seen[1] >= -tol) & (short - seen[1] <= 2 * tol)
            else:
                ok = (seen[0] <= long + tol) & (seen[1] <= short + tol)
            ok &= standing <= face.center[2] + tol
            weights.append(np.where(ok, p, 0.0))
            scores.append(standing / shortest)
        if sum(float(w.sum()) for w in weights) > 0.0:
            break
        weights, scores = [], []
    if not weights:  # nothing in the catalog shows this face: as likely any box, any way up
        return float(np.dot(p, (sizes / shortest[:, None]).mean(axis=1)) / p.sum())
    w, s = np.concatenate(weights), np.concatenate(scores)
    return float(np.dot(w, s) / w.sum())


def choose_pick(frame: DepthFrame, grid: BinGrid, cfg: PickConfig = PickConfig(),
                reachable: Callable[[np.ndarray], bool] | None = None,
                remembered: Callable[[np.ndarray], Tier | None] | None = None,
                catalog: Sequence[tuple[Sequence[float], float]] | None = None,
                hold: Callable[[TopFace, np.ndarray], bool] | None = None) -> PickResult:
    """The box to pick next and its suction pose: of the faces with a valid suction point,
    the first by `Tier`, highest first within one; never raises on bad frames.
    `reachable(world_point)` may veto points the arm cannot reach; `remembered(world_point)`
    is the tier the cell has left a point in (a pick failed there, ...; None: none). A face's
    tier is the later of what the frame shows of it and its suction point's: a face whose
    centre the cell remembers puts a face it stands higher against at `AGAINST_LEFT`.

    With `cfg.prefer == "pack"` and the `catalog` the pile is drawn from ((size, probability)
    pairs: `Catalog.size_distribution`), a face of the same tier as the highest pickable one
    and no more than `pack_band_m` below it is picked instead where its box packs better
    (`pack_score` lower by `PACK_MARGIN`), the best such face whose suction point is valid."""
    depth = np.asarray(frame.depth)
    if depth.size == 0 or depth.shape != (frame.intrinsics.height, frame.intrinsics.width):
        return PickResult(False, f"depth image of shape {depth.shape} does not match the camera")
    if not valid_depth(depth).any():
        return PickResult(False, "depth image has no valid pixels")
    faces, seen = detect_top_faces(frame, grid, cfg)
    if not faces:
        return PickResult(False, "no box top faces in the source bin")
    left = [f for f in faces if remembered is not None and remembered(grid.pose.apply(f.center)) is not None]
    left_points = PointsByX(np.concatenate([f.points for f in left]) if left else np.zeros((0, 3)))
    seen = PointsByX(seen)
    view = [Tier.AGAINST_LEFT if _against_higher(f, grid, left_points, cfg) else
            Tier.AGAINST_HIGHER if _against_higher(f, grid, seen, cfg) else Tier.CLEAR for f in faces]
    tiers, points, rejected, chosen = list(view), [None] * len(faces), [""] * len(faces), None
    # by the frame's tier, highest first within each, until no face after can come before the one found
    for k in sorted(range(len(faces)), key=lambda k: view[k]):
        face = faces[k]
        if face.tilt_deg > cfg.max_tilt_deg:
            rejected[k] = f"tilted {face.tilt_deg:.0f} deg"
        elif chosen is None or view[k] < tiers[chosen]:
            points[k], held, rejected[k] = _suction_point(face, grid, seen, cfg, reachable, remembered)
            tiers[k] = view[k] if held is None else max(view[k], held)
            if points[k] is not None and hold is not None and tiers[k] < Tier.WEAK_HOLD and not hold(face, points[k]):
                tiers[k] = Tier.WEAK_HOLD  # `hold(face, point)` (bin frame): whether the cup holds its box well there
            if points[k] is not None and (chosen is None or tiers[k] < tiers[chosen]):
                chosen = k
    if chosen is not None:
        for k in range(len(faces)):
            if k != chosen and not rejected[k]:
                rejected[k] = WAITS[tiers[k]] if tiers[k] > tiers[chosen] else HIGHER_CHOSEN
        if cfg.prefer == "pack" and catalog:
            chosen = _pack_better(faces, view, tiers, points, rejected, chosen, grid, seen, cfg, catalog,
                                  reachable, remembered)
    checked = [replace(f, rejected=why) for f, why in zip(faces, rejected)]
    if chosen is None:
        return PickResult(False, "no pickable face: " + "; ".join(sorted({f.rejected for f in checked})), faces=checked)
    touching = _touching_higher(faces[chosen], grid, left_points if view[chosen] == Tier.AGAINST_LEFT else seen, cfg)
    return PickResult(True, "", _target(faces[chosen], points[chosen], grid, touching, tiers[chosen]), faces=checked)


def _pack_better(faces: list[TopFace], view: list[Tier], tiers: list[Tier], points: list[np.ndarray | None],
                 rejected: list[str], chosen: int, grid: BinGrid, seen: PointsByX, cfg: PickConfig,
                 catalog: Sequence[tuple[Sequence[float], float]],
                 reachable: Callable[[np.ndarray], bool] | None,
                 remembered: Callable[[np.ndarray], Tier | None] | None) -> int:
    """`choose_pick`'s "pack" rule: of the faces that "highest" passed over only for the one it
    chose, as high as it within `pack_band_m` and of its tier, the best by `pack_score`;
    `tiers`, `points` and `rejected` are updated in place."""
    sizes = np.array([s for s, _ in catalog], dtype=np.float64)
    probabilities = np.array([p for _, p in catalog], dtype=np.float64)
    score = {}
    floor = faces[chosen].center[2] - cfg.pack_band_m
    for k, f in enumerate(faces):
        if k == chosen or (tiers[k] == tiers[chosen] and rejected[k] == HIGHER_CHOSEN and f.center[2] >= floor):
            score[k] = pack_score(f, sizes, probabilities, cfg.pack_size_tol_m)
    best = score[chosen]
    for k in sorted((k for k in score if score[k] < best - PACK_MARGIN), key=lambda k: score[k]):
        point, held, why = _suction_point(faces[k], grid, seen, cfg, reachable, remembered)
        tier = view[k] if held is None else max(view[k], held)
        if point is None or tier != tiers[chosen]:
            rejected[k] = why or WAITS[tier]
            continue
        points[k], tiers[k], rejected[chosen], rejected[k] = point, tier, PACKS_BETTER, ""
        return k
    return chosen


def _target(face: TopFace, point: np.ndarray, grid: BinGrid, touching: np.ndarray, tier: Tier) -> PickTarget:
    """The pick of `point` (bin frame) on `face`, of `tier`, in world coordinates; `touching`
    are the higher points against its edge (bin frame)."""
    R = grid.pose.R
    axis = R @ np.array([np.cos(face.yaw), np.sin(face.yaw), 0.0])
    normal = R @ face.normal
    return PickTarget(position=grid.pose.apply(point), normal=normal, approach=-normal,
                      yaw=wrap_half_turn(float(np.arctan2(axis[1], axis[0]))), face=face, tier=tier,
                      higher_at=grid.pose.apply(touching.mean(axis=0)) if len(touching) else None)


def bin_points(frame: DepthFrame, grid: BinGrid) -> tuple[np.ndarray, np.ndarray]:
    """(world, bin frame) the frame's seen points, (N, 3) each; the world ones read-only."""
    pts = frame.world_points
    return pts, (pts - grid.pose.t) @ grid.pose.R


def pile_top(frame: DepthFrame, grid: BinGrid, beyond_m: float) -> float | None:
    """World height of the top of what is in and on the bin: the highest point seen over its
    footprint widened by `beyond_m` (its walls, and a box perched on one, which no top face
    of the bin's own covers); None if nothing is seen there. The highest, not a percentile:
    a tilted box's top corner is a few points (the 99.5th percentile read 12-21 mm low on
    seeds 0-2 under `nominal`, the maximum within 1.2 mm), and a transfer height errs high."""
    pts, local = bin_points(frame, grid)
    size = np.asarray(grid.inner_size[:2])
    inside = np.all((local[:, :2] > -beyond_m) & (local[:, :2] < size + beyond_m), axis=1)
    return float(pts[inside, 2].max()) if inside.any() else None
