"""The tool's tube on a tilted approach against a rendered source bin: it meets a tall box it
leans over, not the face it is lowered onto, and not open space (issue #21: on seed 27 of
the 2026-12-23 run the tube swept a box off a tower and over the wall)."""

import numpy as np
import pytest

from benchmarks import perception_scenes as ps
from perception.tool_path import SeenSurface, ToolPathConfig, Tube, tube_meets
from policy.errors import InputError
from tests.test_perception_picking import render, source_grid

TUBE = Tube(radius=0.018, near=0.05, far=0.27)  # assets/suction_tool.xml
CUP = np.array([0.25, 0.17, 0.08])  # on the low box's top face, 9 cm from the tall box (bin frame)


def _scene():
    grid = source_grid()
    low = ps.SceneBox(np.array([0.24, 0.17, 0.04]), 0.0, np.array([0.06, 0.06, 0.04]))  # top 8 cm, x 18-30 cm
    tall = ps.SceneBox(np.array([0.38, 0.17, 0.15]), 0.0, np.array([0.04, 0.06, 0.15]))  # top 30 cm, x 34-42 cm
    frame, _ = render(grid, [low, tall])
    return grid, SeenSurface(frame, grid, ToolPathConfig().cell_m)


def _meets(grid, surface, tilt_deg: float, towards_x: float) -> int:
    t = np.radians(tilt_deg)
    axis = np.array([towards_x * np.sin(t), 0.0, np.cos(t)])
    return tube_meets(surface, grid.pose.apply(CUP), grid.pose.R @ axis, TUBE)


def test_a_tube_leaning_over_a_tall_neighbour_meets_it_and_one_leaning_away_does_not():
    grid, surface = _scene()
    cfg = ToolPathConfig()
    assert _meets(grid, surface, 35.0, +1.0) >= cfg.min_points  # 14-16 cm sideways: into the tall box
    assert _meets(grid, surface, 35.0, -1.0) == 0  # over open floor
    assert _meets(grid, surface, 0.0, +1.0) == 0  # straight up: 9 cm from the tall box, 2.8 cm of tube and margin


def test_the_face_under_the_cup_is_not_in_the_tube():
    # the tube starts 5 cm from the cup: leaning up to 35 deg over the face it is lowered
    # onto, its lowest point stays 2.5 cm above it (margin included)
    grid, surface = _scene()
    for tilt in (0.0, 20.0, 35.0):
        assert _meets(grid, surface, tilt, -1.0) == 0


@pytest.mark.parametrize("field,value", [("margin_m", -0.01), ("min_points", 0), ("cell_m", 0.0), ("step_m", 1.0)])
def test_bad_tool_path_values_are_input_errors(field, value):
    with pytest.raises(InputError, match="perception.tool_path"):
        ToolPathConfig(**{field: value})
