"""The rim fit on hand-made rim points: plane, noise and the degenerate cases."""

import numpy as np

from perception.rim import RimConfig, fit_rim

L, W, H = 0.56, 0.365, 0.21


def _rim_points(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points on the rims of the front and back walls (just outside y = 0 and y = W), heights `z`."""
    n = z.size
    x = np.linspace(0.0, L, n)
    y = np.where(np.arange(n) % 2 == 0, -0.004, W + 0.004)
    xyz = np.stack([x, y, z]).astype(np.float32)[:, None, :]
    return xyz, np.zeros((1, n), dtype=bool)


def test_quantized_rim_heights_still_fit_the_plane():
    """A 1 mm depth unit: 60% of the rim reads H, 40% H + 1 mm. The robust sigma of the
    residuals is 0; the fit must keep the points (not reject all of them) and put the plane
    between the two levels."""
    z = np.where(np.arange(1000) % 5 < 3, H, H + 0.001)
    xyz, steep = _rim_points(z)
    fit = fit_rim(xyz, steep, xyz[2], (L, W, H))
    assert fit.ok and fit.points == 1000
    assert abs(fit.offset_m - 0.0004) < 1e-5


def test_too_few_rim_points_leave_the_frame_alone():
    z = np.full(RimConfig().min_points - 1, H)
    xyz, steep = _rim_points(z)
    assert not fit_rim(xyz, steep, xyz[2], (L, W, H)).ok
