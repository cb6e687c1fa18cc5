"""cell.cameras: rendered depth, intrinsics and pose agree with MuJoCo's geometry."""

import mujoco
import numpy as np
import pytest

from cell.cameras import CameraRenderer
from perception.camera import pixels_to_points, project
from policy.errors import InputError

XML = """
<mujoco>
  <statistic extent="2" center="0 0 0.5"/>
  <visual><global offwidth="320" offheight="240"/><map znear="0.01" zfar="20"/></visual>
  <worldbody>
    <geom type="plane" size="2 2 0.1" pos="0 0 0"/>
    <geom name="box" type="box" size="0.05 0.04 0.03" pos="0.12 -0.07 0.03"/>
    <site name="marker" pos="0 0 0.5" size="0.2"/>
    <camera name="down" pos="0 0 1" fovy="50"/>
    <camera name="tilted" pos="0.5 0.4 0.9" xyaxes="-0.6 0.8 0 -0.5 -0.375 0.78"/>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def sim():
    model = mujoco.MjModel.from_xml_string(XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model)
    yield model, data, renderer
    renderer.close()


@pytest.mark.parametrize("camera", ["down", "tilted"])
def test_box_top_centre_lands_on_its_pixel_at_its_depth(sim, camera):
    model, data, renderer = sim
    frame = renderer.render(data, camera, 320, 240)
    top = np.array([0.12, -0.07, 0.06])
    u, v, z = project(top[None], frame.intrinsics, frame.pose)[0]
    assert 0 <= u < 320 and 0 <= v < 240
    i, j = int(round(v)), int(round(u))
    # the pixel's own back-projected point lies on the box top, within the pixel's footprint
    seen = pixels_to_points(np.array([j]), np.array([i]), frame.depth[i, j : j + 1], frame.intrinsics, frame.pose)[0]
    assert seen[2] == pytest.approx(0.06, abs=2e-4)
    assert np.linalg.norm(seen[:2] - top[:2]) < 0.7 * z / frame.intrinsics.fx + 1e-4


def test_down_camera_depth_is_metric_and_convention_is_z_forward(sim):
    model, data, renderer = sim
    frame = renderer.render(data, "down", 320, 240, rgb=True)
    assert frame.rgb.shape == (240, 320, 3)
    np.testing.assert_allclose(frame.pose.R @ [0, 0, 1], [0, 0, -1], atol=1e-12)  # looks down
    # floor corner pixel: depth along the axis is the camera height, not the ray length
    assert frame.depth[0, 0] == pytest.approx(1.0, abs=1e-4)
    # the site (a 0.2 m sphere above the floor) is not seen by the sensor
    assert frame.depth[120, 160] == pytest.approx(1.0, abs=1e-4)


def test_nothing_hit_is_missing(sim):
    model, data, renderer = sim
    frame = renderer.render(data, "tilted", 320, 240)
    assert (frame.depth == 0).any()  # the sky above the horizon
    assert np.all(frame.depth[frame.depth > 0] < 5.0)


def test_bad_camera_requests_are_input_errors(sim):
    model, data, renderer = sim
    with pytest.raises(InputError, match="no camera"):
        renderer.render(data, "nope", 320, 240)
    with pytest.raises(InputError, match="offscreen"):
        renderer.render(data, "down", 640, 480)


SELF_XML = """
<mujoco>
  <statistic extent="2" center="0 0 0.5"/>
  <visual><global offwidth="160" offheight="120"/><map znear="0.01" zfar="20"/></visual>
  <worldbody>
    <geom type="plane" size="2 2 0.1"/>
    <body name="arm" pos="0 0 0.4">
      <geom name="link" type="box" size="0.15 0.02 0.02"/>
      <geom name="hidden_link" type="box" size="0.02 0.15 0.02" group="3"/>
    </body>
    <geom name="front" type="box" size="0.04 0.04 0.01" pos="-0.08 0 0.6"/>
    <geom name="behind" type="box" size="0.04 0.06 0.01" pos="0.08 0 0.2"/>
    <camera name="down" pos="0 0 1" fovy="60"/>
  </worldbody>
</mujoco>
"""


def test_the_self_filter_renders_the_robot_alone_whatever_stands_in_front_of_it():
    """The silhouette is where the robot's own model projects, rendered alone: a box between the
    camera and the arm does not hide the arm's silhouette (a self-filter knows nothing of it),
    and where the arm stands in front of a box the mask still covers it."""
    model = mujoco.MjModel.from_xml_string(SELF_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    arm = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("link", "hidden_link")])
    renderer = CameraRenderer(model)
    alone = mujoco.MjModel.from_xml_string(SELF_XML.replace('pos="-0.08 0 0.6"', 'pos="5 5 -5"')
                                           .replace('pos="0.08 0 0.2"', 'pos="5 5 -5"'))
    alone_renderer = CameraRenderer(alone)
    try:
        mask = renderer.silhouette(data, "down", 160, 120, arm)
        alone_data = mujoco.MjData(alone)
        mujoco.mj_forward(alone, alone_data)
        # the robot-only scene's depth: the arm's pixels are those nearer than the floor
        depth = alone_renderer.render(alone_data, "down", 160, 120).depth
        expected = depth < 0.99
        assert mask.sum() > 100
        np.testing.assert_array_equal(mask, expected)
        # the front box does cover part of the arm in the scene's own depth, and that part is masked
        seen = renderer.render(data, "down", 160, 120).depth
        front = np.abs(seen - 0.39) < 0.005
        assert (front & expected).sum() > 50 and mask[front & expected].all()
        # the box behind the arm: masked only where the arm stands in front of it
        behind = np.abs(seen - 0.79) < 0.005
        assert behind.sum() > 50 and not mask[behind].any()
        under = (np.abs(seen - 0.58) < 0.005) & expected  # the arm's top over the box behind
        assert under.sum() > 20 and mask[under].all()
        # the model's collision geoms (group 3) stay out of the picture, as in every frame
        frame = renderer.render(data, "down", 160, 120)
        u, v, _ = project(np.array([[0.0, 0.1, 0.42]]), frame.intrinsics, frame.pose)[0]
        assert not mask[int(round(v)), int(round(u))]
        padded = renderer.silhouette(data, "down", 160, 120, arm, pad_px=2)
        assert padded.sum() > mask.sum() and padded[mask].all()
    finally:
        renderer.close()
        alone_renderer.close()
