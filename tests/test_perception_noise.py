"""Noise models: statistics match their parameters, and the same seed gives the same frame."""

import numpy as np
import pytest

from perception.camera import DepthFrame, Intrinsics, Pose
from perception.noise import (
    HIGH,
    NOMINAL,
    NoiseConfig,
    SensorNoise,
    noise_profile,
    noisy_depth,
    sample_calibration_error,
)
from perception.surface import stereo_noise_coefficient
from policy.errors import InputError

INTR = Intrinsics.from_fovy(40.0, 320, 240)


def step_image(near=0.7, far=0.9):
    """A near block in the left half of a far plane."""
    d = np.full((240, 320), far, np.float32)
    d[60:180, 40:160] = near
    return d


def test_depth_noise_grows_with_the_square_of_distance():
    cfg = NoiseConfig(depth_sigma_z2_per_m=2e-3)
    rng = np.random.default_rng(0)
    for z in (0.5, 1.0, 2.0):
        d = noisy_depth(np.full((240, 320), z, np.float32), INTR.fx, cfg, rng)
        assert np.std(d - z) == pytest.approx(2e-3 * z * z, rel=0.03)
        assert abs(np.mean(d - z)) < 1e-4


def test_the_stereo_noise_coefficient_is_read_off_the_frame():
    """Perception's own estimate of k in sigma_z = k z^2, from a frame with steps and dropouts."""
    depth = np.tile(np.linspace(0.7, 1.1, 320, dtype=np.float32), (240, 1))
    depth[60:180, 40:160] = 0.6  # a near block: its edges are outliers to the estimate
    assert stereo_noise_coefficient(depth) < 1e-4
    cfg = NoiseConfig(depth_sigma_z2_per_m=4.5e-3, depth_quantum_m=0.001, missing_rate=0.05)
    noisy = noisy_depth(depth, INTR.fx, cfg, np.random.default_rng(0))
    assert stereo_noise_coefficient(noisy) == pytest.approx(4.5e-3, rel=0.1)
    assert stereo_noise_coefficient(np.zeros((240, 320), np.float32)) == 0.0


def test_quantization_and_random_dropouts():
    cfg = NoiseConfig(depth_quantum_m=0.001, missing_rate=0.05)
    d = noisy_depth(np.full((240, 320), 0.8234, np.float32), INTR.fx, cfg, np.random.default_rng(1))
    assert (d == 0).mean() == pytest.approx(0.05, abs=0.005)
    assert np.allclose(d[d > 0], 0.823, atol=1e-6)


def test_stereo_occlusion_band_sits_beside_the_near_block():
    cfg = NoiseConfig(stereo_baseline_m=0.05)
    d = noisy_depth(step_image(), INTR.fx, cfg, np.random.default_rng(2))
    band = INTR.fx * 0.05 * (1 / 0.7 - 1 / 0.9)  # disparity difference in pixels
    lost_cols = np.nonzero(d[120] == 0)[0]
    assert lost_cols.max() == 39  # left of the block's left edge (second imager at +x)
    assert len(lost_cols) == pytest.approx(band, abs=1.5)
    assert (d[:60] > 0).all()  # no loss where there is no step


def test_edge_pixels_go_missing_only_near_steps():
    cfg = NoiseConfig(edge_missing_prob=1.0, edge_jump_m=0.05, edge_width_px=1)
    d = noisy_depth(step_image(), INTR.fx, cfg, np.random.default_rng(3))
    lost = d == 0
    assert lost[120, 39:41].all() and lost[120, 159:161].all()
    assert not lost[120, 42:158].any() and not lost[10].any()


def test_same_seed_same_frame_and_calibration():
    frame = DepthFrame(step_image(), INTR, Pose(), name="overhead")
    a = SensorNoise(NOMINAL, 5).frame(frame)
    b = SensorNoise(NOMINAL, 5).frame(frame)
    c = SensorNoise(NOMINAL, 6).frame(frame)
    np.testing.assert_array_equal(a.depth, b.depth)
    np.testing.assert_array_equal(a.pose.t, b.pose.t)
    assert not np.array_equal(a.depth, c.depth)


def test_calibration_error_is_fixed_per_camera_and_has_the_set_spread():
    noise = SensorNoise(HIGH, 0)
    frame = DepthFrame(step_image(), INTR, Pose(), name="station")
    assert np.array_equal(noise.frame(frame).pose.t, noise.frame(frame).pose.t)
    rng = np.random.default_rng(0)
    errs = [sample_calibration_error(HIGH, rng) for _ in range(2000)]
    t = np.array([e.t for e in errs])
    angles = np.array([np.degrees(np.arccos(np.clip((np.trace(e.R) - 1) / 2, -1, 1))) for e in errs])
    assert np.std(t) == pytest.approx(HIGH.extrinsic_trans_sigma_m, rel=0.05)
    # the rotation angle of a 3-D normal rotation vector has rms sigma * sqrt(3)
    assert np.sqrt(np.mean(angles**2)) == pytest.approx(HIGH.extrinsic_rot_sigma_deg * np.sqrt(3), rel=0.05)


def test_pick_error_spread():
    noise = SensorNoise(NOMINAL, 3)
    picks = [noise.pick() for _ in range(3000)]
    assert np.std([p.dx for p in picks]) == pytest.approx(NOMINAL.pick_xy_sigma_m, rel=0.05)
    assert np.degrees(np.std([p.dyaw for p in picks])) == pytest.approx(NOMINAL.pick_yaw_sigma_deg, rel=0.05)


def test_profile_none_changes_nothing():
    frame = DepthFrame(step_image(), INTR, Pose(), name="overhead")
    out = SensorNoise(noise_profile("none"), 0).frame(frame)
    np.testing.assert_array_equal(out.depth, frame.depth)
    np.testing.assert_allclose(out.pose.R, np.eye(3))
    np.testing.assert_allclose(out.pose.t, 0.0)


def test_profiles_and_overrides_are_validated():
    assert noise_profile("nominal", missing_rate=0.2).missing_rate == 0.2
    assert noise_profile("high") == HIGH
    with pytest.raises(InputError, match="unknown noise profile"):
        noise_profile("extreme")
    with pytest.raises(InputError, match="unknown noise parameter"):
        noise_profile("nominal", sigma=1.0)
    with pytest.raises(InputError, match=">= 0"):
        NoiseConfig(depth_quantum_m=-1.0)


def test_exposures_of_one_render_are_noised_as_renders_of_their_own_would_be():
    """The loss a render causes whatever the draw (stereo shadow, edge band) is found once for
    its exposures: the frames are those of a fresh render each time, and a new render is not
    given the last one's loss."""
    near, far = (DepthFrame(step_image(n, 0.9), INTR, Pose(np.eye(3), np.zeros(3)), name="c") for n in (0.7, 0.5))
    shared, fresh = SensorNoise(NOMINAL, 4), SensorNoise(NOMINAL, 4)
    for scene in (near, near, near, far, far):
        again = DepthFrame(scene.depth.copy(), scene.intrinsics, scene.pose, name=scene.name)
        assert np.array_equal(shared.frame(scene).depth, fresh.frame(again).depth)
