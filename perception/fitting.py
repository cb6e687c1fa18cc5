"""Small fitting helpers shared by the rim calibration, pick detection and box measurement."""

from __future__ import annotations

import cv2
import numpy as np


def robust_sigma(r: np.ndarray) -> float:
    """Standard deviation estimated from the median absolute deviation: outliers
    (points of another surface) do not inflate it."""
    return 1.4826 * float(np.median(np.abs(r - np.median(r))))


def plane_fit(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[float, float, float]:
    """Least-squares plane z = a x + b y + c, by the 3 x 3 normal equations (about 10x
    faster than `np.linalg.lstsq` on thousands of points, and as accurate for points
    spread over a patch: the system is well conditioned)."""
    x, y, z = (np.asarray(t, dtype=np.float64) for t in (x, y, z))
    m = np.array([[x @ x, x @ y, x.sum()], [x @ y, y @ y, y.sum()], [x.sum(), y.sum(), float(len(x))]])
    a, b, c = np.linalg.solve(m, [x @ z, y @ z, z.sum()])
    return float(a), float(b), float(c)


def slope_normal(a: float, b: float) -> np.ndarray:
    """Unit upward normal of the plane z = a x + b y + c."""
    return np.array([-a, -b, 1.0]) / np.sqrt(a * a + b * b + 1.0)


def min_area_rect(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centre (2,), long side and short side (2,) vectors of the minimum-area rectangle
    (cv2.minAreaRect) around float32 points (N, 2)."""
    rect = cv2.minAreaRect(xy)
    corners = cv2.boxPoints(rect)
    e1, e2 = corners[1] - corners[0], corners[2] - corners[1]
    if np.linalg.norm(e1) < np.linalg.norm(e2):
        e1, e2 = e2, e1
    return np.array(rect[0], dtype=np.float64), e1, e2


def percentiles(a: np.ndarray, q: tuple[float, ...]) -> np.ndarray:
    """`np.percentile(a, q)` of a 1-D float array (linear method), the same bits: its steps
    (the partition at the same indices, its interpolation) without its per-call overhead, as
    the rim registration takes three percentiles of each of some 160 short pieces a frame."""
    n = len(a)
    virtual = (n - 1) * (np.asarray(q, dtype=np.float64) / 100)
    below = np.floor(virtual).astype(np.intp)
    above = below + 1
    last = virtual >= n - 1
    below[last] = above[last] = -1
    part = np.array(a, dtype=np.float64)
    part.partition(np.unique(np.concatenate(([0, -1], below, above))))
    if np.isnan(part[-1]):
        return np.full(len(virtual), np.nan)
    t = virtual - below
    lo, hi = part[below], part[above]
    diff = hi - lo
    out = lo + diff * t
    np.subtract(hi, diff * (1 - t), out=out, where=t >= 0.5)
    return out
