"""Perception's settings as a section of the cell config (`[perception.*]` in TOML).

Perception keeps its own parameter dataclasses next to the code that uses them (it
runs without the cell); this section only nests them so `--config FILE.toml` sets
them like any other cell parameter, e.g. `[perception.picking] min_face_px = 200`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from perception.carry import CarryConfig
from perception.heightmap import HeightmapConfig
from perception.measure import MeasureConfig
from perception.picking import PickConfig
from perception.tool_path import ToolPathConfig


@dataclass(frozen=True)
class PerceptionConfig:
    heightmap: HeightmapConfig = field(default_factory=HeightmapConfig)  # packing-bin heightmap
    picking: PickConfig = field(default_factory=PickConfig)  # pick detection in the source bin
    measure: MeasureConfig = field(default_factory=MeasureConfig)  # in-hand box at the station
    carry: CarryConfig = field(default_factory=CarryConfig)  # the look after the lift: did anything come along
    tool_path: ToolPathConfig = field(default_factory=ToolPathConfig)  # the tool's tube clear of the pile seen, on a tilted approach
