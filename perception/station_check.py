"""The measurement station checks its own calibration on the empty cup.

The station camera's calibration error (its believed pose off the true one) moves every
measured in-hand offset by the same few millimetres: under `high`, 3 mm and 0.3 deg per
axis move a box face 0.4-0.5 m away by about 4 mm, the largest error the placement has, and
the same for every box of an episode. The robot knows one thing the camera can see exactly:
its own cup, whose lip is centred on the TCP. Seen from below at the TCP pose the arm
reports, the lip's centre should sit at the TCP's axis; where the camera puts it instead is
the calibration's error at that distance. Two looks at two distances separate its
translation from its tilt (a tilt's shift grows with the distance), so the error can be
taken out at each box face's own distance, across the cup (the in-hand offset) and along
it (the box's height: a box measured too tall is released too low and pressed into the
floor). The camera's turn about its own axis is left (a symmetric lip does not show it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from perception.camera import DepthFrame, Pose, depth_to_points

LIP_BAND_M = 0.004  # lip pixels lie within this of the nearest surface (the bellows stand 10 mm behind it)
MIN_LIP_PX = 200  # fewer seen lip pixels give no centre (a 40 mm lip 0.4-0.6 m away fills 1,500-3,000)


def lip_centre(frame: DepthFrame, tcp: Pose, cup_radius_m: float) -> np.ndarray | None:
    """Where the camera sees the cup lip's centre in the TCP frame (m): x, y across the cup and
    z along its axis, (0, 0, 0) for a perfect calibration; None when too little of the lip is seen."""
    pts = depth_to_points(frame.depth, frame.intrinsics, tcp.inverse().compose(frame.pose)).reshape(-1, 3)
    seen = np.isfinite(pts).all(axis=1)
    pts = pts[seen & (np.linalg.norm(pts[:, :2], axis=1) < 2 * cup_radius_m)]
    if len(pts) < MIN_LIP_PX:
        return None
    # the lip is the surface nearest the camera (largest z out of the cup): found where it is
    # seen, since the calibration's error moves it along the view by millimetres too
    lip = pts[pts[:, 2] > np.percentile(pts[:, 2], 99.0) - LIP_BAND_M]
    if len(lip) < MIN_LIP_PX:
        return None
    # across: the centroid (a median would snap to the pixel grid); along: the plane's median
    return np.array([*lip[:, :2].mean(axis=0), np.median(lip[:, 2])])


@dataclass(frozen=True)
class StationCorrection:
    """The station camera's error in the TCP frame at distance d from it: `shift + d * tilt`
    (x, y across the cup, z along its axis: a box's height is measured that much long)."""

    shift: np.ndarray  # (3,) m
    tilt: np.ndarray  # (3,) m per m of distance

    @staticmethod
    def from_looks(near: tuple[float, np.ndarray], far: tuple[float, np.ndarray]) -> StationCorrection:
        """From the lip's seen centre at two camera distances (d, centre)."""
        (d0, c0), (d1, c1) = near, far
        tilt = (np.asarray(c1) - np.asarray(c0)) / (d1 - d0)
        return StationCorrection(np.asarray(c0) - d0 * tilt, tilt)

    def at(self, distance_m: float) -> np.ndarray:
        """The error a face `distance_m` from the camera is measured with (to subtract)."""
        return self.shift + distance_m * self.tilt
