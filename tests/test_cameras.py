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
