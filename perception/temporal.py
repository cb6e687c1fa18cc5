"""Several exposures of a still scene averaged per pixel, as a depth camera's temporal filter does.

A stereo camera's depth noise grows with the square of the distance (sigma_z = k z^2): a
D435-class camera 1.3 m from the bin floor is 8-9 mm noisy per exposure, and a floor that
noisy reads a cell high in patches after every spatial filter. The scene holds still while
the cell looks (the arm is out of view), so exposures average: the noise falls with the
square root of their number. `exposures_needed` reads the noise off the first frame.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable, Sequence

import numpy as np

from perception.camera import DepthFrame, valid_depth
from perception.surface import stereo_noise_coefficient


def exposures_needed(frame: DepthFrame, target_sigma_m: float, max_exposures: int) -> int:
    """Exposures whose mean brings the frame's depth noise at its median depth down to
    `target_sigma_m` (1 for a frame already that quiet), at most `max_exposures`."""
    depth = np.asarray(frame.depth)
    valid = valid_depth(depth)
    if not valid.any() or max_exposures <= 1:
        return 1
    z = float(np.median(depth[valid]))
    sigma = stereo_noise_coefficient(depth) * z * z
    return int(np.clip(math.ceil((sigma / target_sigma_m) ** 2 - 1e-9), 1, max_exposures))


def temporal_mean(frames: Sequence[DepthFrame]) -> DepthFrame:
    """Per-pixel mean of the valid depths of frames from one camera of a still scene; a
    pixel missing in half of them or more is missing (0). Pose and intrinsics: the first's."""
    if len(frames) == 1:
        return frames[0]
    shape = np.shape(frames[0].depth)
    count, total = np.zeros(shape, dtype=np.int64), np.zeros(shape)
    for f in frames:  # summed frame by frame in float64, as a sum over a stack of them is
        depth = np.asarray(f.depth)
        valid = valid_depth(depth)
        count += valid
        total += np.where(valid, depth, 0.0)
    mean = np.where(2 * count > len(frames), total / np.maximum(count, 1), 0.0)
    return replace(frames[0], depth=mean.astype(np.asarray(frames[0].depth).dtype))


def expose(take: Callable[[], DepthFrame], target_sigma_m: float, max_exposures: int) -> DepthFrame:
    """One look: exposures from `take` (each with its own sensor noise) averaged until the
    noise read off the first reaches `target_sigma_m`, at most `max_exposures`."""
    first = take()
    n = exposures_needed(first, target_sigma_m, max_exposures)
    return temporal_mean([first] + [take() for _ in range(n - 1)])
