"""Camera model: intrinsics, back-projection and projection agree (pure numpy)."""

import numpy as np

from perception.camera import Intrinsics, Pose, depth_to_points, pixels_to_points, project
from perception.noise import rotation_from_vector


def test_fovy_intrinsics_match_the_pinhole_formula():
    intr = Intrinsics.from_fovy(60.0, 640, 480)
    assert np.isclose(intr.fx, 240 / np.tan(np.deg2rad(30)))
    assert (intr.cx, intr.cy) == (319.5, 239.5)


def test_back_projection_then_projection_returns_the_pixels():
    intr = Intrinsics.from_fovy(45.0, 64, 48)
    pose = Pose(rotation_from_vector([0.3, -0.2, 2.0]), [0.1, 0.2, 1.5])
    depth = np.random.default_rng(0).uniform(0.3, 2.0, (48, 64))
    pts = depth_to_points(depth, intr, pose)
    uvz = project(pts.reshape(-1, 3), intr, pose).reshape(48, 64, 3)
    v, u = np.mgrid[0:48, 0:64]
    np.testing.assert_allclose(uvz[..., 0], u, atol=1e-9)
    np.testing.assert_allclose(uvz[..., 1], v, atol=1e-9)
    np.testing.assert_allclose(uvz[..., 2], depth, atol=1e-12)


def test_depth_is_along_the_optical_axis_not_the_ray():
    intr = Intrinsics.from_fovy(90.0, 3, 3)  # f = 1.5 px, corner rays at 45 degrees in x
    p = depth_to_points(np.ones((3, 3)), intr)
    np.testing.assert_allclose(p[:, :, 2], 1.0)
    np.testing.assert_allclose(p[1, 0], [-1 / 1.5, 0.0, 1.0])
    np.testing.assert_allclose(pixels_to_points(np.array([0.0]), np.array([1.0]), np.array([1.0]), intr)[0], p[1, 0])


def test_missing_depth_gives_nan_points():
    intr = Intrinsics.from_fovy(45.0, 4, 3)
    depth = np.ones((3, 4))
    depth[0, 0], depth[1, 1] = 0.0, np.nan
    pts = depth_to_points(depth, intr)
    assert np.isnan(pts[0, 0]).all() and np.isnan(pts[1, 1]).all() and np.isfinite(pts[2, 2]).all()


def test_pose_inverse_and_compose():
    a = Pose(rotation_from_vector([0.1, 0.2, 0.3]), [1.0, 2.0, 3.0])
    b = Pose(rotation_from_vector([-0.4, 0.0, 0.5]), [0.0, -1.0, 0.5])
    p = np.array([[0.3, -0.2, 0.9]])
    np.testing.assert_allclose(a.compose(b).apply(p), a.apply(b.apply(p)))
    np.testing.assert_allclose(a.inverse().apply(a.apply(p)), p, atol=1e-12)
