"""Analytic depth images of upright boxes on a floor (ray casting in numpy).

For the speed benchmark, which must not depend on a renderer; the accuracy checks use
MuJoCo renders instead (benchmarks/perception_scenes.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.camera import Intrinsics, Pose, pixel_rays


@dataclass(frozen=True)
class Box:
    center: np.ndarray  # (3,) world
    yaw: float  # rad about world z
    half: np.ndarray  # (3,) half sizes


def render_depth(intr: Intrinsics, pose: Pose, boxes: list[Box], floor_z: float | None = 0.0) -> np.ndarray:
    """Depth along the optical axis (0 = nothing hit) of boxes and an optional floor plane."""
    u, v = pixel_rays(intr)
    dirs_cam = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), axis=-1)
    dirs = dirs_cam @ pose.R.T  # world direction per unit of depth
    depth = np.full(dirs.shape[:2], np.inf)
    if floor_z is not None:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (floor_z - pose.t[2]) / dirs[..., 2]
        depth = np.where(t > 0, t, np.inf)
    for b in boxes:
        c, s = np.cos(b.yaw), np.sin(b.yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        o = R.T @ (pose.t - b.center)
        d = dirs @ R  # directions in the box frame
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (-b.half - o) / d
            t2 = (b.half - o) / d
        t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
        t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
        hit = (t_near <= t_far) & (t_near > 0)
        depth = np.where(hit & (t_near < depth), t_near, depth)
    return np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
