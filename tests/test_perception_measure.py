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


def test_cup_heights_kernel_matches_the_numpy_expressions():
    """The one-pass kernel gives bit for bit what the five numpy expressions it replaced
    give, on depth with NaN, zeros, negatives and noise (float32 and float64 input)."""
    from perception.camera import Intrinsics, pixel_rays, valid_depth
    from perception.measure import _cup_heights

    rng = np.random.default_rng(5)
    u, v = pixel_rays(Intrinsics.from_fovy(50.0, 64, 48))
    a, b = np.array([0.03, -0.02, -0.999]), 0.35
    for dtype in (np.float32, np.float64):
        depth = rng.uniform(0.2, 0.5, (48, 64)).astype(dtype)
        depth[rng.random(depth.shape) < 0.1] = np.nan
        depth[rng.random(depth.shape) < 0.1] = 0.0
        depth[rng.random(depth.shape) < 0.05] = -1.0
        d_ref = np.where(valid_depth(depth), depth, 0.0).astype(np.float32)
        z_ref = d_ref * (a[0] * u[None, :] + a[1] * v[:, None] + a[2]).astype(np.float32) + np.float32(b)
        box_ref = (d_ref > 0) & (z_ref > 0.003) & (z_ref < 0.1)
        d, z, box = _cup_heights(depth, u, v, a[0], a[1], a[2], np.float32(b), np.float32(0.003), np.float32(0.1))
        assert np.array_equal(d, d_ref) and np.array_equal(z, z_ref) and np.array_equal(box, box_ref)
        assert 0 < box.sum() < box.size


def test_largest_component_in_the_crop_is_the_full_frame_one():
    import cv2

    from perception.measure import _largest_component

    rng = np.random.default_rng(2)
    for _ in range(20):
        mask = np.zeros((60, 80), dtype=bool)
        for _ in range(4):
            r, c = rng.integers(0, 55), rng.integers(0, 75)
            mask[r : r + rng.integers(1, 15), c : c + rng.integers(1, 20)] = True
        _, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        x0, y0, w, h = (int(stats[k, i]) for i in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                                   cv2.CC_STAT_HEIGHT))
        comp, box = _largest_component(mask)
        assert box == (x0, y0, w, h)
        assert np.array_equal(comp, labels[y0 : y0 + h, x0 : x0 + w] == k)
    assert _largest_component(np.zeros((5, 5), dtype=bool)) is None


def test_plane_fit_recovers_a_known_plane():
    from perception.fitting import plane_fit

    rng = np.random.default_rng(0)
    x, y = rng.uniform(-0.08, 0.08, (2, 5000))
    z = 0.02 * x - 0.01 * y + 0.3 + rng.normal(0, 1e-4, 5000)
    a, b, c = plane_fit(x, y, z)
    ref = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), z, rcond=None)[0]
    np.testing.assert_allclose([a, b, c], ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose([a, b, c], [0.02, -0.01, 0.3], atol=2e-4)
