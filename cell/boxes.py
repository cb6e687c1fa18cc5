"""The box catalog: cardboard shipping boxes drawn for the source pile.

Edges are drawn uniformly in [min_edge, max_edge] and rounded to 5 mm (catalog sizes);
mass is volume x density (a shipping box with light goods), friction that of
cardboard on cardboard. The pile keeps drawing until it holds at least `min_boxes`
boxes and `fill_ratio` x the packing bin's volume, so the packing bin can be filled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.config import PileConfig

N_LOOKS = 4  # cardboard materials in assets/cardboard.xml (box_0 .. box_3)
EDGE_STEP = 0.005


@dataclass(frozen=True)
class BoxSpec:
    size: tuple[float, float, float]  # full edge lengths (x, y, z) in the box frame, m
    mass: float  # kg
    friction: float
    look: int  # index of the cardboard material

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    @property
    def half_size(self) -> np.ndarray:
        return np.asarray(self.size) / 2


def draw_edge(rng: np.random.Generator, pile: PileConfig) -> float:
    lo, hi = np.ceil(pile.min_edge / EDGE_STEP - 1e-9), np.floor(pile.max_edge / EDGE_STEP + 1e-9)
    return float(rng.integers(int(lo), int(hi) + 1) * EDGE_STEP)


def draw_pile(rng: np.random.Generator, pile: PileConfig, packing_volume: float) -> list[BoxSpec]:
    """Boxes for one source pile; the same generator state gives the same pile."""
    boxes: list[BoxSpec] = []
    while len(boxes) < pile.min_boxes or sum(b.volume for b in boxes) < pile.fill_ratio * packing_volume:
        size = (draw_edge(rng, pile), draw_edge(rng, pile), draw_edge(rng, pile))
        volume = float(np.prod(size))
        boxes.append(BoxSpec(size=size, mass=volume * pile.density, friction=pile.friction, look=int(rng.integers(N_LOOKS))))
    return boxes
