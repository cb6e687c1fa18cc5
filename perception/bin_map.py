"""The packing-bin map from what the robot knows: its placement memory, box tops seen, the frames.

`build_heightmap` alone bounds every cell no camera sees by the occluding rays over it: safe,
but a cell behind a tall box reads as high as the ray, and by the twelfth box that costs
the planner half the bin. The robot knows more: it put every box there itself, with a
measured size, at a target and yaw its encoders report (`RememberedBox`, plain data from
the cell; perception imports no scene code). This module fuses three things:

- the cameras (`perception.heightmap`'s views and `perception.fusion`): a cell some view
  sees keeps its reading, whatever memory says;
- box tops fitted as rectangles on the grid (`fit_tops`, the paper's method: the seen cells
  segmented into 4-connected regions of near-constant height, a `cv2.minAreaRect` each);
- the placement memory, checked against the frames (`check_memory`) once each box has
  settled: a remembered box whose top the cameras see at another height takes the seen
  height (it settled lower on an over-read map; a top seen higher over it is left to the
  unexplained surfaces below); one whose footprint shows what it stands on has moved: a
  seen top of its size nearby takes it (the memory moves there), and without one it is lost
  until a later look finds it.

A cell no view sees reads `min(bound, max(memory, points))`, the rays' bound capped by the
memory's surface (each remembered box's top over every cell any part of its footprint,
grown by `memory_margin_m`, covers) and never below a point seen in it, but only where the
memory explains the bin around it: hidden cells within `memory_reach_m` of a seen surface
that no remembered box explains (none within a cell of the grown footprint) (an unexplained top: something the robot did not put
there, or a box that moved) keep the conservative bound, and so does every hidden cell
while a remembered box is lost. Memory tops are upper bounds until seen: a box released at
its planned level `release` above its plan rests at most there (the map under a plan reads
at or above the truth, beyond the rounding margin), so its top is the planned base plus its
measured height plus `memory_top_margin_m`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import cv2
import numpy as np

from perception.camera import DepthFrame
from perception.fusion import FusedHeights, ViewEvidence, fuse_views
from perception.heightmap import BinGrid, HeightmapConfig, HeightmapResult, _invalid, heights_to_cells, usable_views


MOVED_SHARE = 0.2  # a remembered box whose seen top cells show what it stands on more often than this has moved


@dataclass(frozen=True)
class RememberedBox:
    """A box the robot placed, as it knows it (bin frame, metres): measured size (length
    along `yaw`, width across, height), the footprint's centre where it was released, its
    yaw, and the height of its bottom face."""

    box: int  # the cell's index of the box (for the record)
    size: tuple[float, float, float]
    centre: tuple[float, float]
    yaw: float
    base: float
    seen: bool = False  # its top has been seen since it settled (the top is then the seen one)
    lost: bool = False  # the frames showed it is not where remembered, and no seen top of its size (yet)
    moved: bool = False  # its footprint is a seen top's rectangle (to a cell), not where the robot released it

    @property
    def top(self) -> float:
        return self.base + self.size[2]


@dataclass(frozen=True)
class SeenTop:
    """A top surface fitted as a rectangle on the grid (bin frame, metres)."""

    centre: np.ndarray  # (2,)
    size: tuple[float, float]  # long, short side of the rectangle of its cells' squares
    yaw: float
    height: float  # highest reading of its cells
    cells: np.ndarray = field(repr=False)  # (L, W) bool


@dataclass(frozen=True)
class MemoryCorrection:
    box: int
    moved_mm: float  # sideways
    dz_mm: float  # of its top
    how: str  # "settled" (top seen lower), "moved" (to a seen top of its size), "lost", "found" (a lost one, again)


@dataclass(frozen=True)
class MapResult:
    heightmap: HeightmapResult
    memory: list[RememberedBox]  # the memory after the check (lost boxes kept, flagged, looked for again each time)
    corrections: list[MemoryCorrection]
    explained: np.ndarray  # (L, W) bool: hidden cells the memory filled
    unexplained_cells: int  # seen cells higher than the memory explains
    complete: bool  # no remembered box lost

    def record(self) -> dict:
        """What an item's record says about the memory."""
        moved = [c for c in self.corrections if c.how != "lost"]
        return {"boxes": len(self.memory), "lost": [b.box for b in self.memory if b.lost],
                "memory_corrected_mm": round(max([math.hypot(c.moved_mm, c.dz_mm) for c in moved], default=0.0), 3),
                "corrections": [{"box": c.box, "how": c.how, **({} if c.how == "lost" else
                                                               {"moved_mm": round(c.moved_mm, 3), "dz_mm": round(c.dz_mm, 3)})}
                                for c in self.corrections],
                "hidden_explained": int(self.explained.sum()), "unexplained_cells": self.unexplained_cells,
                "complete": self.complete}


def footprint(b: RememberedBox, grid: BinGrid, grow: float) -> np.ndarray:
    """(L, W) bool: cells whose square overlaps the box's footprint grown by `grow` (m)."""
    L, W, _ = grid.shape
    c = grid.cell
    cx = (np.arange(L) + 0.5) * c
    cy = (np.arange(W) + 0.5) * c
    dx = b.centre[0] - cx[:, None]
    dy = b.centre[1] - cy[None, :]
    cos, sin = math.cos(b.yaw), math.sin(b.yaw)
    hx, hy = b.size[0] / 2 + grow, b.size[1] / 2 + grow
    half = c / 2
    ex, ey = abs(cos) * hx + abs(sin) * hy, abs(sin) * hx + abs(cos) * hy
    a = cos * dx + sin * dy
    q = -sin * dx + cos * dy
    ext = (abs(cos) + abs(sin)) * half
    return (np.abs(dx) < half + ex) & (np.abs(dy) < half + ey) & (np.abs(a) < hx + ext) & (np.abs(q) < hy + ext)


def memory_surface(memory: Sequence[RememberedBox], grid: BinGrid, grow: float, top_margin: float,
                   skip: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(heights, owner): the highest remembered top over each cell (0: the floor) and the
    index in `memory` of the box it belongs to (-1: none); lost boxes and `skip` left out."""
    L, W, _ = grid.shape
    h, owner = np.zeros((L, W)), np.full((L, W), -1)
    for k, b in enumerate(memory):
        if k == skip or b.lost:
            continue
        top = b.top + (0.0 if b.seen else top_margin)
        cover = footprint(b, grid, grow) & (top > h)
        h[cover], owner[cover] = top, k
    return h, owner


def _segments(heights: np.ndarray, mask: np.ndarray, step: float) -> tuple[int, np.ndarray]:
    """4-connected regions of `mask` cells whose neighbours differ by at most `step`."""
    L, W = heights.shape
    labels = np.zeros((L, W), np.int32)
    n = 0
    for i0, j0 in zip(*np.nonzero(mask)):
        if labels[i0, j0]:
            continue
        n += 1
        labels[i0, j0] = n
        stack = [(i0, j0)]
        while stack:
            i, j = stack.pop()
            for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= a < L and 0 <= b < W and mask[a, b] and not labels[a, b] \
                        and abs(heights[a, b] - heights[i, j]) <= step:
                    labels[a, b] = n
                    stack.append((a, b))
    return n, labels


def fit_tops(heights: np.ndarray, mask: np.ndarray, cell: float, step: float, min_cells: int = 2) -> list[SeenTop]:
    """Top surfaces among the `mask` cells: regions of near-constant height (`_segments`),
    each with the minimum-area rectangle of its cells' squares."""
    n, labels = _segments(heights, mask, step)
    tops = []
    for k in range(1, n + 1):
        cells = labels == k
        if cells.sum() < min_cells:
            continue
        ij = np.argwhere(cells).astype(np.float32)
        corners = np.concatenate([ij + d for d in ((0, 0), (1, 0), (0, 1), (1, 1))]) * cell
        (cx, cy), (a, b), ang = cv2.minAreaRect(corners.astype(np.float32))
        yaw = math.radians(ang) + (0.0 if a >= b else math.pi / 2)
        yaw = (yaw + math.pi / 2) % math.pi - math.pi / 2
        tops.append(SeenTop(np.array([cx, cy]), (max(a, b), min(a, b)), yaw, float(heights[cells].max()), cells))
    return tops


def _size_matches(top: SeenTop, b: RememberedBox, cell: float, tol: float) -> bool:
    """Whether a seen top's rectangle is the whole of the remembered box's footprint: the
    squares of the cells a footprint overlaps reach up to a cell past it on each side."""
    long, short = max(b.size[:2]), min(b.size[:2])
    return (-tol <= top.size[0] - long <= 2 * cell + tol) and (-tol <= top.size[1] - short <= 2 * cell + tol)


def check_memory(memory: Sequence[RememberedBox], heights: np.ndarray, seen: np.ndarray, grid: BinGrid,
                 cfg: HeightmapConfig) -> tuple[list[RememberedBox], list[MemoryCorrection]]:
    """The memory against the seen cells (fused heights): each box's top where the frame
    sees it, a box whose footprint shows what lies below it moved to a seen top of its
    size or lost (flagged, and looked for again by every later check). The boxes are checked in the order they were placed (an
    earlier box's top, once checked, is what a later one stands on)."""
    memory, corrections = list(memory), []
    tol, grow, lift = cfg.memory_tolerance_m, cfg.memory_margin_m, cfg.memory_top_margin_m
    for k in range(len(memory)):
        b = memory[k]
        if not b.lost:
            _, owner = memory_surface(memory, grid, grow, lift)
            # its top, where the frame sees it, a cell in from its edges (an edge cell shows a sliver of
            # what lies beside: 1 of the 3 cells left of a box covered by the next ones read the floor)
            own = footprint(b, grid, -grow - grid.cell) & (owner == k) & seen
            if own.sum() < cfg.memory_min_cells:
                continue
            z = heights[own]
            below, _ = memory_surface(memory, grid, grow, lift, skip=k)
            low = z <= below[own] + tol  # what it stands on (or lower) seen where its top should be: not there
            if low.mean() <= MOVED_SHARE:
                z_seen = float(np.median(z[~low]))
                if z_seen > b.top + tol:  # something higher over it: another box (one that moved?), unexplained
                    continue
                top = float(z[~low][np.abs(z[~low] - z_seen) <= tol].max())  # its plateau, not a neighbour's edge
                if z_seen < b.top - tol:  # its top seen lower than remembered: it settled lower than planned
                    corrections.append(MemoryCorrection(b.box, 0.0, 1000.0 * (top - b.top), "settled"))
                memory[k] = replace(b, base=top - b.size[2], seen=True)
                continue
        # what it stands on is seen where it was: it has moved (or was lost before). A seen
        # top of its size that the rest of the memory does not explain, nearest first
        rest, _ = memory_surface(memory, grid, grow, lift, skip=k)
        free = seen & (heights > rest + tol) & (heights >= b.size[2] - tol)
        tops = [t for t in fit_tops(heights, free, grid.cell, tol, cfg.memory_min_cells) if _size_matches(t, b, grid.cell, tol)]
        tops.sort(key=lambda t: float(np.hypot(*(t.centre - b.centre))))
        if tops:
            t = tops[0]
            yaw = t.yaw if b.size[0] >= b.size[1] else t.yaw + math.pi / 2
            moved = replace(b, centre=(float(t.centre[0]), float(t.centre[1])), yaw=yaw, base=t.height - b.size[2],
                            seen=True, lost=False, moved=True)
            memory[k] = moved
            corrections.append(MemoryCorrection(b.box, 1000.0 * float(np.hypot(*(t.centre - b.centre))),
                                                1000.0 * (moved.top - b.top), "found" if b.lost else "moved"))
        elif not b.lost:
            memory[k] = replace(b, lost=True)
            corrections.append(MemoryCorrection(b.box, math.nan, math.nan, "lost"))
    return memory, corrections


def remembered_edges(views: list[ViewEvidence], grid: BinGrid, memory: Sequence[RememberedBox],
                     cfg: HeightmapConfig) -> list[ViewEvidence] | None:
    """`views` with each cell that only points within `memory_sliver_m` of its sides raise to a
    remembered box's top, a box where the robot released it (not `moved`: a seen rectangle is
    known to a cell) whose footprint (grown by `memory_margin_m`) does not cover the cell but
    ends within the sliver of it, read without those points (`ViewEvidence.edge_free`): the
    box's edge seen a view's sideways offset too far. None where a view's reading without them
    is missing or sees less than `min_coverage` of the bin."""
    if any(v.edge_free is None or v.edge_free.coverage < cfg.min_coverage for v in views):
        return None
    grow, lift, tol = cfg.memory_margin_m, cfg.memory_top_margin_m, cfg.memory_tolerance_m
    covering, _ = memory_surface(memory, grid, grow, lift)
    beside, _ = memory_surface([b for b in memory if not b.moved], grid, grow + cfg.memory_sliver_m, lift)
    out = []
    for strict in views:
        edge_free = strict.edge_free
        with np.errstate(invalid="ignore"):
            raised = np.isfinite(strict.measured) & (strict.measured > edge_free.measured)
            edge = raised & (np.abs(strict.measured - beside) <= tol) & (covering < strict.measured - tol)
        out.append(replace(strict, measured=np.where(edge, edge_free.measured, strict.measured),
                           shadow=np.where(edge, edge_free.shadow, strict.shadow)))
    return out


def build_map(frames: DepthFrame | Sequence[DepthFrame], grid: BinGrid, memory: Sequence[RememberedBox],
              cfg: HeightmapConfig = HeightmapConfig()) -> MapResult:
    """`build_heightmap` of the frames, its hidden cells filled from the checked memory where
    it explains them (module docstring); never raises on bad frames."""
    L, W, H = grid.shape
    sliver = cfg.memory_sliver_m > cfg.edge_sliver_m  # the cell's own sliver narrower: `remembered_edges`
    views, problems = usable_views(frames, grid, cfg, edge_free=sliver and bool(memory))
    none = np.zeros((L, W), bool)
    if not views:
        return MapResult(_invalid(grid, "; ".join(problems) or "no frames"), list(memory), [], none, 0, True)
    least = cfg.ceil_tolerance * grid.cell
    margin = float(np.clip(cfg.noise_sigmas * max(v.noise_m for v in views), least, max(cfg.max_round_margin_m, least)))

    def fused_bound(views: list[ViewEvidence]) -> tuple[FusedHeights, np.ndarray]:
        fused = fuse_views(views, margin, cfg.fill_iterations)
        return fused, np.where(np.isnan(fused.heights), grid.inner_size[2], fused.heights)  # today's map

    fused, bound = fused_bound(views)
    checked, corrections = check_memory(memory, bound, fused.seen, grid, cfg)
    edges = remembered_edges(views, grid, checked, cfg) if sliver and any(not b.lost for b in checked) else None
    if edges is not None:
        fused, bound = fused_bound(edges)
    seen = fused.seen
    complete = not any(b.lost for b in checked)
    mem, _ = memory_surface(checked, grid, cfg.memory_margin_m, cfg.memory_top_margin_m)
    tol = cfg.memory_tolerance_m
    # a seen reading a remembered top within a cell of its footprint explains (its edge, a
    # view's sideways calibration error, a placement error) is no unknown surface
    loose, _ = memory_surface(checked, grid, cfg.memory_margin_m + grid.cell, cfg.memory_top_margin_m)
    unexplained = seen & (bound > loose + tol)
    far = cv2.distanceTransform((~unexplained).astype(np.uint8), cv2.DIST_L2, 5) * grid.cell > cfg.memory_reach_m
    explained = ~seen & far & complete
    # points no higher over the memory's surface than the views' noise are that surface: beside a
    # box's foot a hidden floor cell's few points read 2-4 mm, a whole cell up after rounding
    points = np.where(np.isfinite(fused.points), fused.points, 0.0)
    filled = np.minimum(bound, np.where(points <= mem + fused.tolerance, mem, points))
    # so is a seen floor where the robot put nothing: the bin's floor is known, and the highest of
    # a view's noisy floor points reads 2-3.4 mm, a cell up (a row of a hole the item needed)
    floor = seen & (mem == 0.0) & (bound <= fused.tolerance)
    heights = np.where(explained, filled, np.where(floor, 0.0, bound))
    hm = HeightmapResult(
        ok=True, reason="; ".join(problems), heightmap=heights_to_cells(heights, grid.cell, H, margin / grid.cell),
        heights_m=heights, observed=fused.observed, occluded=~seen, coverage=float(fused.observed.mean()),
        round_margin_m=margin, noisy=any(v.noisy for v in views))
    return MapResult(hm, checked, corrections, explained, int(unexplained.sum()), complete)
