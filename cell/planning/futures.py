"""The cell's items in its own grid cells: each catalog box as the planner will be given it.

A box comes to the packing bin with the top face the cup picked (a suction cup from above
cannot turn it over), so of its three axes the pick decides which stands up, and the policy
only turns it 90 degrees about that axis. `pick_faces` says how often each face comes up:

- `area` (the default): a face about as often as it is large (a box dropped on a heap comes
  to rest on a big face more often than on a small one). On the paper preset's 40 recorded
  episodes (docs/judge/paper/episodes.jsonl, 453 items that are not cubes, their true edges
  `true_mm` with the one standing up last) its log-likelihood is -317.8, against -318.2 for
  `all`; the box lying on its largest face, the other approximation the picker suggests
  (`highest` first), is contradicted by half of them (227 stood on a smaller face);
- `all`: each of the three axes up equally often (all faces at random).

Footprints get the episode's fixed buffer as `planned_sizes` adds it (none for the adaptive
buffer, which adds only what a side needs), then round up to cells as the episode's measured
boxes do. A face up on which the box does not fit the bin in either orientation is left out
and the box's other faces share its chance: the robot never plans it (it puts a box too tall
for the bin back and picks it again later).

`future_item_cells` is the distribution over the whole catalog: what a deliberating policy
draws its futures from (`--deliberate`) and what `gopt-cell train --cell` trains on
(`cell.item_stream`); `box_item_cells` is one box's share of it, what a seeded pile draws from.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from cell.episode_config import ADAPTIVE, inflated, to_cells
from policy.errors import InputError

PICK_FACES = ("area", "all")

Cells = tuple[int, int, int]


def box_item_cells(size: tuple[float, float, float], cell_m: float, bin_cells: Cells, buffer_cm: float,
                   buffer_mode: str, pick_faces: str = "area") -> list[tuple[Cells, float]]:
    """(cells as (length, width, height), probability) of each axis the box of `size` (m) can stand
    on in the bin, long footprint side first; empty when it fits on none."""
    L, W, H = bin_cells
    weights = [size[(k + 1) % 3] * size[(k + 2) % 3] if pick_faces == "area" else 1.0 for k in range(3)]
    out = []
    for up in range(3):
        a, b = sorted((size[(up + 1) % 3], size[(up + 2) % 3]), reverse=True)
        if buffer_mode != ADAPTIVE:
            a, b = inflated(a, buffer_cm, buffer_mode), inflated(b, buffer_cm, buffer_mode)
        cells = (to_cells(a, cell_m), to_cells(b, cell_m), to_cells(size[up], cell_m))
        if cells[2] <= H and ((cells[0] <= L and cells[1] <= W) or (cells[1] <= L and cells[0] <= W)):
            out.append((cells, weights[up]))
    total = sum(w for _, w in out)
    return [(cells, w / total) for cells, w in out]


def future_item_cells(sizes: list[tuple[tuple[float, float, float], float]], cell_m: float,
                      bin_cells: Cells, buffer_cm: float, buffer_mode: str,
                      pick_faces: str = "area") -> tuple[np.ndarray, np.ndarray]:
    """(types (T, 3) int cells as (length, width, height), probabilities (T,)) of the next item,
    from the catalog's (size in m, probability) list (`Catalog.size_distribution`)."""
    weights: dict[Cells, float] = defaultdict(float)
    for size, p in sizes:
        for cells, q in box_item_cells(size, cell_m, bin_cells, buffer_cm, buffer_mode, pick_faces):
            weights[cells] += p * q
    if not weights:
        raise InputError(f"no box of the catalog fits a {'x'.join(map(str, bin_cells))} bin")
    types = sorted(weights)
    probs = np.array([weights[t] for t in types])
    return np.array(types, np.int32), probs / probs.sum()
