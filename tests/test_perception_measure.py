"""Box measurement at the up-looking station camera against the box MuJoCo holds."""

import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks import perception_scenes as ps  # noqa: E402
from cell.cameras import CameraRenderer  # noqa: E402
from perception.camera import DepthFrame  # noqa: E402
from perception.measure import measure_box, wrap_half_turn  # noqa: E402


def render_station(scene):
    model = mujoco.MjModel.from_xml_string(scene.xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = CameraRenderer(model)
    frame = renderer.render(data, scene.camera, ps.WIDTH, ps.HEIGHT)
    renderer.close()
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "box0")
    # truth from the simulator: the box geom's pose in the cup frame
    inv = scene.tcp.inverse()
    center = inv.apply(data.geom_xpos[g])
    R = inv.R @ data.geom_xmat[g].reshape(3, 3)
    return frame, center, R, model.geom_size[g].copy()


def random_cases(n, seed=11):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        l, w = np.sort(rng.uniform(0.05, 0.16, 2))[::-1]
        if l - w < 0.01:
            l += 0.01  # a clear long side, so the yaw is defined
        half = np.array([l, w, rng.uniform(0.05, 0.16)]) / 2
        yield half, rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(-0.015, 0.015, 2), rng.uniform(-np.pi, np.pi)


@pytest.mark.parametrize("case", list(random_cases(12)), ids=lambda c: f"l{c[0][0] * 200:.0f}")
def test_measured_box_matches_the_simulator(case):
    half, yaw, offset, tcp_yaw = case
    frame, center, R, size = render_station(ps.station_scene(half, yaw, offset, tcp_yaw=tcp_yaw))
    m = measure_box(frame, ps.station_scene(half, yaw, offset, tcp_yaw=tcp_yaw).tcp)
    assert m.ok, m.reason
    assert abs(m.length - 2 * size[0]) < 1.5e-3
    assert abs(m.width - 2 * size[1]) < 1.5e-3
    assert abs(m.height - 2 * size[2]) < 1.5e-3
    np.testing.assert_allclose(m.offset, center[:2], atol=1e-3)
    true_yaw = np.arctan2(R[1, 0], R[0, 0])  # the box's x (long) axis in the cup frame
    assert abs(np.degrees(wrap_half_turn(m.yaw - true_yaw))) < 0.5
    np.testing.assert_allclose(m.center_in_tcp(), center, atol=1.5e-3)


def test_a_box_beyond_the_image_is_reported_not_measured():
    scene = ps.station_scene(np.array([0.08, 0.06, 0.05]), 0.2, (0.0, 0.0), cam_pos=(0.0, 0.0, 0.45))
    frame, *_ = render_station(scene)
    m = measure_box(frame, scene.tcp)
    assert not m.ok and "border" in m.reason


def test_no_box_or_no_depth_is_a_result_not_an_exception():
    scene = ps.station_scene(np.array([0.05, 0.04, 0.05]), 0.0)
    frame, *_ = render_station(scene)
    far_cup = ps.station_scene(np.array([0.05, 0.04, 0.05]), 0.0, tcp_pos=(0.0, 0.0, 0.2)).tcp  # cup below the box
    for f, tcp in [(frame, far_cup),
                   (DepthFrame(np.full_like(frame.depth, np.nan), frame.intrinsics, frame.pose), scene.tcp),
                   (DepthFrame(np.zeros((0, 0)), frame.intrinsics, frame.pose), scene.tcp)]:
        m = measure_box(f, tcp)
        assert not m.ok and m.reason and m.length == 0.0
