"""Packing-bin heightmap on the planning grid from one overhead depth frame.

Pipeline: frame levelled on the bin's rim (perception.rim: the calibration's height and
tilt error taken out) -> points in the bin frame -> median filter on their heights (drops speckle and
depth noise, keeps edges) -> drop steep points (box sides and wall faces say nothing
about the height of a top) and points within a margin of the walls -> per-cell
maximum -> occlusion bound -> integer cells. Several views fuse per cell
(perception.fusion: a view that sees a cell gives its height, one that does not gives
only an upper bound).

Rounding to cells: a height is rounded up to the next cell boundary only when it
exceeds the boundary below by more than a margin, ceil((h - margin) / cell). The
margin is the frame's depth noise, 3 sigma of the raw rim heights around their
plane (a flat floor's per-cell maximum of noisy points otherwise reads a cell high),
at least `ceil_tolerance` cells (float noise on exact multiples, the noise-free
case) and at most `max_round_margin_m`: the cell releases a box `motion.release_gap`
(2 mm) above its planned level, so a surface that much above a cell boundary is met
by a released box, not pushed into by a moving one. Cells may therefore read up to
the margin lower than the true surface, never more.

Ground-truth rule this reproduces: a cell's height is the highest surface over any
part of the cell's square (not just its centre), so a box planned on a cell never
meets an edge that pokes into it.

Occlusion (one camera): the only places a single view cannot see are the volumes
behind occluding edges, i.e. below the camera rays that graze an edge and continue
past it. For every edge pixel the ray is extended beyond its hit point and the
height of that ray is rasterised over the cells it passes; a cell is reported at
least that high. Anything hidden there is lower than the ray, so an occluded cell
is never reported lower than the truth. A cell without points (missing pixels, the
wall band) is also at least as high as its observed neighbours; one that neither a ray
nor a nearby observed cell explains is reported full (the bin height). The bin walls
are occluders too when the camera is outside the footprint; their shadow is computed
from the known wall height. Next to a missing pixel (a sensor drops the pixels at a
step) the ray starts a pixel further out, where the dropped edge may have been.

Wall band: `wall_margin_m`, wider for a view whose levelled rim-top points reach
further inside (a tilted camera 1.2 m away shows its calibration's sideways error
there: up to 9 mm under `nominal`), so one view's rim never reads as a full-height
cell inside the bin.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import cv2
import numpy as np
from numba import njit

from perception.camera import DepthFrame, Pose, valid_depth
from perception.fusion import ViewEvidence, fuse_views
from perception.rim import level_to_rim
from perception.rim_shift import RimShiftConfig, rim_shift
from perception.surface import stereo_noise_coefficient, surface_points
from policy.bounds import check_fields, one_of, within


@dataclass(frozen=True)
class BinGrid:
    """A bin as the planner sees it: pose of its inner front-left-bottom corner
    (x along the length, y along the width, z up) and inner size in metres."""

    pose: Pose
    inner_size: tuple[float, float, float] = (0.56, 0.365, 0.21)
    cell: float = 0.007

    @property
    def shape(self) -> tuple[int, int, int]:
        """Grid (L, W, H) in cells: whole cells that fit inside the bin."""
        return tuple(int(np.floor(s / self.cell + 1e-6)) for s in self.inner_size)  # type: ignore[return-value]


@dataclass(frozen=True)
class HeightmapConfig:
    """Parameters of the depth -> heightmap pipeline (all settable from the cell config)."""

    median_px: int = one_of(5, (0, 3, 5))  # median filter aperture on the point heights (0: none)
    median_max_change_m: float = within(0.01, "[0, 1]")  # larger changes are steps, not noise: kept as seen
    max_above_rim_m: float = within(0.1, "[0, 2]")  # higher points are not bin content (arm, wrong camera)
    steep_slope: float = within(2.0, "(0, 100]")  # |dz| / |dxy| above which a point lies on a side face
    # points this close to an inner wall are the wall (shifted by calibration error), not
    # content: about 3 sigma of the nominal calibration's lateral error at 1 m. A smaller
    # margin shows walls inside the bin (safe, costs border cells); cells in the band
    # take their neighbours' heights
    wall_margin_m: float = within(0.006, "[0, 0.1]")
    # ... wider for a view that shows rim-height points further inside (a farther or tilted
    # camera's calibration error: up to 9 mm for the cell's side cameras), up to this
    max_wall_margin_m: float = within(0.012, "[0, 0.1]")
    edge_step_m: float = within(0.002, "(0, 0.5]")  # height step between neighbours that makes an occluding edge
    # next to a missing pixel the real occluding edge may lie this many pixels further (a
    # sensor drops the mixed pixels at a step; `nominal` half of those within 1 px): the
    # occlusion ray starts there, so the dropped pixel does not lower the bound
    missing_edge_px: float = within(1.0, "[0, 20]")
    ceil_tolerance: float = within(0.05, "[0, 1)")  # cells: the least rounding margin, h -> ceil(h / cell - tol)
    noise_sigmas: float = within(3.0, "[0, 10]")  # rounding margin = this x the frame's depth noise (rim spread) ...
    max_round_margin_m: float = within(0.002, "[0, 0.05]")  # ... at most this: the place's release gap (motion.release_gap)
    level_on_rim: bool = True  # refer heights to the rim plane fitted in each frame (perception.rim)
    # ... and register each frame sideways on the rim (perception.rim_shift): a side camera's
    # calibration error moves its points up to ~10 mm sideways, which put the walls inside the bin
    register_on_rim: bool = True
    rim_wall_m: float = within(0.008, "[0.002, 0.05]")  # the bin's wall thickness, the rim band's width (the cell sets it from its bin)
    # a depth noise (at the bin floor) above this (`nominal` reaches 2.4 mm from the side
    # cameras, `high` 4-8 mm) gets two more median passes: one 5 x 5 pass
    # leaves a quarter of it, and the per-cell maximum of many such points stands a cell high
    multi_median_sigma_m: float = within(0.003, "[0, 1]")
    fill_iterations: int = within(2, "[0, 100]")  # cells without points take seen neighbours' heights this far
    # for planning (`close_gaps`, applied by the episode): gaps narrower than this many cells
    # (between boxes, or a box and a wall) rise to their lower side (a grey closing, never
    # lower): no box stands in them, and their floor, once a second view sees it, only
    # crowds the planner's list of empty spaces (the lowest 80 are kept); 0: off
    close_gaps_cells: int = within(5, "[0, 100]")
    min_coverage: float = within(0.5, "[0, 1]")  # fraction of cells observed for the heightmap to be valid
    # points this close to a cell's sides are left out of its reading: a surface reaching less
    # than this into a cell (a neighbour's top edge seen a view's sideways calibration offset
    # too far, at 0.7 cm the most common over-read, docs/bin-map.md) leaves it free. Below the
    # judge's 2 mm sliver (cell.ground_truth.SLIVER_M); the episode uses at most half the
    # buffer's clearance per side, so a box planned beside such a sliver still clears it (0 at 0 cm)
    edge_sliver_m: float = within(0.0015, "[0, 0.002]")
    # the placement memory (perception.bin_map): hidden cells the robot's own placements
    # explain read the memory's surface, not the occlusion bound (off: the bound alone; on,
    # the paper's cell packed 48.3 % at 0.7 cm against 42.6 %, docs/bin-map.md)
    memory: bool = True
    memory_margin_m: float = within(0.0005, "[0, 0.05]")  # a remembered footprint grown by this (placement error; boxes stand about 1 mm inside cell boundaries, a wider margin spills onto a ring of cells)
    memory_top_margin_m: float = within(0.003, "[0, 0.05]")  # an unseen remembered top raised by this
    memory_tolerance_m: float = within(0.008, "[0.001, 0.05]")  # a seen height this close to memory agrees with it
    memory_reach_m: float = within(0.16, "[0, 1]")  # hidden cells this near an unexplained seen top keep the bound (the cell: its largest box edge)
    memory_min_cells: int = within(3, "[1, 1000]")  # seen cells of a remembered top that check it
    # where the cell's own sliver is narrower (0 at 0 cm): a view's reading of a cell that only
    # its points this close to the cell's sides raise, and that is the top of a remembered box
    # whose footprint ends within this of the cell without covering it, is that box's edge seen
    # a view's sideways offset too far (at 0 cm, the false no-fits: holes exactly a box wide
    # whose side row read the neighbour's top, docs/bin-map.md); the cell reads without them
    memory_sliver_m: float = within(0.0015, "[0, 0.002]")

    def __post_init__(self) -> None:
        check_fields(self, "perception.heightmap")


@dataclass(frozen=True)
class HeightmapResult:
    """Measured heightmap. `ok` False means do not plan on it; then `heightmap` is full
    (all cells at the bin height) so a caller that ignores the flag still places nothing."""

    ok: bool
    reason: str
    heightmap: np.ndarray  # (L, W) int32 cells
    heights_m: np.ndarray  # (L, W) float64, conservative surface height per cell
    observed: np.ndarray  # (L, W) bool, at least one point of a top surface fell in the cell
    occluded: np.ndarray  # (L, W) bool, raised (or filled) by the occlusion rule
    coverage: float  # fraction of observed cells
    round_margin_m: float = 0.0  # heights up to this above a cell boundary stay in the cell below
    # some view's floor noise passed `multi_median_sigma_m` (`high`): flat surfaces read a
    # cell high in patches (the filtered noise is 1-2 mm, the rounding margin at most 2 mm)
    noisy: bool = False


def heights_to_cells(heights_m: np.ndarray, cell: float, max_cells: int, tol: float) -> np.ndarray:
    """Round up to whole cells (a box planned on it clears the surface), with a tolerance
    of `tol` cells so float noise on an exact multiple does not add a cell."""
    cells = np.ceil(np.asarray(heights_m) / cell - tol)
    return np.clip(cells, 0, max_cells).astype(np.int32)


def close_gaps(cells: np.ndarray, width: int, full: int) -> np.ndarray:
    """Grey closing of the cell heights with a `width` square, the walls standing `full`
    high around the map: every gap narrower than `width` rises to its lower side; wider
    spaces and every cell already higher stay as they are."""
    if width <= 1:
        return cells
    pad = width
    padded = np.pad(cells.astype(np.uint8), pad, constant_values=full)
    closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, np.ones((width, width), np.uint8))
    return np.maximum(cells, closed[pad:-pad, pad:-pad].astype(np.int32))


def _invalid(grid: BinGrid, reason: str) -> HeightmapResult:
    L, W, H = grid.shape
    return HeightmapResult(
        ok=False,
        reason=reason,
        heightmap=np.full((L, W), H, dtype=np.int32),
        heights_m=np.full((L, W), grid.inner_size[2]),
        observed=np.zeros((L, W), dtype=bool),
        occluded=np.ones((L, W), dtype=bool),
        coverage=0.0,
    )


@njit(cache=True, nogil=True)
def _counts(fx, fy, ix, iy, cell, L, W, sliver):  # pragma: no cover - compiled
    """Whether a point at (fx, fy) inside cell (ix, iy) counts for it: not within `sliver` of a
    side two inner cells share (the cells along the walls see only the strip inside the wall
    band: all of it counts)."""
    ring = ix == 0 or ix == L - 1 or iy == 0 or iy == W - 1
    return ring or (sliver <= fx <= cell - sliver and sliver <= fy <= cell - sliver)


@njit(cache=True, nogil=True)
def _bin_and_shadow(xyz, steep, cam, cell, L, W, margin, z_max, edge_step, missing_px, sliver):  # pragma: no cover - compiled
    """Per-cell max height of top-surface points, and per-cell max height of the rays
    extended past occluding edges (a pixel above a 4-neighbour by `edge_step`, or next
    to a missing one). Next to a missing pixel the real edge may lie further out (the
    pixels at a step are the ones a sensor drops): the ray then starts `missing_px`
    pixel steps further that way on the same surface, which raises it over the shadow.
    Rays are sampled every quarter cell; a segment's end cells get the height at its
    start, an upper bound of the ray over the segment. A point within `sliver` of a cell's
    side (`_counts`) gives that cell neither its height nor its ray's start."""
    h, w = steep.shape
    measured = np.full((L, W), -np.inf)
    shadow = np.full((L, W), -np.inf)
    x_hi = L * cell - margin
    y_hi = W * cell - margin
    step = cell / 4.0
    max_steps = int(np.ceil(max(L, W) * cell / step))
    for i in range(h):
        for j in range(w):
            z = xyz[2, i, j]
            if not np.isfinite(z) or steep[i, j]:
                continue
            x = xyz[0, i, j]
            y = xyz[1, i, j]
            if not (margin < x < x_hi and margin < y < y_hi):
                continue  # walls and outside; the walls' own shadow is computed exactly
            if z < z_max:
                ix = min(int(x / cell), L - 1)
                iy = min(int(y / cell), W - 1)
                if _counts(x - ix * cell, y - iy * cell, ix, iy, cell, L, W, sliver):
                    measured[ix, iy] = max(measured[ix, iy], max(z, 0.0))
            if z <= 0.0:
                continue
            edge = False
            sx, sy = 0.0, 0.0
            for di, dj in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                a, b = i + di, j + dj
                if 0 <= a < h and 0 <= b < w:
                    zn = xyz[2, a, b]
                    if not np.isfinite(zn):
                        edge = True
                        oa, ob = i - di, j - dj  # the step to the missing pixel, from the opposite side
                        if 0 <= oa < h and 0 <= ob < w and abs(xyz[2, oa, ob] - z) <= edge_step:
                            sx += missing_px * (x - xyz[0, oa, ob])
                            sy += missing_px * (y - xyz[1, oa, ob])
                    elif z - zn > edge_step:
                        edge = True
            if not edge:
                continue
            x += sx
            y += sy
            dx, dy, dz = x - cam[0], y - cam[1], z - cam[2]
            dxy = np.hypot(dx, dy)
            if dz >= 0.0 or dxy <= 1e-9:
                continue
            dlam = step / dxy
            n = min(int(np.ceil(z / (-dz) / dlam)) + 1, max_steps)
            px, py, ph = int(np.floor(x / cell)), int(np.floor(y / cell)), z
            if not _counts(x - px * cell, y - py * cell, px, py, cell, L, W, sliver):
                px = -1  # an edge within the sliver of its cell's side bounds only the cells its ray crosses
            for k in range(1, n + 1):
                lam = k * dlam
                cx = int(np.floor((x + dx * lam) / cell))
                cy = int(np.floor((y + dy * lam) / cell))
                for qx, qy in ((px, py), (cx, cy)):
                    if 0 <= qx < L and 0 <= qy < W and ph > shadow[qx, qy]:
                        shadow[qx, qy] = ph
                px, py, ph = cx, cy, z + dz * lam
                if ph <= 0.0:
                    break
    return measured, shadow


def _wall_shadow(cam: np.ndarray, grid: BinGrid) -> np.ndarray:
    """Height hidden behind the bin walls (top at the bin height) from a camera at `cam`
    (bin frame); zero everywhere when the camera is above the footprint."""
    L, W, _ = grid.shape
    c = grid.cell
    wall_h = grid.inner_size[2]
    shadow = np.zeros((L, W))
    for axis, n, extent in ((0, L, L * c), (1, W, W * c)):
        lo = np.arange(n) * c  # lower edge of each cell along this axis
        for wall, cell_near in ((0.0, lo), (extent, lo + c)):
            dist_cam = abs(cam[axis] - wall)
            if (cam[axis] - wall) * (extent / 2 - wall) > 0 or dist_cam < 1e-9:
                continue  # camera on the inner side of this wall: it hides nothing
            dist_cell = np.abs(cell_near - wall)  # the cell's point nearest the wall hides most
            # a ray from height h at distance d inside crosses the wall plane at
            # h + (Zc - h) d / (d + dist_cam); hidden while that is below the rim.
            h = (wall_h * (dist_cell + dist_cam) - cam[2] * dist_cell) / dist_cam
            h = np.clip(h, 0.0, wall_h)
            shadow = np.maximum(shadow, h[:, None] if axis == 0 else h[None, :])
    return shadow


NOISE_ROW_STEP = 16  # rows between those the frame's depth noise is read on (surface.stereo_noise_coefficient)
# levelled rim-top points lie this close to the rim height (a box top that close to it near
# a wall widens the band too: safe, its cells take their neighbours' heights)
RIM_TOP_BAND_M = 0.004


def _in_band(grid: BinGrid, band: float) -> np.ndarray:
    """(L, W) bool: cells whose square reaches into the `band` (m) along the walls."""
    L, W, _ = grid.shape
    c = grid.cell

    def along(n: int) -> np.ndarray:
        lo = np.arange(n) * c
        return (lo < band) | (lo + c > n * c - band)

    return along(L)[:, None] | along(W)[None, :]


def _wall_margin(xyz: np.ndarray, steep: np.ndarray, grid: BinGrid, cfg: HeightmapConfig) -> float:
    """Width of the band along the walls whose points are dropped: `wall_margin_m`, or
    more where this view's rim-height points reach further inside (1 mm beyond them)."""
    L, W, H = grid.inner_size
    with np.errstate(invalid="ignore"):
        rim_high = np.flatnonzero((np.abs(xyz[2] - H) < RIM_TOP_BAND_M) & ~steep)
    x, y = xyz[0].ravel()[rim_high], xyz[1].ravel()[rim_high]
    inside = np.minimum(np.minimum(x, L - x), np.minimum(y, W - y))
    inside = inside[(inside > 0) & (inside < cfg.max_wall_margin_m)]
    if not inside.size:
        return cfg.wall_margin_m
    return float(np.clip(inside.max() + 0.001, cfg.wall_margin_m, cfg.max_wall_margin_m))


def _view(frame: DepthFrame, grid: BinGrid, cfg: HeightmapConfig, edge_free: bool = False) -> ViewEvidence:
    """One frame's evidence; with `edge_free`, also read without its points within
    `memory_sliver_m` of a cell's sides, from the same points (`ViewEvidence.edge_free`)."""
    L, W, _ = grid.shape
    noise = 0.0
    cam = grid.pose.inverse().apply(frame.pose.t)
    # only compared with `multi_median_sigma_m` (1.2-2.5 mm in the cell's averaged frames
    # against 3 mm): every 16th row's ~19,000 samples give k to about 1 %
    floor_sigma = stereo_noise_coefficient(frame.depth, row_step=NOISE_ROW_STEP) * float(cam[2]) ** 2
    passes = 3 if cfg.median_px and floor_sigma > cfg.multi_median_sigma_m else 1
    xyz, steep, raw_z = surface_points(frame, grid.pose, cfg.median_px, cfg.steep_slope, cfg.median_max_change_m, passes)
    if cfg.level_on_rim:
        frame, xyz, rim = level_to_rim(frame, grid.pose, grid.inner_size, xyz, steep, raw_z)
        noise = rim.sigma_m
    cam = grid.pose.inverse().apply(frame.pose.t)
    if cfg.register_on_rim:
        shift = np.array([*rim_shift(xyz, steep, grid.inner_size, RimShiftConfig(wall_thickness_m=cfg.rim_wall_m)), 0.0])
        xyz = xyz - shift.astype(np.float32)[:, None, None]
        cam = cam - shift
    z_max = grid.inner_size[2] + cfg.max_above_rim_m
    band = _wall_margin(xyz, steep, grid, cfg)
    walls = _wall_shadow(cam, grid)
    walls = np.where(walls > 0.0, walls, -np.inf)
    in_band = _in_band(grid, band)

    def evidence(sliver: float) -> ViewEvidence:
        measured, shadow = _bin_and_shadow(
            xyz, steep, cam, grid.cell, L, W, band, z_max, cfg.edge_step_m, cfg.missing_edge_px, sliver
        )
        shadow = np.maximum(shadow, walls)
        # a cell reaching into the dropped wall band with no point of its own bounds nothing: the
        # band's points and the rays they would start are gone (a box top there stood over the
        # walls' and the rays' shadow, 37 mm against 103 in the paper's corner); its neighbours fill it
        shadow = np.where(in_band & ~np.isfinite(measured), -np.inf, shadow)
        return ViewEvidence(measured, shadow, float(np.isfinite(measured).mean()), noise, passes > 1)

    view = evidence(cfg.edge_sliver_m)
    return replace(view, edge_free=evidence(cfg.memory_sliver_m)) if edge_free else view


def usable_views(frames: DepthFrame | Sequence[DepthFrame], grid: BinGrid, cfg: HeightmapConfig,
                 edge_free: bool = False):
    """Each frame's view of the bin (with `edge_free`, each also read without its points near
    cells' sides: `_view`), and why a frame was left out (its depth does not match its camera,
    has no valid pixel, or sees less than `min_coverage` of the bin)."""
    views, problems = [], []
    for f in [frames] if isinstance(frames, DepthFrame) else list(frames):
        depth = np.asarray(f.depth)
        if depth.size == 0 or depth.shape != (f.intrinsics.height, f.intrinsics.width):
            problems.append(f"{f.name or 'frame'}: depth of shape {depth.shape} does not match the camera")
        elif not valid_depth(depth).any():
            problems.append(f"{f.name or 'frame'}: no valid depth pixels")
        else:
            view = _view(f, grid, cfg, edge_free)
            if view.coverage < cfg.min_coverage:
                problems.append(f"{f.name or 'frame'}: sees only {view.coverage:.0%} of the bin")
            else:
                views.append(view)
    return views, problems


def build_heightmap(
    frames: DepthFrame | Sequence[DepthFrame], grid: BinGrid, cfg: HeightmapConfig = HeightmapConfig()
) -> HeightmapResult:
    """Heightmap of the bin seen in one or more frames; flags bad frames, never raises.

    Several views fuse cell by cell (perception.fusion): a view that sees a cell gives
    its height, a cell no view sees takes the lowest bound; `occluded` marks the cells
    no view sees."""
    L, W, H = grid.shape
    views, problems = usable_views(frames, grid, cfg)
    if not views:
        return _invalid(grid, "; ".join(problems) or "no frames")
    least = cfg.ceil_tolerance * grid.cell
    margin = float(np.clip(cfg.noise_sigmas * max(v.noise_m for v in views), least, max(cfg.max_round_margin_m, least)))
    fused = fuse_views(views, margin, cfg.fill_iterations)
    heights = np.where(np.isnan(fused.heights), grid.inner_size[2], fused.heights)  # unseen, unexplained: full
    observed = fused.observed
    occluded = ~fused.seen
    return HeightmapResult(
        ok=True,
        reason="; ".join(problems),
        heightmap=heights_to_cells(heights, grid.cell, H, margin / grid.cell),
        heights_m=heights,
        observed=observed,
        occluded=occluded,
        coverage=float(observed.mean()),
        round_margin_m=margin,
        noisy=any(v.noisy for v in views),
    )
