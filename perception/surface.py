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
def _steeper(xyz, i, j, a, b, s2):  # pragma: no cover - compiled
    """-1: neighbour (a, b) missing; 1: steeper than the slope towards it; 0: not."""
    zn = xyz[2, a, b]
    if not np.isfinite(zn):
        return -1
    ex = xyz[0, a, b] - xyz[0, i, j]
    ey = xyz[1, a, b] - xyz[1, i, j]
    dz = zn - xyz[2, i, j]
    return 1 if dz * dz > s2 * (ex * ex + ey * ey) else 0


@njit(cache=True, nogil=True, inline="always")
def _axis_steep(r1, r2):  # pragma: no cover - compiled
    """Steep along one axis: steeper towards every neighbour seen there."""
    if r1 < 0:
        return r2 == 1
    if r2 < 0:
        return r1 == 1
    return r1 == 1 and r2 == 1


@njit(cache=True, nogil=True)
def _points_kernel(depth, u, v, R, t):  # pragma: no cover - compiled
    """(3, H, W) points; missing depth (0, negative, NaN) gives NaN."""
    h, w = depth.shape
    xyz = np.empty((3, h, w), dtype=np.float32)
    for i in range(h):
        for j in range(w):
            z = depth[i, j]
            if z > 0.0:  # False for NaN too
                cx = u[j] * z
                cy = v[i] * z
                for k in range(3):
                    xyz[k, i, j] = R[k, 0] * cx + R[k, 1] * cy + R[k, 2] * z + t[k]
            else:
                xyz[0, i, j] = xyz[1, i, j] = xyz[2, i, j] = np.nan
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
    h, w = xyz.shape[1:]
    steep = np.zeros((h, w), dtype=np.bool_)
    s2 = slope * slope
    for i in range(h):
        for j in range(w):
            if not np.isfinite(xyz[2, i, j]):
                continue
            # a missing or off-image neighbour leaves the other one on that axis to decide
            r1 = _steeper(xyz, i, j, i, j - 1, s2) if j > 0 else -1
            r2 = _steeper(xyz, i, j, i, j + 1, s2) if j < w - 1 else -1
            if _axis_steep(r1, r2):
                steep[i, j] = True
                continue
            r1 = _steeper(xyz, i, j, i - 1, j, s2) if i > 0 else -1
            r2 = _steeper(xyz, i, j, i + 1, j, s2) if i < h - 1 else -1
            steep[i, j] = _axis_steep(r1, r2)
    return steep


_MISSING = np.float32(1e3)  # stands in for missing heights inside the median filter


def surface_normals(xyz: np.ndarray, k: int) -> np.ndarray:
    """(3, H, W) unit surface normals pointing up, from point differences `k` pixels either
    side (wide enough to average out depth noise); NaN near missing points."""
    h, w = xyz.shape[1:]
    n = np.full((3, h, w), np.nan, dtype=np.float32)
    du = xyz[:, k:-k, 2 * k:] - xyz[:, k:-k, : -2 * k]
    dv = xyz[:, 2 * k:, k:-k] - xyz[:, : -2 * k, k:-k]
    n[:, k:-k, k:-k] = np.cross(du, dv, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        n /= np.linalg.norm(n, axis=0, keepdims=True) * np.where(n[2:3] < 0, -1.0, 1.0)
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
