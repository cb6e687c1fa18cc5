"""The items a deliberating policy may expect next in the cell: the pile's catalog as grid cells.

A strictly online planner must not look at the boxes still in the pile, but it knows the
catalog they were drawn from (`policy.deliberate` samples its futures from this). Each SKU
(or, for the retail rule, each combination of edge steps, all equally likely) comes up with
the SKU's weight, standing on one of its three axes; the cup picks a top face, and a box lies
on a face about as often as that face is large (an estimate: a box dropped on a heap comes to
rest on a big face more often than on a small one), so the axis up is drawn with the area of
the face it is normal to. Footprints get the episode's fixed buffer as `planned_sizes` adds it
(none for the adaptive buffer, which adds only what a side needs), then round up to cells as
the episode's measured boxes do. Types that cannot fit the bin in either orientation are left
out: the robot never plans them (it puts a box too tall for the bin back).
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from cell.episode_config import ADAPTIVE, inflated, to_cells


def future_item_cells(sizes: list[tuple[tuple[float, float, float], float]], cell_m: float,
                      bin_cells: tuple[int, int, int], buffer_cm: float,
                      buffer_mode: str) -> tuple[np.ndarray, np.ndarray]:
    """(types (T, 3) int cells as (length, width, height), probabilities (T,)) of the next item,
    from the catalog's (size in m, probability) list (`Catalog.size_distribution`)."""
    L, W, H = bin_cells
    weights: dict[tuple[int, int, int], float] = defaultdict(float)
    for size, p in sizes:
        areas = [size[(k + 1) % 3] * size[(k + 2) % 3] for k in range(3)]
        for up in range(3):
            a, b = sorted((size[(up + 1) % 3], size[(up + 2) % 3]), reverse=True)
            if buffer_mode != ADAPTIVE:
                a, b = inflated(a, buffer_cm, buffer_mode), inflated(b, buffer_cm, buffer_mode)
            cells = (to_cells(a, cell_m), to_cells(b, cell_m), to_cells(size[up], cell_m))
            fits = cells[2] <= H and ((cells[0] <= L and cells[1] <= W) or (cells[1] <= L and cells[0] <= W))
            if fits:
                weights[cells] += p * areas[up] / sum(areas)
    if not weights:
        raise ValueError(f"no box of the catalog fits a {L}x{W}x{H} bin")
    types = sorted(weights)
    probs = np.array([weights[t] for t in types])
    return np.array(types, np.int32), probs / probs.sum()
