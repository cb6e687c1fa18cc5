"""Point cloud, steep-surface mask and normals against direct numpy definitions."""

import numpy as np

from perception.camera import DepthFrame, Intrinsics, Pose, depth_to_points
from perception.surface import surface_normals, surface_points, work_points
from perception.synthetic import Box, render_depth


def frame_with_boxes(seed: int = 0) -> DepthFrame:
    rng = np.random.default_rng(seed)
    intr = Intrinsics.from_fovy(45.0, 160, 120)
    pose = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.3, 0.2, 0.8]))
    boxes = [Box(np.array([*rng.uniform(0.1, 0.5, 2), h]), float(rng.uniform(-1, 1)), np.array([0.04, 0.03, h]))
             for h in rng.uniform(0.02, 0.08, 6)]
    depth = render_depth(intr, pose, boxes, floor_z=0.0)
    depth = depth + rng.normal(0, 0.001, depth.shape).astype(np.float32)
    depth[rng.random(depth.shape) < 0.03] = np.nan
    depth[rng.random(depth.shape) < 0.03] = 0.0
    return DepthFrame(depth, intr, pose)


def steep_by_definition(xyz: np.ndarray, slope: float) -> np.ndarray:
    """Per pixel: steep along an axis when steeper towards every seen neighbour on it
    (at least one seen), along x or along y."""
    h, w = xyz.shape[1:]
    out = np.zeros((h, w), dtype=bool)
    for i in range(h):
        for j in range(w):
            if not np.isfinite(xyz[2, i, j]):
                continue
            for nbrs in (((i, j - 1), (i, j + 1)), ((i - 1, j), (i + 1, j))):
                verdicts = []
                for a, b in nbrs:
                    if 0 <= a < h and 0 <= b < w and np.isfinite(xyz[2, a, b]):
                        e = xyz[:, a, b] - xyz[:, i, j]
                        verdicts.append(e[2] * e[2] > np.float32(slope) ** 2 * (e[0] * e[0] + e[1] * e[1]))
                if verdicts and all(verdicts):
                    out[i, j] = True
    return out


def test_work_points_are_the_camera_points_moved_to_the_work_frame():
    frame = frame_with_boxes()
    work = Pose(np.eye(3), np.array([0.05, -0.02, 0.01]))
    xyz = work_points(frame, work)
    ref = work.inverse().apply(depth_to_points(frame.depth, frame.intrinsics, frame.pose))
    missing = ~(np.isfinite(frame.depth) & (frame.depth > 0))
    assert np.array_equal(np.isnan(xyz[2]), missing)
    np.testing.assert_allclose(np.moveaxis(xyz, 0, -1)[~missing], ref[~missing], atol=1e-5)


def test_steep_mask_matches_its_definition():
    for seed in range(3):
        xyz, steep, _ = surface_points(frame_with_boxes(seed), Pose(), median_px=5, steep_slope=2.0)
        assert np.array_equal(steep, steep_by_definition(xyz, 2.0))
        assert 0 < steep.sum() < 0.5 * steep.size  # box sides are steep, tops and floor are not


def test_normals_are_unit_upward_cross_products():
    xyz, _, _ = surface_points(frame_with_boxes(), Pose(), median_px=5, steep_slope=2.0)
    k = 2
    n = surface_normals(xyz, k)
    du = xyz[:, k:-k, 2 * k:] - xyz[:, k:-k, : -2 * k]
    dv = xyz[:, 2 * k:, k:-k] - xyz[:, : -2 * k, k:-k]
    ref = np.cross(du, dv, axis=0)
    ref = ref / (np.linalg.norm(ref, axis=0) * np.where(ref[2] < 0, -1.0, 1.0))
    inner = n[:, k:-k, k:-k]
    assert np.array_equal(np.isnan(inner), np.isnan(ref))
    np.testing.assert_allclose(inner[np.isfinite(ref)], ref[np.isfinite(ref)], atol=1e-6)
    assert np.all(inner[2][np.isfinite(inner[2])] >= 0)
    assert np.isnan(n[:, :k]).all() and np.isnan(n[:, :, -k:]).all()
