"""Averaged exposures (perception.temporal) against the true depth of an analytic scene."""

import numpy as np

from perception.camera import DepthFrame, Intrinsics, Pose
from perception.noise import SensorNoise, noise_profile
from perception.synthetic import render_depth
from perception.temporal import exposures_needed, temporal_mean

INTR = Intrinsics.from_fovy(42.0, 320, 240)
DOWN = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.7]))  # 1.7 m above a floor, looking down


def floor_frame() -> DepthFrame:
    return DepthFrame(render_depth(INTR, DOWN, []), INTR, DOWN, name="cam")


def depth_error(frame: DepthFrame, truth: np.ndarray) -> np.ndarray:
    ok = frame.depth > 0
    return (frame.depth - truth)[ok]


def test_mean_of_n_exposures_cuts_the_noise_by_root_n():
    truth = floor_frame()
    noise = SensorNoise(noise_profile("high"), np.random.default_rng(0))
    one = noise.frame(truth)
    eight = temporal_mean([one] + [noise.frame(truth) for _ in range(7)])
    e1, e8 = depth_error(one, truth.depth).std(), depth_error(eight, truth.depth).std()
    assert 0.3 < e8 / e1 < 0.42  # 1 / sqrt(8) = 0.354
    assert eight.pose is one.pose and eight.depth.dtype == one.depth.dtype


def test_a_pixel_missing_in_half_the_exposures_is_missing():
    f = floor_frame()
    a, b = f.depth.copy(), f.depth.copy()
    a[0, 0] = 0.0  # one of two missing: missing
    a[1, 1], b[1, 1] = 1.0, 3.0
    mean = temporal_mean([DepthFrame(a, INTR, DOWN), DepthFrame(b, INTR, DOWN), DepthFrame(b.copy(), INTR, DOWN)])
    assert mean.depth[0, 0] > 0  # missing in one of three: kept, the mean of the other two
    mean2 = temporal_mean([DepthFrame(a, INTR, DOWN), DepthFrame(b, INTR, DOWN)])
    assert mean2.depth[0, 0] == 0 and np.isclose(mean2.depth[1, 1], 2.0)


def test_exposures_follow_the_frame_noise():
    truth = floor_frame()
    assert exposures_needed(truth, 0.003, 8) == 1  # noise-free
    nominal = SensorNoise(noise_profile("nominal"), np.random.default_rng(1)).frame(truth)
    high = SensorNoise(noise_profile("high"), np.random.default_rng(1)).frame(truth)
    # sigma = k z^2 at 1.7 m: about 4.2 mm (nominal) and 13.5 mm (high) against a 3 mm target
    assert exposures_needed(nominal, 0.003, 8) == 2
    assert exposures_needed(high, 0.003, 8) == 8 and exposures_needed(high, 0.003, 5) == 5
    assert exposures_needed(DepthFrame(np.zeros_like(truth.depth), INTR, DOWN), 0.003, 8) == 1
