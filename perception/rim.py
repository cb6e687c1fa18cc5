"""Per-frame bin calibration from its rim: heights referred to the bin itself.

A 1 mm / 0.1 deg extrinsic calibration error (a good eye-to-hand calibration) moves
every point of a frame 1-2 mm up or down, more than the depth noise and a fifth of a
planning cell: an empty bin would read one cell high everywhere. Real cells refer the
heights to the bin (a calibration of the bin plane); here the rim's top, which stays in
view however full the bin is, is fitted in every frame: the points outside the inner
footprint within `band_m` of the known rim height, a least-squares plane with outlier
rejection. The correction that puts that plane at the rim height, level, is composed
onto the frame's pose, so everything downstream (points, occlusion rays) uses it.
The spread of the raw rim heights around the plane is the frame's depth noise: the
heightmap's rounding margin follows it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from perception.camera import DepthFrame, Pose
from perception.fitting import robust_sigma, slope_normal


@dataclass(frozen=True)
class RimConfig:
    band_m: float = 0.015  # rim points lie within this of the nominal rim height (> 3 sigma of a poor calibration)
    outside_m: float = 0.001  # and at least this far outside the inner footprint (not the inner wall face)
    min_points: int = 300  # fewer: the frame keeps its calibrated pose
    reject_sigmas: float = 3.0  # points further from the first fit than this many robust sigmas are dropped ...
    # ... but never closer than this: with a 1 mm depth unit most rim heights are equal, the
    # robust sigma collapses to 0 and a tighter threshold could keep no point at all
    min_reject_m: float = 0.001


@dataclass(frozen=True)
class RimFit:
    """`ok` False (too few rim points) leaves the frame's pose unchanged."""

    ok: bool
    points: int
    offset_m: float = 0.0  # rim plane above its nominal height at the bin centre, before correction
    slope: tuple[float, float] = (0.0, 0.0)  # dz/dx, dz/dy of the rim plane, before correction
    sigma_m: float = 0.0  # spread (std) of the raw (unfiltered) rim heights around the plane: the depth noise

    @property
    def tilt_deg(self) -> float:
        return float(np.degrees(np.arctan(np.hypot(*self.slope))))


def _plane(xy: np.ndarray, z: np.ndarray) -> np.ndarray:
    A = np.column_stack([xy, np.ones(len(z))])
    return np.linalg.lstsq(A, z, rcond=None)[0]


def fit_rim(xyz: np.ndarray, steep: np.ndarray, raw_z: np.ndarray, inner_size: tuple[float, float, float],
            cfg: RimConfig = RimConfig()) -> RimFit:
    """Plane z = a x + b y + c of the rim top in the work frame (inner bottom corner), from
    a frame's filtered points and steepness mask (`surface_points`) and its unfiltered
    heights (`raw_z`, for the noise)."""
    x, y, z = xyz
    L, W, H = inner_size
    o = cfg.outside_m
    with np.errstate(invalid="ignore"):
        outside = (x < -o) | (x > L + o) | (y < -o) | (y > W + o)
        rim = outside & ~steep & (np.abs(z - H) < cfg.band_m)
    count = int(rim.sum())
    if count < cfg.min_points:
        return RimFit(False, count)
    xy = np.column_stack([x[rim], y[rim]]).astype(np.float64) - [L / 2, W / 2]
    h, h_raw = z[rim].astype(np.float64), raw_z[rim].astype(np.float64)
    keep = np.ones(len(h), dtype=bool)
    for _ in range(2):
        coef = _plane(xy[keep], h[keep])
        r = h - xy @ coef[:2] - coef[2]
        sigma = robust_sigma(r[keep])
        keep = np.abs(r) <= max(cfg.reject_sigmas * sigma, cfg.min_reject_m)
    if keep.sum() < cfg.min_points:
        return RimFit(False, int(keep.sum()))
    coef = _plane(xy[keep], h[keep])
    r = (h_raw - xy @ coef[:2] - coef[2])[keep]
    return RimFit(True, int(keep.sum()), float(coef[2] - H), (float(coef[0]), float(coef[1])),
                  float(np.std(r)))  # not the MAD: a 1 mm depth unit makes that 0 or 1 mm


def _correction(fit_coef: tuple[float, float, float], inner_size: tuple[float, float, float]) -> Pose:
    """Work-frame transform taking the fitted rim plane onto z = H (level), pivoting at the
    bin centre."""
    a, b, c = fit_coef
    L, W, H = inner_size
    n = slope_normal(a, b)
    axis = np.cross(n, [0.0, 0.0, 1.0])
    s, cos = np.linalg.norm(axis), n[2]
    if s < 1e-12:
        R = np.eye(3)
    else:
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + s * K + (1 - cos) * K @ K
    pivot = np.array([L / 2, W / 2, c])  # on the fitted plane (its coefficients are centred)
    return Pose(R, np.array([L / 2, W / 2, H]) - R @ pivot)


def level_to_rim(frame: DepthFrame, work: Pose, inner_size: tuple[float, float, float], xyz: np.ndarray,
                 steep: np.ndarray, raw_z: np.ndarray,
                 cfg: RimConfig = RimConfig()) -> tuple[DepthFrame, np.ndarray, RimFit]:
    """The frame with its pose corrected so that the bin's rim is where the bin says it is,
    and its work-frame points `xyz` (from `surface_points`, with its unfiltered heights
    `raw_z`) moved the same way; the steepness mask stays valid (the correction is a
    fraction of a degree)."""
    fit = fit_rim(xyz, steep, raw_z, inner_size, cfg)
    if not fit.ok:
        return frame, xyz, fit
    fix = _correction((*fit.slope, inner_size[2] + fit.offset_m), inner_size)
    pose = work.compose(fix).compose(work.inverse()).compose(frame.pose)
    moved = np.einsum("ij,jhw->ihw", fix.R.astype(np.float32), xyz) + fix.t.astype(np.float32)[:, None, None]
    return replace(frame, pose=pose), moved.astype(np.float32), fit
