"""Pinhole camera model and depth frames as plain arrays.

Conventions (those of real RGB-D drivers and OpenCV, so real frames drop in):
pixel (u, v) = (column, row), pixel centres at integer coordinates, v grows downwards;
camera frame x right, y down, z forward along the optical axis; depth is metric along
z (not along the ray). `Pose` maps camera coordinates to world: p_w = R @ p_c + t.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels for an image of `width` x `height`."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> "Intrinsics":
        """Square pixels, principal point at the image centre, f = (h/2) / tan(fovy/2)."""
        f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2.0)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, width, height)


@dataclass(frozen=True)
class Pose:
    """Rigid transform from a local frame to world: p_world = R @ p_local + t."""

    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "R", np.asarray(self.R, dtype=np.float64).reshape(3, 3))
        object.__setattr__(self, "t", np.asarray(self.t, dtype=np.float64).reshape(3))

    def inverse(self) -> "Pose":
        return Pose(self.R.T, -self.R.T @ self.t)

    def compose(self, other: "Pose") -> "Pose":
        """self * other: first `other`, then `self` (other's frame expressed in self's)."""
        return Pose(self.R @ other.R, self.R @ other.t + self.t)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform (..., 3) points."""
        return points @ self.R.T + self.t


@dataclass(frozen=True)
class DepthFrame:
    """One depth image with the camera that took it (depth in metres, 0 or NaN = missing)."""

    depth: np.ndarray
    intrinsics: Intrinsics
    pose: Pose
    rgb: np.ndarray | None = None
    name: str = ""

    @functools.cached_property
    def world_points(self) -> np.ndarray:
        """(N, 3) world points of the valid pixels, row by row, read-only: made once per frame, as
        a pick's look is read three times (the pile's top, the tool's path, the check after the lift)."""
        pts = depth_to_points(self.depth, self.intrinsics, self.pose).reshape(-1, 3)
        pts = pts[np.isfinite(pts).all(axis=1)]
        pts.flags.writeable = False
        return pts


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Pixels with a usable depth: finite and positive (drivers report missing as 0)."""
    return np.isfinite(depth) & (depth > 0.0)


def pixel_rays(intr: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Per-column x/z and per-row y/z of the pixel rays (broadcast to the image)."""
    u = (np.arange(intr.width) - intr.cx) / intr.fx
    v = (np.arange(intr.height) - intr.cy) / intr.fy
    return u, v


def depth_to_points(depth: np.ndarray, intr: Intrinsics, pose: Pose | None = None) -> np.ndarray:
    """(H, W, 3) points in the camera frame, or in world if `pose` is given; NaN where missing."""
    depth = np.asarray(depth, dtype=np.float64)
    if depth.shape != (intr.height, intr.width):
        raise ValueError(f"depth shape {depth.shape} does not match intrinsics {(intr.height, intr.width)}")
    z = np.where(valid_depth(depth), depth, np.nan)
    u, v = pixel_rays(intr)
    pts = np.stack([z * u[None, :], z * v[:, None], z], axis=-1)
    return pts if pose is None else pose.apply(pts)


def pixels_to_points(
    us: np.ndarray, vs: np.ndarray, z: np.ndarray, intr: Intrinsics, pose: Pose | None = None
) -> np.ndarray:
    """(N, 3) points for pixel coordinates (us, vs) with depths z (camera or world frame)."""
    pts = np.stack([(us - intr.cx) / intr.fx * z, (vs - intr.cy) / intr.fy * z, z], axis=-1)
    return pts if pose is None else pose.apply(pts)


def project(points_world: np.ndarray, intr: Intrinsics, pose: Pose) -> np.ndarray:
    """(N, 3) world points -> (N, 3) array of (u, v, depth); depth <= 0 means behind the camera."""
    pc = pose.inverse().apply(np.asarray(points_world, dtype=np.float64))
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx * pc[..., 0] / z + intr.cx
        v = intr.fy * pc[..., 1] / z + intr.cy
    return np.stack([u, v, z], axis=-1)


def region_mask(points_world: np.ndarray, intr: Intrinsics, pose: Pose) -> np.ndarray:
    """(H, W) bool: the pixels inside the convex hull of where `points_world` (N, 3, all in
    front of the camera) project: what a camera sees of a convex region given by its corners."""
    uv = project(points_world, intr, pose)
    if np.any(uv[:, 2] <= 0):
        raise ValueError("region_mask: a corner lies behind the camera")
    hull = cv2.convexHull(np.round(uv[:, :2]).astype(np.int32))
    mask = np.zeros((intr.height, intr.width), np.uint8)
    cv2.fillConvexPoly(mask, hull, 1)
    return mask.astype(bool)
