"""The look after the lift (`perception.carry`) on rendered source bins: a box that rose with
the picked one is seen, a box that stayed (or fell back) is not."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import perception_scenes as ps  # noqa: E402
from perception.carry import CarryConfig, came_along  # noqa: E402
from perception.picking import PickConfig, detect_top_faces  # noqa: E402
from tests.test_perception_picking import render, source_grid  # noqa: E402

LIFT = 0.15  # the picked box's rise between the two looks
UNDER = ps.SceneBox(np.array([0.15, 0.16, 0.04]), 0.0, np.array([0.09, 0.07, 0.04]))  # the picked box
STICK = ps.SceneBox(np.array([0.08, 0.16, 0.095]), 0.0, np.array([0.015, 0.15, 0.015]))  # lying across its end
BESIDE = ps.SceneBox(np.array([0.34, 0.2, 0.05]), 0.3, np.array([0.05, 0.04, 0.05]))  # a taller neighbour


def raised(box: ps.SceneBox, dz: float) -> ps.SceneBox:
    return ps.SceneBox(box.center + [0.0, 0.0, dz], box.yaw, box.half)


def picked_face(grid, boxes):
    """The look the pick was chosen on, and the face of the box under the stick in it."""
    frame, _ = render(grid, boxes)
    faces, _ = detect_top_faces(frame, grid, PickConfig())
    face = min(faces, key=lambda f: np.linalg.norm(f.center - (UNDER.center + [0.0, 0.0, UNDER.half[2]])))
    assert abs(face.center[2] - 2 * UNDER.half[2]) < 0.005
    return frame, face


def check(after_boxes, before_boxes=(UNDER, STICK, BESIDE), cup_z=2 * UNDER.half[2] + LIFT):
    grid = source_grid()
    before, face = picked_face(grid, list(before_boxes))
    after, _ = render(grid, after_boxes)
    return came_along(before, after, grid, face, cup_z, max_edge=0.16)


def test_a_box_lying_across_the_lifted_one_came_along():
    result = check([raised(UNDER, LIFT), raised(STICK, LIFT), BESIDE])
    assert not result.ok and "rose with it" in result.reason, result
    assert result.cells >= CarryConfig().min_cells


def test_a_box_that_stayed_behind_did_not():
    # the stick slid off the lifted box onto the floor beside where it lay: lower, not higher
    fallen = ps.SceneBox(np.array([0.03, 0.16, 0.015]), 0.0, STICK.half)
    result = check([raised(UNDER, LIFT), fallen, BESIDE])
    assert result.ok, result


def test_a_neighbour_dragged_up_came_along_and_a_still_one_did_not():
    assert check([raised(UNDER, LIFT), STICK, raised(BESIDE, 0.06)]).ok is False
    lone = check([raised(UNDER, LIFT), STICK, BESIDE])
    # the stick lay on the picked box: with the box gone from under it, it now floats in the
    # rendered scene at its old height, which reads as "did not rise"
    assert lone.ok, lone


def test_something_over_the_cup_came_along():
    # a box too small for the cup standing wholly on the picked one rides up over the cup
    rider = ps.SceneBox(np.array([0.19, 0.16, 2 * UNDER.half[2] + 0.035]), 0.0, np.array([0.015, 0.015, 0.035]))
    result = check([raised(UNDER, LIFT), raised(rider, LIFT), BESIDE], before_boxes=(UNDER, STICK, BESIDE, rider))
    assert not result.ok, result


@pytest.mark.parametrize("field, value", [("rise_m", 0.0), ("min_cells", 0), ("cell_m", -1.0), ("margin_m", 1.0)])
def test_bad_parameters_are_input_errors(field, value):
    from policy.errors import InputError

    with pytest.raises(InputError, match=f"perception.carry.{field}"):
        CarryConfig(**{field: value})
