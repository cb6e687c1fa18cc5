"""The robot's own surfaces taken out of a depth frame by depth, not by silhouette.

The robot knows its model and its joints, so it knows at what depth a camera would see each of
its links (`own`, its model rendered alone). A pixel whose seen depth is that depth, or farther
(what the link hides), is the robot itself; one seen nearer by more than `tolerance_m` is
something in front of it, and is kept. The silhouette alone (`cell.cameras.silhouette`) would
also cut away whatever stands in front of the arm: at the station, the edges of a large box
held in front of the forearm. The link's edge pixels mix it with what is behind, so the own
depth is widened by `pad_px` (its farthest depth around, i.e. the background's side wins only
where the seen depth is nearer than every own depth around).
"""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from perception.camera import DepthFrame


def own_pixels(depth: np.ndarray, own: np.ndarray, tolerance_m: float, pad_px: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(robot, own): the pixels of `depth` where the robot's `own` depth (0: not the robot) is
    seen, or hidden behind it, and the own depth widened by `pad_px` (the nearest around)."""
    own = np.asarray(own, dtype=np.float32)
    if pad_px:
        kernel = np.ones((2 * pad_px + 1, 2 * pad_px + 1), np.uint8)
        near = np.where(own > 0, own, np.float32(np.inf))
        near = -cv2.dilate(-near, kernel)  # the nearest own depth around each pixel
        own = np.where(np.isfinite(near), near, 0.0).astype(np.float32)
    depth = np.asarray(depth)
    return (own > 0) & ((depth <= 0) | (depth > own - tolerance_m)), own


def without_own(frame: DepthFrame, own: np.ndarray, tolerance_m: float, pad_px: int = 0) -> DepthFrame:
    """`frame` with the pixels where the robot's `own` depth is seen, or hidden behind it,
    made missing (0)."""
    robot, _ = own_pixels(frame.depth, own, tolerance_m, pad_px)
    if not robot.any():
        return frame
    depth = np.asarray(frame.depth)
    return replace(frame, depth=np.where(robot, 0.0, depth).astype(depth.dtype))
