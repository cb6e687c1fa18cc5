"""The cell's own items for the policy: what `gopt-cell train|eval --cell P | --catalog C` use,
and which checkpoint `--checkpoint auto` takes for a cell.

`ItemStream` is a cell (preset and catalog), a fixed buffer and a rule for the face the pick
puts up (`cell.planning.futures.PICK_FACES`). Its `item_types` are the catalog's boxes in the
cell's grid cells with their chances (`future_item_cells`, the same as a deliberating
episode's futures): what training draws from, one box at a time, until one fits nowhere. Its
`piles` are the seeded piles offline evaluation packs: the boxes of the physics episode of the
same seed (`pile_boxes`, in the order drawn), each with a face up drawn by the rule from its
own stream of that seed (`box_item_cells`), the sequence ending when the pile does. A box that
fits the bin on no face is left out of its pile.

A fine-tuned checkpoint records its stream (`describe`) in its JSON (`stream`); `--checkpoint
auto` takes the checkpoint in `policy/checkpoints/` whose stream has the cell's grid, catalog
(by content) and buffer (`MATCH_KEYS`; the pick-face rule is how it was trained, not what the
cell is), the one trained longest where several do, else the shipped one, and says which.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from cell.config import CellConfig
from cell.episode_config import AUTO_CHECKPOINT, SHIPPED_CHECKPOINT, EpisodeConfig, describe_buffer
from cell.planning.futures import box_item_cells, future_item_cells
from cell.scene.catalog import Catalog
from policy.dataset import Dataset, positive_scale
from policy.registry import DEFAULT_CHECKPOINTS

FACES_STREAM = 0xFACE  # a pile's faces up draw from their own stream of the pile's seed
CHECKPOINT_DIR = DEFAULT_CHECKPOINTS["gopt"].parent
# what a checkpoint's stream must share with the cell for `--checkpoint auto` to take it; its
# buffer must be the cell's or wider (`matching_checkpoint`)
MATCH_KEYS = ("bin_cells", "grid_cell", "catalog_sha256", "buffer_mode")


@dataclass(frozen=True)
class ItemStream:
    cell_config: CellConfig
    buffer_cm: float
    buffer_mode: str
    pick_faces: str = "area"

    @cached_property
    def catalog(self) -> Catalog:
        return self.cell_config.pile.load_catalog()

    @property
    def bin_cells(self) -> tuple[int, int, int]:
        return self.cell_config.bins.grid_size()

    def item_types(self) -> tuple[np.ndarray, np.ndarray]:
        """(types (T, 3) cells, probabilities (T,)): the next item, whatever came before."""
        return future_item_cells(self.catalog.size_distribution(), self.cell_config.bins.grid_cell, self.bin_cells,
                                 self.buffer_cm, self.buffer_mode, self.pick_faces)

    def piles(self, instances: int, seed: int = 0) -> Dataset:
        """The piles of seeds `seed` .. `seed + instances - 1` as item sequences in cells."""
        from cell.scene.pile import pile_boxes  # MuJoCo: only when piles are drawn

        instances = positive_scale(instances, "number of piles")
        grid_cell = self.cell_config.bins.grid_cell
        sequences = []
        for s in range(seed, seed + instances):
            faces = np.random.default_rng((s, FACES_STREAM))
            sequence = []
            for box in pile_boxes(np.random.default_rng(s), self.cell_config, self.catalog):
                options = box_item_cells(box.size, grid_cell, self.bin_cells, self.buffer_cm, self.buffer_mode,
                                         self.pick_faces)
                if options:
                    sequence.append(options[faces.choice(len(options), p=[q for _, q in options])][0])
            sequences.append(sequence)
        items = np.zeros((instances, max(map(len, sequences)), 3), np.int32)
        for i, sequence in enumerate(sequences):
            items[i, :len(sequence)] = sequence
        return Dataset(self.bin_cells, items, self.item_types()[0],
                       f"{self.label()}: piles of seeds {seed}..{seed + instances - 1}")

    def describe(self) -> dict:
        """What a checkpoint trained on this stream records (`stream` in its JSON)."""
        return {"cell_preset": self.cell_config.preset or "default", "catalog": self.catalog.name,
                "catalog_sha256": self.catalog.sha256, "grid_cell": self.cell_config.bins.grid_cell,
                "bin_cells": list(self.bin_cells), "buffer_cm": self.buffer_cm, "buffer_mode": self.buffer_mode,
                "pick_faces": self.pick_faces}

    def cell_label(self, buffer_cm: float | None = None) -> str:
        """What `--checkpoint auto` matches, in words (at `buffer_cm` instead of the stream's)."""
        buffer = self.buffer_cm if buffer_cm is None else buffer_cm
        return (f"cell {self.cell_config.preset or 'default'}, catalog {self.catalog.name}, "
                f"{describe_buffer(buffer, self.buffer_mode)}")

    def label(self) -> str:
        return f"{self.cell_label()}, {self.pick_faces} faces"


def matching_checkpoint(stream: ItemStream, directory: Path | None = None) -> tuple[Path, float] | None:
    """The checkpoint in `directory` (default: policy/checkpoints/) trained for the stream's cell
    and catalog at its buffer or the nearest wider one, with the buffer (cm) it was trained at: the
    one with the most env steps (then the first by name) where several are; None if none is. A wider buffer serves a narrower one: the
    paper cell's 0.7 cm checkpoint packed 61.1 % of its 20 seeded episodes at 0 cm, one trained at
    0 cm 59.3 % (with twice the false no-fits: its tighter packings leave the map's errors no room),
    the shipped one 55.8 % (docs/gopt-training.md)."""
    from policy.checkpoint import policy_record  # torch: only when a checkpoint is chosen

    described = stream.describe()
    want = {k: described[k] for k in MATCH_KEYS}
    found = []
    for path in sorted((directory or CHECKPOINT_DIR).glob("*.safetensors")):
        record = policy_record(path)
        made = record.get("stream") or {}
        buffer = made.get("buffer_cm")
        if all(made.get(k) == v for k, v in want.items()) and buffer is not None and buffer >= described["buffer_cm"]:
            found.append((buffer, -(record.get("env_steps") or 0), path.name, path))
    if not found:
        return None
    buffer, _, _, path = min(found)
    return path, buffer


_said: set[str] = set()


def shown(path: Path) -> Path:
    """`path` from the current folder where it lies under it."""
    try:
        return path.resolve().relative_to(Path.cwd())
    except ValueError:
        return path


def auto_checkpoint(stream: ItemStream | None) -> Path:
    """The checkpoint `--checkpoint auto` takes for `stream` (None: no cell, the shipped one), said
    once per process in one line on stderr."""
    found = None if stream is None else matching_checkpoint(stream)
    if found is not None:
        path, trained = found
        wider = "" if trained == stream.buffer_cm else f" (the nearest wider buffer to {stream.buffer_cm:g} cm)"
        line = f"checkpoint auto: {shown(path)}, fine-tuned for {stream.cell_label(trained)}{wider}"
    else:
        path = DEFAULT_CHECKPOINTS["gopt"]
        why = ("no cell to match (--cell or --catalog)" if stream is None else
               f"none in {shown(CHECKPOINT_DIR)} fine-tuned for {stream.cell_label()}")
        line = f"checkpoint auto: the shipped {shown(path)} ({why})"
    if line not in _said:
        _said.add(line)
        print(line, file=sys.stderr)
    return path


def resolve_checkpoint(cell_config: CellConfig, cfg: EpisodeConfig) -> EpisodeConfig:
    """`cfg` with `checkpoint = "auto"` (the default) made a file for its cell and buffer: the
    fine-tuned one or "" (the shipped one); "" for a policy without weights of its own, and for
    "shipped". Other configs as they are."""
    if cfg.checkpoint == SHIPPED_CHECKPOINT:
        return dataclasses.replace(cfg, checkpoint="")
    if cfg.checkpoint != AUTO_CHECKPOINT:
        return cfg
    if cfg.policy not in DEFAULT_CHECKPOINTS:
        return dataclasses.replace(cfg, checkpoint="")
    path = auto_checkpoint(ItemStream(cell_config, cfg.buffer_cm, cfg.buffer_mode))
    return dataclasses.replace(cfg, checkpoint="" if path == DEFAULT_CHECKPOINTS["gopt"] else str(path))
