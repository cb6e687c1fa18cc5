"""Box catalogs: what the source pile is drawn from, as data.

A catalog is either the built-in `retail` rule (each edge drawn on its own, uniformly in
5 mm steps from `pile.min_edge` to `pile.max_edge`: the draw every figure before catalogs
were data was measured with, kept bit for bit) or a list of SKUs: a shipped CSV named
in `CATALOG_DIR` (`--catalog paper_grid`) or a user's CSV file (`--catalog my_boxes.csv`)
with the header `name,length_mm,width_mm,height_mm` and optional `mass_kg` (default:
volume x `pile.density`) and `weight` (relative frequency, default 1). The pile draws
SKUs with those frequencies until its volume target (`cell.scene.catalog.draw_pile`).

A catalog is checked before anything is built: every box must fit the packing bin in some
orientation, have a face the cup can seal on, and weigh what the cup and the arm can lift.
Each catalog carries the sha256 of its definition so a record says what made it.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from policy.errors import InputError

N_LOOKS = 4  # cardboard materials in assets/cardboard.xml (box_0 .. box_3)
EDGE_STEP = 0.005  # the retail rule's catalog step
RETAIL = "retail"
CATALOG_DIR = Path(__file__).resolve().parent / "catalogs"
REQUIRED_COLUMNS = ("name", "length_mm", "width_mm", "height_mm")
OPTIONAL_COLUMNS = ("mass_kg", "weight")
# The cup needs its whole disk on a face plus this much face beyond its lip on each side
# (the seal check's own rule is the disk inside the face; perception fits the disk on a
# 2 mm raster, so a face only just the cup's size is never found pickable).
SEAL_MARGIN_M = 0.002
MAX_SKUS = 10_000
GRAVITY = 9.81
# a SKU's contents vary: the cell takes its told mass within this (the pile's own spread is
# the simulator's, `pile.mass_spread`; a catalog states a nominal weight)
WEIGHT_TOLERANCE = 0.3
MIN_CUP_M, MAX_CUP_M = 0.01, 0.1  # the cups a cell is fitted with (`suction.cup_diameter`'s range)


@dataclass(frozen=True)
class BoxSpec:
    size: tuple[float, float, float]  # full edge lengths (x, y, z) in the box frame, m
    mass: float  # kg
    friction: float
    look: int  # index of the cardboard material
    com: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, centre of mass from the box's centre, box frame

    @property
    def volume(self) -> float:
        return float(np.prod(self.size))

    @property
    def half_size(self) -> np.ndarray:
        return np.asarray(self.size) / 2


@dataclass(frozen=True)
class Sku:
    name: str
    size: tuple[float, float, float]  # m, as the catalog lists it
    mass: float | None  # kg; None: volume x density
    weight: float  # relative frequency in the pile


@dataclass(frozen=True)
class Catalog:
    """The boxes a pile can hold; `skus` empty means the retail edge rule over `edge_range`."""

    name: str
    sha256: str
    skus: tuple[Sku, ...] = ()
    edge_range: tuple[float, float] = (0.05, 0.16)

    @property
    def min_edge(self) -> float:
        return min(min(s.size) for s in self.skus) if self.skus else self.edge_range[0]

    @property
    def max_edge(self) -> float:
        return max(max(s.size) for s in self.skus) if self.skus else self.edge_range[1]

    def extremes(self) -> list[tuple[tuple[float, float, float], float | None]]:
        """(size, mass or None) of every box the checks must pass: each SKU, or the retail
        rule's largest and smallest cube (any edge can take either end)."""
        if self.skus:
            return [(s.size, s.mass) for s in self.skus]
        lo, hi = self.edge_range
        return [((hi, hi, hi), None), ((lo, lo, lo), None)]

    def standing_extremes(self, bin_inner: Sequence[float]) -> tuple[tuple[float, str], tuple[float, str]]:
        """(height, label) of the lowest and the tallest any box stands in the packing bin, on
        any face whose edges fit its floor and no taller than it is deep: how far a box can
        hang below the cup when the arm carries it there (`check_catalog` has made sure every
        box stands on some face)."""
        heights = [(h, box_label(self, size)) for size, _ in self.extremes() for h in standing_heights(size, bin_inner)]
        return min(heights), max(heights)

    def draw_size(self, rng: np.random.Generator) -> tuple[tuple[float, float, float], float | None]:
        if not self.skus:
            return (_retail_edge(rng, self.edge_range), _retail_edge(rng, self.edge_range),
                    _retail_edge(rng, self.edge_range)), None
        sku = self.skus[int(rng.choice(len(self.skus), p=_probabilities(self.skus)))]
        return sku.size, sku.mass

    def size_distribution(self) -> list[tuple[tuple[float, float, float], float]]:
        """(size in m, probability) of every size `draw_size` can give (the retail rule: each
        combination of edge steps, all equally likely)."""
        if self.skus:
            return [(s.size, float(p)) for s, p in zip(self.skus, _probabilities(self.skus))]
        lo, hi = _retail_steps(self.edge_range)
        steps = range(lo, hi + 1)
        return [(tuple(k * EDGE_STEP for k in combo), 1.0 / len(steps) ** 3)
                for combo in itertools.product(steps, repeat=3)]

    @property
    def mean_volume(self) -> float:
        """m^3, what `draw_size` gives on average: a pile of volume V takes about V / this boxes."""
        if self.skus:
            return float(np.dot(_probabilities(self.skus), [np.prod(s.size) for s in self.skus]))
        lo, hi = _retail_steps(self.edge_range)
        return ((lo + hi) / 2 * EDGE_STEP) ** 3  # three independent edges, each uniform over the steps

    def mean_mass(self, density: float) -> float:
        """kg, what `draw_size` gives on average, a SKU without `mass_kg` weighing its volume x `density`."""
        if not self.skus:
            return self.mean_volume * density
        masses = [s.mass if s.mass is not None else float(np.prod(s.size)) * density for s in self.skus]
        return float(np.dot(_probabilities(self.skus), masses))


def standing_heights(size: Sequence[float], bin_inner: Sequence[float]) -> list[float]:
    """The heights a box of `size` stands at in a bin of `bin_inner` (length, width, depth):
    each edge no longer than the bin is deep whose other two edges fit its floor either way round."""
    length, width, depth = bin_inner
    out = []
    for k, h in enumerate(size):
        a, b = (e for i, e in enumerate(size) if i != k)
        if h <= depth + 1e-9 and ((a <= length + 1e-9 and b <= width + 1e-9) or (a <= width + 1e-9 and b <= length + 1e-9)):
            out.append(float(h))
    return out


def _retail_steps(edge_range: tuple[float, float]) -> tuple[int, int]:
    """The retail rule's shortest and longest edge in EDGE_STEP units."""
    return int(np.ceil(edge_range[0] / EDGE_STEP - 1e-9)), int(np.floor(edge_range[1] / EDGE_STEP + 1e-9))


def _retail_edge(rng: np.random.Generator, edge_range: tuple[float, float]) -> float:
    lo, hi = _retail_steps(edge_range)
    return float(rng.integers(lo, hi + 1) * EDGE_STEP)


@lru_cache(maxsize=64)
def _probabilities(skus: tuple[Sku, ...]) -> np.ndarray:
    w = np.array([s.weight for s in skus], dtype=float)
    return w / w.sum()


def catalog_names() -> list[str]:
    return [RETAIL, *sorted(p.stem for p in CATALOG_DIR.glob("*.csv"))]


def is_catalog_file(spec: str) -> bool:
    return spec.lower().endswith(".csv") or "/" in spec


def load_catalog(spec: str, min_edge: float = 0.05, max_edge: float = 0.16) -> Catalog:
    """The catalog named `spec` (or the CSV file at that path); InputError with one line
    naming the problem for anything unreadable or malformed."""
    if spec == RETAIL:
        definition = f"retail: edges uniform in {EDGE_STEP:g} m steps from {min_edge:g} to {max_edge:g} m"
        return Catalog(RETAIL, hashlib.sha256(definition.encode()).hexdigest(), (), (min_edge, max_edge))
    if is_catalog_file(spec):
        path = Path(spec)
    else:
        path = CATALOG_DIR / f"{spec}.csv"
        if not path.is_file():
            raise InputError(f"unknown catalog {spec!r} (shipped: {', '.join(catalog_names())}; or a .csv file)")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read catalog {spec}: {exc.strerror}") from None
    return _parse(path.stem, raw, spec)


def _parse(name: str, raw: bytes, where: str) -> Catalog:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"catalog {where} is not UTF-8 text") from None
    rows = csv.reader(io.StringIO(text))
    header = next(rows, None)
    if not header or not any(h.strip() for h in header):
        raise InputError(f"catalog {where} is empty (needs the header {','.join(REQUIRED_COLUMNS)})")
    header = [h.strip() for h in header]
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(f"catalog {where} lacks the column {missing[0]} (needs {','.join(REQUIRED_COLUMNS)})")
    unknown = [h for h in header if h not in REQUIRED_COLUMNS + OPTIONAL_COLUMNS]
    if unknown:
        raise InputError(f"catalog {where}: unknown column {unknown[0]!r} "
                         f"(known: {', '.join(REQUIRED_COLUMNS + OPTIONAL_COLUMNS)})")
    col = {h: i for i, h in enumerate(header)}
    skus: list[Sku] = []
    for line, row in enumerate(rows, start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(row) != len(header):
            raise InputError(f"catalog {where} line {line}: {len(row)} fields, the header has {len(header)}")

        def number(column: str, default: float | None = None, allow_zero: bool = False) -> float | None:
            if column not in col or not row[col[column]].strip():
                if default is None and column in REQUIRED_COLUMNS:
                    raise InputError(f"catalog {where} line {line}: {column} is empty")
                return default
            text_value = row[col[column]].strip()
            try:
                value = float(text_value)
            except ValueError:
                raise InputError(f"catalog {where} line {line}: {column} {text_value!r} is not a number") from None
            if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
                raise InputError(f"catalog {where} line {line}: {column} must be a positive number, got {text_value}")
            return value

        sku_name = row[col["name"]].strip() or f"line {line}"
        size = tuple(number(c) / 1000.0 for c in REQUIRED_COLUMNS[1:])
        skus.append(Sku(sku_name, size, number("mass_kg"), number("weight", 1.0, allow_zero=True)))  # type: ignore[arg-type]
        if len(skus) > MAX_SKUS:
            raise InputError(f"catalog {where} lists more than {MAX_SKUS} boxes")
    if not skus:
        raise InputError(f"catalog {where} lists no boxes")
    if sum(s.weight for s in skus) <= 0:
        raise InputError(f"catalog {where}: every weight is 0, nothing can be drawn")
    return Catalog(name, hashlib.sha256(raw).hexdigest(), tuple(skus))


def check_catalog(catalog: Catalog, bin_inner: Sequence[float], cup_diameter: float, density: float,
                  max_payload_kg: float, max_pull_n: float) -> None:
    """InputError for the first box the cell could never pack: one that fits the packing bin
    in no orientation (upright boxes on either face), has no face the cup can seal on, or is
    heavier than the arm's payload or the cup's hold."""
    face_min = cup_diameter + 2 * SEAL_MARGIN_M
    for size, mass in catalog.extremes():
        label = box_label(catalog, size)
        edges = sorted(size)
        if not standing_heights(size, bin_inner):
            raise InputError(f"catalog {catalog.name}: {label} fits the packing bin {tuple(bin_inner)} m in no orientation")
        if edges[1] < face_min:  # the largest face's shorter edge
            raise InputError(f"catalog {catalog.name}: {label} has no face the {1000 * cup_diameter:g} mm cup can seal on "
                             f"(needs a face at least {1000 * face_min:g} mm on each side)")
        kg = mass if mass is not None else float(np.prod(size)) * density
        if kg > max_payload_kg:
            raise InputError(f"catalog {catalog.name}: {label} weighs {kg:.2f} kg, over the arm's payload of "
                             f"{max_payload_kg:g} kg with the tool")
        if kg * GRAVITY > max_pull_n:
            raise InputError(f"catalog {catalog.name}: {label} weighs {kg:.2f} kg, more than the cup holds "
                             f"({max_pull_n:.0f} N)")


@dataclass(frozen=True)
class WeakHold:
    """A box whose heaviest (told mass and `WEIGHT_TOLERANCE`) would load the cup past the
    moment it may hold, sealed at the end of its largest face and hanging upright."""

    label: str
    moment: float  # N m it would load the cup with there
    limit: float  # N m the cup may hold


def weak_holds(catalog: Catalog, cup_diameter: float, density: float, held_moment: float) -> list[WeakHold]:
    """The boxes a cup of `cup_diameter` would hold only near their centre (`WeakHold`). On a
    heap the cup seals where a face is clear, not where its box's centre is: an integrator fits
    a cup that holds each box sealed anywhere on its largest face (the face it is picked by
    most), its whole disk on it. `held_moment`: N m that cup may hold."""
    weak = []
    for size, mass in catalog.extremes():
        kg = mass if mass is not None else float(np.prod(size)) * density
        lever = max(0.0, max(size) / 2 - cup_diameter / 2 - SEAL_MARGIN_M)
        moment = kg * (1.0 + WEIGHT_TOLERANCE) * GRAVITY * lever
        if moment > held_moment:
            weak.append(WeakHold(box_label(catalog, size), moment, held_moment))
    return weak


def largest_sealing_cup(catalog: Catalog) -> float:
    """m, the largest cup, in whole mm and at most `MAX_CUP_M`, whose disk with `SEAL_MARGIN_M`
    round it fits the largest face of every box the catalog can draw."""
    shorter = min(sorted(size)[1] for size, _ in catalog.extremes())
    return min(MAX_CUP_M, math.floor(round(1000 * (shorter - 2 * SEAL_MARGIN_M), 6)) / 1000)


def fitted_cup(catalog: Catalog, density: float, held_moment: Callable[[float], float]) -> float:
    """m, the cup a cell built for `catalog` is fitted with: the smallest, in whole mm, that holds
    every box sealed anywhere on its largest face within `held_moment(d)` N m (`weak_holds`; a
    smaller cup seals on more of a heap's partly covered faces), or where none does, the largest
    that seals on every box (`largest_sealing_cup`)."""
    largest = largest_sealing_cup(catalog)
    sizes = [d / 1000 for d in range(int(round(1000 * MIN_CUP_M)), int(round(1000 * largest)) + 1)]
    return next((d for d in sizes if not weak_holds(catalog, d, density, held_moment(d))), largest)


def box_label(catalog: Catalog, size: tuple[float, float, float]) -> str:
    dims = " x ".join(f"{1000 * e:g}" for e in size)
    named = [s.name for s in catalog.skus if s.size == size]
    return f"box {named[0]!r} ({dims} mm)" if named else f"a {dims} mm box"


def draw_pile(rng: np.random.Generator, catalog: Catalog, min_boxes: int, fill_ratio: float, packing_volume: float,
              density: float, friction: float, max_boxes: int) -> list[BoxSpec]:
    """Boxes for one source pile: at least `min_boxes` and `fill_ratio` x the packing bin's
    volume; the same generator state gives the same pile."""
    boxes: list[BoxSpec] = []
    while len(boxes) < min_boxes or sum(b.volume for b in boxes) < fill_ratio * packing_volume:
        if len(boxes) == max_boxes:
            raise InputError(f"the pile needs more than {max_boxes} boxes of catalog {catalog.name} to reach "
                             f"{fill_ratio:g} packing-bin volumes: lower pile.fill_ratio or pile.min_boxes")
        size, mass = catalog.draw_size(rng)
        volume = float(np.prod(size))
        boxes.append(BoxSpec(size=size, mass=mass if mass is not None else volume * density, friction=friction,
                             look=int(rng.integers(N_LOOKS))))
    return boxes
