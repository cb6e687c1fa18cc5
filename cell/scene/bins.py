"""The bins' and the shelf's geometry, in one place: inner frames, interiors, rims, transfer heights."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # cell.config imports cell.scene.catalog: no import of it here at run time
    from cell.config import CellConfig
    from perception.heightmap import BinGrid


def footprint_extent_xy(footprint: tuple[float, float], yaw: float) -> np.ndarray:
    """World-axis extent of a (length, width) footprint turned by `yaw`."""
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    l, w = footprint
    return np.array([l * c + w * s, l * s + w * c])


@dataclass(frozen=True)
class BinFrame:
    """Packing bin: grid origin at the front-left-bottom inner corner, axes = world axes."""

    origin: np.ndarray  # (3,) world
    inner_size: np.ndarray  # (3,) m
    cell: float  # m
    grid: tuple[int, int, int]

    def to_world(self, cell_xyz: np.ndarray) -> np.ndarray:
        return self.origin + np.asarray(cell_xyz, dtype=float) * self.cell


def packing_bin_frame(config: CellConfig) -> BinFrame:
    """The planner's grid in the packing bin: its inner frame in cells of `bins.grid_cell`."""
    inner = np.array(config.bins.packing.inner_size)
    return BinFrame(origin=bin_origin(config, "packing"), inner_size=inner, cell=config.bins.grid_cell,
                    grid=config.bins.grid_size())


def bin_origin(config: CellConfig, name: str) -> np.ndarray:
    """World position of the front-left-bottom inner corner of bin `name` ("source" or "packing")."""
    b = getattr(config.bins, name)
    return np.array([*(np.array(b.center_xy) - np.array(b.inner_size[:2]) / 2), config.bins.table_height + b.floor_thickness])


def source_interior(config: CellConfig) -> tuple[np.ndarray, np.ndarray]:
    """The source bin's inner walls in plan view: (x, y) low and high."""
    b = config.bins.source
    lo = np.array(b.center_xy) - np.array(b.inner_size[:2]) / 2
    return lo, lo + np.array(b.inner_size[:2])


def bin_grid(config: CellConfig, name: str) -> BinGrid:
    """Bin `name` ("source" or "packing") as perception sees it: its inner frame, at the planner's grid pitch."""
    from perception.camera import Pose
    from perception.heightmap import BinGrid

    return BinGrid(Pose(np.eye(3), bin_origin(config, name)), tuple(getattr(config.bins, name).inner_size),
                   config.bins.grid_cell)


def over_bin(config: CellConfig, name: str, p: np.ndarray) -> bool:
    """Whether world point `p` lies inside bin `name`'s walls in plan view, above its table."""
    b = getattr(config.bins, name)
    return bool(np.all(np.abs(p[:2] - b.center_xy) < np.array(b.inner_size[:2]) / 2) and p[2] > config.bins.table_height)


def on_shelf(config: CellConfig, p: np.ndarray) -> bool:
    """Whether world point `p` lies on the staging shelf (none with `slots = 0`)."""
    st = config.staging
    return bool(st.slots and p[2] > st.height and abs(p[0] - st.center_xy[0]) < st.depth / 2 and
                abs(p[1] - st.center_xy[1]) < st.slots * st.slot_pitch / 2)


def rim_z(config: CellConfig, name: str) -> float:
    """World z of the rim of bin `name` ("source" or "packing"); of the staging shelf, its top."""
    if name == "staging":
        return config.staging.height
    b = getattr(config.bins, name)
    return config.bins.table_height + b.floor_thickness + b.inner_size[2]


def swing_top(config: CellConfig, region: str) -> float:
    """World z a box carried to `region` keeps clear of besides that region's own rim: none for
    a bin; for the shelf beside the bins, their rims (the arm swings a box over them on its way)."""
    return max(rim_z(config, "source"), rim_z(config, "packing")) if region == "staging" else 0.0


def transfer_height(config: CellConfig, region: str, top: float, hanging: float) -> float:
    """TCP height over bin `region` that keeps a box reaching `hanging` below the cup
    `motion.clearance` above its rim and above `top` (world z)."""
    return float(max(rim_z(config, region), top) + hanging + config.motion.clearance)


def station_height(config: CellConfig, hanging: float) -> float:
    """TCP height over the station camera that holds a box reaching `hanging` below the cup
    `motion.station_box_gap` from it."""
    return float(config.cameras.station.pos[2] + config.motion.station_box_gap + hanging)


def regions(config: CellConfig) -> dict[str, np.ndarray]:
    """Each region's centre in plan view: the bins, the station camera, the shelf where there is one."""
    regions = {
        "source": np.array(config.bins.source.center_xy),
        "packing": np.array(config.bins.packing.center_xy),
        "station": np.array(config.cameras.station.pos[:2]),
    }
    if config.staging.slots:
        regions["staging"] = np.array(config.staging.center_xy)
    return regions
