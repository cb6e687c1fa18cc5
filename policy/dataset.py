"""Item-sequence datasets (`.npz`): the fixed test instances every evaluation reads.

Format (SPEC §2): `bin_size` (3,), `items` (n, len, 3) integers, `item_types` (T, 3),
`seed`, `description`. A bin scale s multiplies the bin and every item, so Bin-10/30/50/100
use the same sequences; `with_bin` puts them (items optionally scaled) in any other bin,
e.g. the real cell's 80 x 52 x 30 grid. `sample_rs_dataset` draws new RS files; with its
defaults it reproduces the shipped `rs10_test.npz` exactly.
"""

from __future__ import annotations

import itertools
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from policy.bounds import check_seed
from policy.errors import InputError
from policy.files import atomic_write

DEFAULT_DATASET = Path(__file__).parent / "data" / "rs10_test.npz"
REQUIRED_KEYS = ("bin_size", "items")

# Upper bounds the CLI checks before allocating, generous over every real use.
# A bin side of at most 1000 cells (10x Bin-100, 12x the cell's 80 x 52 x 30 grid): a
# heightmap is L x W int32, 4 MB at 1000 x 1000, so `bench env`'s 64 bins hold 256 MB, and
# the Placement Generator's int64 work arrays (a few entries per pair of distinct x and y
# edges) stay in the hundreds of MB; 40000 x 40000 would ask for 6.4 GB per heightmap.
MAX_BIN_SIDE = 1000
MAX_BIN_SCALE = MAX_BIN_SIDE // 10  # Bin-10 S is a (10 S)^3 bin: Bin-100 is S = 10
MAX_ITEM_SCALE = MAX_BIN_SIDE  # an item's side is at least K, and must fit a bin side
# A test file of at most 20 M items: sampling holds about 20 bytes per item (int64 draws
# and the int32 sizes), 400 MB; the shipped files hold 150 k (1000 x 150) and 300 k.
MAX_INSTANCES = 1_000_000
MAX_LENGTH = 100_000
MAX_ITEMS = 20_000_000
MAX_FILE_SIDE = int(np.iinfo(np.int16).max)  # the file stores sizes as int16 (SPEC §2)


def rs_item_types(scale: int = 1) -> np.ndarray:
    """The RS item types {1..5}^3 times `scale` (125, 3), in lexicographic order."""
    return np.array(list(itertools.product(range(1, 6), repeat=3)), np.int32) * int(scale)


def check_items_fit(bin_size, items: np.ndarray) -> None:
    """InputError unless every item fits the bin upright in one of its two orientations."""
    L, W, H = (int(v) for v in bin_size)
    if min(L, W, H) <= 0:
        raise InputError(f"bin size must be positive, got {L}x{W}x{H}")
    flat = np.asarray(items).reshape(-1, 3)
    if flat.size and flat.min() <= 0:
        raise InputError("item dimensions must be positive integers")
    l, w, h = flat[:, 0], flat[:, 1], flat[:, 2]
    fits = (h <= H) & (((l <= L) & (w <= W)) | ((w <= L) & (l <= W)))
    if not fits.all():
        bad = flat[np.argmin(fits)]
        raise InputError(f"item {bad[0]}x{bad[1]}x{bad[2]} does not fit in the {L}x{W}x{H} bin")


def positive_scale(s, what: str) -> int:
    """`s` as an int; InputError unless it is a positive integer."""
    if int(s) != s or s <= 0:
        raise InputError(f"{what} must be a positive integer, got {s}")
    return int(s)


@dataclass(frozen=True)
class Dataset:
    """Validated test instances: every item fits `bin_size`. Built in memory (the cell's seeded
    piles, `cell.item_stream`), a sequence shorter than `len` ends in rows of zeros."""

    bin_size: tuple[int, int, int]
    items: np.ndarray  # (n, len, 3) int32
    item_types: np.ndarray  # (T, 3) int32
    description: str

    def scaled(self, s: int) -> "Dataset":
        """Bin-(10 s): bin and items multiplied by s."""
        s = positive_scale(s, "bin scale")
        return self.with_bin(tuple(v * s for v in self.bin_size), item_scale=s)

    def with_bin(self, bin_size, item_scale: int = 1) -> "Dataset":
        """The same sequences, every item times `item_scale`, in another bin; InputError if an
        item cannot fit. The real cell's grid: `with_bin((80, 52, 30), item_scale=3)`, the
        RS items {3, 6, .., 15}^3 of Bin-30 in the 80 x 52 x 30 packing bin."""
        k = positive_scale(item_scale, "item scale")
        bin_size = tuple(int(v) for v in bin_size)
        items = self.items * k
        check_items_fit(bin_size, items)
        return replace(
            self,
            bin_size=bin_size,
            items=items,
            item_types=self.item_types * k,
            description=self.description if k == 1 else f"{self.description} (items x{k})",
        )

    def head(self, n: int) -> "Dataset":
        """The first n instances."""
        if n <= 0:
            raise InputError(f"number of instances must be positive, got {n}")
        return replace(self, items=self.items[:n])


def load_dataset(path: str | Path = DEFAULT_DATASET) -> Dataset:
    """Read and validate a dataset file; InputError on any problem."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"dataset file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in REQUIRED_KEYS if k not in data.files]
            if missing:
                raise InputError(f"dataset {path} lacks keys: {', '.join(missing)}")
            bin_size = np.asarray(data["bin_size"])
            items = np.asarray(data["items"])
            item_types = np.asarray(data["item_types"]) if "item_types" in data.files else None
            description = str(data["description"]) if "description" in data.files else path.name
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"cannot read dataset {path}: {exc}") from None
    if bin_size.shape != (3,) or not np.issubdtype(bin_size.dtype, np.integer):
        raise InputError(f"dataset {path}: bin_size must be 3 integers")
    if items.ndim != 3 or items.shape[2] != 3 or items.shape[0] == 0 or items.shape[1] == 0:
        raise InputError(f"dataset {path}: items must have shape (n, len, 3), got {items.shape}")
    if not np.issubdtype(items.dtype, np.integer):
        raise InputError(f"dataset {path}: items must be integers")
    check_items_fit(bin_size, items)
    items = items.astype(np.int32)
    if item_types is None or item_types.ndim != 2 or item_types.shape[1:] != (3,):
        item_types = np.unique(items.reshape(-1, 3), axis=0)
    return Dataset(
        bin_size=tuple(int(v) for v in bin_size),
        items=items,
        item_types=item_types.astype(np.int32),
        description=description,
    )


def sample_rs_dataset(
    instances: int = 1000,
    length: int = 150,
    seed: int = 7,
    bin_size=(10, 10, 10),
    item_scale: int = 1,
) -> Dataset:
    """`instances` RS sequences of `length` items, each drawn uniformly from the 125 types
    {1..5}^3 times `item_scale` with `np.random.default_rng(seed)`. The defaults give
    `rs10_test.npz` item for item."""
    n = positive_scale(instances, "number of instances")
    length = positive_scale(length, "sequence length")
    k = positive_scale(item_scale, "item scale")
    seed = check_seed(seed)
    bin_size = tuple(int(v) for v in bin_size)
    types = rs_item_types(k)
    check_items_fit(bin_size, types)
    items = types[np.random.default_rng(seed).integers(0, len(types), size=(n, length))]
    L, W, H = bin_size
    scale = "" if k == 1 else f" x{k}"
    description = (
        f"RS test set, {L}x{W}x{H} bin: {n} sequences of {length} items drawn uniformly "
        f"from the 125 types {{1..5}}^3{scale}, numpy default_rng({seed})"
    )
    return Dataset(bin_size=bin_size, items=items, item_types=types, description=description)


def save_dataset(path: str | Path, dataset: Dataset, seed: int) -> None:
    """Write `dataset` in the SPEC §2 format (int16 sizes), atomically."""
    if max(dataset.bin_size) > MAX_FILE_SIDE:
        raise InputError(f"bin size {dataset.bin_size} does not fit the format's int16")

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:  # a file object: np.savez would append ".npz" to a name
            np.savez_compressed(
                f,
                bin_size=np.asarray(dataset.bin_size, np.int16),
                items=dataset.items.astype(np.int16),
                item_types=dataset.item_types.astype(np.int16),
                seed=np.int64(seed),
                description=np.str_(dataset.description),
            )

    atomic_write(path, write)
