"""Depth image -> organised point cloud in a work frame, with a steep-surface mask.

Shared by the heightmap and pick detection. Numba kernels: one pass over a 640 x 480
image costs about a millisecond on one core, a numpy version several times that.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from perception.camera import DepthFrame, Pose, pixel_rays
from perception.fitting import robust_sigma


@njit(cache=True, nogil=True, inline="always")
def _pair_steep(xa, ya, za, xb, yb, zb, s2):  # pragma: no cover - compiled
    """-1: either point missing; 1: the step between them is steeper than the slope; 0: not.
    Symmetric (a-b is exactly -(b-a)), so each neighbour pair is judged once."""
    ex = xb - xa
    ey = yb - ya
    dz = zb - za
    steeper = np.int8(1) if dz * dz > s2 * (ex * ex + ey * ey) else np.int8(0)
    return np.int8(-1) if np.isnan(za) or np.isnan(zb) else steeper


@njit(cache=True, nogil=True, inline="always")
def _axis_steep(r1, r2):  # pragma: no cover - compiled
    """Steep along one axis: steeper towards every neighbour seen there (a missing
    neighbour, -1, leaves the other one to decide)."""
    return (r1 == 1 and r2 != 0) or (r2 == 1 and r1 != 0)


@njit(cache=True, nogil=True)
def _points_kernel(depth, u, v, R, t):  # pragma: no cover - compiled
    """(3, H, W) points; missing depth (0, negative, NaN) gives NaN. Branch-free, so it
    vectorizes (5x faster than with a branch per pixel)."""
    h, w = depth.shape
    xyz = np.empty((3, h, w), dtype=np.float32)
    nan = np.float32(np.nan)
    for i in range(h):
        for j in range(w):
            z = depth[i, j]
            z = z if z > 0.0 else nan  # False for NaN too
            cx = u[j] * z
            cy = v[i] * z
            xyz[0, i, j] = R[0, 0] * cx + R[0, 1] * cy + R[0, 2] * z + t[0]
            xyz[1, i, j] = R[1, 0] * cx + R[1, 1] * cy + R[1, 2] * z + t[1]
            xyz[2, i, j] = R[2, 0] * cx + R[2, 1] * cy + R[2, 2] * z + t[2]
    return xyz


@njit(cache=True, nogil=True)
def _with_sentinel(z, missing):  # pragma: no cover - compiled
    out = np.empty_like(z)
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            out[i, j] = z[i, j] if np.isfinite(z[i, j]) else missing
    return out


@njit(cache=True, nogil=True)
def _accept_filtered(z, zf, max_change):  # pragma: no cover - compiled
    """In place: take the filtered height where it moved less than `max_change`."""
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            if abs(zf[i, j] - z[i, j]) <= max_change:  # False where z is NaN
                z[i, j] = zf[i, j]


@njit(cache=True, nogil=True)
def _steep_kernel(xyz, slope):  # pragma: no cover - compiled
    """Points steeper than `slope` towards both neighbours along x or along y. Pairs are
    judged once each, in branch-free passes (3.7x faster than per pixel)."""
    h, w = xyz.shape[1:]
    s2 = slope * slope
    X, Y, Z = xyz[0], xyz[1], xyz[2]
    right = np.full((h, w + 1), -1, dtype=np.int8)  # right[i, j + 1]: pair (i, j)-(i, j + 1)
    down = np.full((h + 1, w), -1, dtype=np.int8)  # down[i + 1, j]: pair (i, j)-(i + 1, j)
    for i in range(h):
        for j in range(w - 1):
            right[i, j + 1] = _pair_steep(X[i, j], Y[i, j], Z[i, j], X[i, j + 1], Y[i, j + 1], Z[i, j + 1], s2)
    for i in range(h - 1):
        for j in range(w):
            down[i + 1, j] = _pair_steep(X[i, j], Y[i, j], Z[i, j], X[i + 1, j], Y[i + 1, j], Z[i + 1, j], s2)
    steep = np.empty((h, w), dtype=np.bool_)
    for i in range(h):
        for j in range(w):
            steep[i, j] = np.isfinite(Z[i, j]) and (
                _axis_steep(right[i, j], right[i, j + 1]) or _axis_steep(down[i, j], down[i + 1, j])
            )
    return steep


_MISSING = np.float32(1e3)  # stands in for missing heights inside the median filter


def surface_normals(xyz: np.ndarray, k: int) -> np.ndarray:
    """(3, H, W) unit surface normals pointing up, from point differences `k` pixels either
    side (wide enough to average out depth noise); NaN near missing points."""
    h, w = xyz.shape[1:]
    n = np.full((3, h, w), np.nan, dtype=np.float32)
    du = xyz[:, k:-k, 2 * k:] - xyz[:, k:-k, : -2 * k]
    dv = xyz[:, 2 * k:, k:-k] - xyz[:, : -2 * k, k:-k]
    # the cross product and its norm written out on the planes: what np.cross and
    # np.linalg.norm compute, without their transposed copies
    inner = n[:, k:-k, k:-k]
    np.subtract(du[1] * dv[2], du[2] * dv[1], out=inner[0])
    np.subtract(du[2] * dv[0], du[0] * dv[2], out=inner[1])
    np.subtract(du[0] * dv[1], du[1] * dv[0], out=inner[2])
    with np.errstate(invalid="ignore", divide="ignore"):
        norm = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
        np.negative(norm, out=norm, where=n[2] < 0)  # pointing up
        n /= norm  # in float32: the same bits as dividing in float64 and rounding (53 >= 2 * 24 + 2 bits)
    return n


def work_points(frame: DepthFrame, work: Pose) -> np.ndarray:
    """(3, H, W) float32 points (x, y, z planes) of the depth image in the `work` frame, NaN where missing."""
    depth = np.ascontiguousarray(frame.depth, dtype=np.float32)
    to_work = work.inverse().compose(frame.pose)
    u, v = (a.astype(np.float32) for a in pixel_rays(frame.intrinsics))
    return _points_kernel(depth, u, v, to_work.R.astype(np.float32), to_work.t.astype(np.float32))


def surface_points(
    frame: DepthFrame, work: Pose, median_px: int, steep_slope: float, median_max_change: float = 0.01,
    median_passes: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(3, H, W) float32 points (x, y, z planes) in the `work` frame (NaN where missing), the (H, W)
    mask of points on surfaces steeper than `steep_slope` (sides of boxes, walls),
    judged on the filtered heights so that depth noise does not look like slope, and
    the (H, W) unfiltered heights (the depth noise, for the rim fit).

    With `median_px` (3 or 5) the heights (work-frame z) are median-filtered, not the
    depths: a filtered depth would move a point along its ray onto another surface
    (phantom points in mid-air at edges), a filtered height keeps each point's x, y.
    Where the filter would change a height by more than `median_max_change` the pixel
    sits on a step (an edge, a corner) and keeps its own height: the filter removes
    noise, it does not move edges. `median_passes` > 1 filters the result again (a very
    noisy sensor)."""
    xyz = work_points(frame, work)
    raw_z = xyz[2].copy()
    for _ in range(median_passes if median_px else 0):
        zf = cv2.medianBlur(_with_sentinel(xyz[2], _MISSING), median_px)
        _accept_filtered(xyz[2], zf, np.float32(median_max_change))
    return xyz, _steep_kernel(xyz, np.float32(steep_slope)), raw_z


def stereo_noise_coefficient(depth: np.ndarray, row_step: int = 4) -> float:
    """k of the stereo depth-noise model sigma_z = k z^2, measured on the frame itself: the
    robust spread of the second differences of horizontally neighbouring raw depths (a
    sloped surface's steady change cancels; depth steps are few and the MAD ignores
    them), each over its z^2. 0 for a noise-free frame; every `row_step`-th row is enough."""
    d = np.asarray(depth, dtype=np.float32)[::row_step]
    with np.errstate(invalid="ignore"):
        a, b, c = d[:, :-2], d[:, 1:-1], d[:, 2:]
        ok = (a > 0) & (b > 0) & (c > 0)  # False for NaN too
        r = (a[ok] - 2.0 * b[ok] + c[ok]) / b[ok] ** 2
    return robust_sigma(r) / np.sqrt(6.0) if r.size else 0.0
