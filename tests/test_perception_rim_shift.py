"""Sideways bin registration from the rim's top band, on hand-made point sets."""

import numpy as np
import pytest

from perception.rim_shift import RimShiftConfig, rim_shift

L, W, H, T = 0.6, 0.45, 0.3, 0.008  # inner size and wall thickness of the default source bin


def scene(shift, noise_m=0.0, dropout=0.0, seed=0):
    """(3, N, 1) points: the bin's rim top (z = H, the wall band), a floor and a box top at
    rim height against the wall at x = 0 (which must not pull the estimate), all moved by
    `shift` sideways; a fraction `dropout` of them missing."""
    rng = np.random.default_rng(seed)
    u = np.arange(-T - 0.02, L + T + 0.02, 0.0015)
    v = np.arange(-T - 0.02, W + T + 0.02, 0.0015)
    x, y = (a.ravel() for a in np.meshgrid(u, v, indexing="ij"))
    on_rim = ((x > -T) & (x < L + T) & (y > -T) & (y < W + T)) & ~((x > 0) & (x < L) & (y > 0) & (y < W))
    box = (x > 0) & (x < 0.1) & (y > 0.1) & (y < 0.2)
    z = np.where(on_rim | box, H, np.where((x > 0) & (x < L) & (y > 0) & (y < W), 0.0, -0.6))
    z = z + noise_m * rng.standard_normal(z.shape)
    z[rng.random(z.shape) < dropout] = np.nan
    xyz = np.stack([x + shift[0], y + shift[1], z]).astype(np.float32)[:, :, None]
    return xyz, np.zeros(xyz.shape[1:], dtype=bool)


@pytest.mark.parametrize("shift", [(0.0, 0.0), (0.004, -0.007), (-0.012, 0.009)])
def test_the_rim_gives_the_frames_sideways_error(shift):
    xyz, steep = scene(shift, noise_m=0.001, dropout=0.3)
    np.testing.assert_allclose(rim_shift(xyz, steep, (L, W, H), RimShiftConfig(wall_thickness_m=T)), shift, atol=0.0008)


def test_no_rim_in_view_means_no_correction():
    xyz, steep = scene((0.005, 0.005))
    xyz[2] = 0.0  # nothing at rim height
    assert np.array_equal(rim_shift(xyz, steep, (L, W, H)), [0.0, 0.0])


def test_a_box_top_at_rim_height_near_an_unseen_wall_is_not_the_wall():
    # the walls at x = 0 and x = L out of view, no box against the wall at x = 0; a box top
    # at rim height ends 12 mm inside the wall at x = L, within the search window of that
    # wall's centre line (its points there centre 20 mm off it)
    xyz, steep = scene((0.0, 0.0))
    x, y, z = xyz
    z[(x < 0.0) | (x > L)] = np.nan
    z[(x > 0) & (x < 0.1) & (y > 0.1) & (y < 0.2)] = 0.0
    z[(x > L - 0.1) & (x < L - 0.012) & (y > 0.05) & (y < W - 0.05)] = H
    assert rim_shift(xyz, steep, (L, W, H), RimShiftConfig(wall_thickness_m=T))[0] == 0.0


@pytest.mark.parametrize("shift", [(0.0, 0.0), (0.004, -0.007)])
def test_box_tops_at_rim_height_along_most_of_the_walls_do_not_pull_the_registration(shift):
    # late in an episode: boxes 4 mm under the rim stand against three walls along most of
    # their length (their tops within the rim band's height, 21 mm deep into the search window)
    xyz, steep = scene((0.0, 0.0), noise_m=0.001, dropout=0.3)
    x, y, z = xyz
    against = (((x > 0) & (x < 0.3)) | ((x > L - 0.3) & (x < L))) & (y > 0.02) & (y < W - 0.02)
    against |= (y > 0) & (y < 0.03) & (x > 0.05) & (x < L - 0.05)
    z[against & np.isfinite(z)] = H - 0.004
    xyz = np.stack([x + shift[0], y + shift[1], z])
    # within one point spacing (1.5 mm): a wide piece gives its outer edge, one sample
    np.testing.assert_allclose(rim_shift(xyz, steep, (L, W, H), RimShiftConfig(wall_thickness_m=T)), shift, atol=0.0015)
