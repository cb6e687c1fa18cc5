"""`gopt-cell bench perception`: heightmap and box measurement from 640 x 480 frames.

Frames are ray-cast analytically (perception.synthetic), so the benchmark needs no
renderer; timings are medians on one core (OpenCV limited to one thread, numba
kernels are single-threaded), after a warm-up that also compiles the kernels, as wall
time and as the thread's CPU time.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import cv2
import numpy as np

from perception.camera import DepthFrame, Intrinsics, Pose
from perception.heightmap import BinGrid, build_heightmap
from perception.measure import measure_box
from perception.noise import NOMINAL, noisy_depth
from perception.synthetic import Box, render_depth

WIDTH, HEIGHT = 640, 480


def _bin_frame(rng: np.random.Generator, grid: BinGrid) -> DepthFrame:
    L, W, _ = grid.inner_size
    boxes = []
    for _ in range(20):
        half = rng.uniform(0.025, 0.08, 3)
        xy = rng.uniform([half.max(), half.max()], [L - half.max(), W - half.max()])
        boxes.append(Box(np.array([xy[0], xy[1], half[2]]), float(rng.uniform(-1.5, 1.5)), half))
    intr = Intrinsics.from_fovy(35.0, WIDTH, HEIGHT)
    pose = Pose(np.diag([1.0, -1.0, -1.0]), np.array([L / 2, W / 2, 0.85]))  # looking down
    return DepthFrame(render_depth(intr, pose, boxes, floor_z=0.0), intr, pose, name="overhead")


def _station_frame() -> tuple[DepthFrame, Pose]:
    tcp = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.005, -0.003, 0.6]))  # cup pointing down
    box = Box(tcp.apply(np.array([0.005, -0.003, 0.05])), 0.4, np.array([0.07, 0.045, 0.05]))
    intr = Intrinsics.from_fovy(50.0, WIDTH, HEIGHT)
    pose = Pose(np.diag([1.0, 1.0, 1.0]), np.array([0.0, 0.0, 0.25]))  # looking up
    return DepthFrame(render_depth(intr, pose, [box], floor_z=None), intr, pose, name="station"), tcp


def _median_ms(fn: Callable[[], Any], repeats: int) -> tuple[float, float]:
    """Median wall and thread-CPU milliseconds per call (CPU time is what one core
    spends, so it stays meaningful on a machine shared with other jobs)."""
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.thread_time()
        fn()
        cpu.append(time.thread_time() - c)
        wall.append(time.perf_counter() - t)
    return float(np.median(wall) * 1e3), float(np.median(cpu) * 1e3)


def bench_perception(args: Any) -> dict:
    """Median ms of the heightmap (clean and nominal-noise frames) and of the box measurement."""
    repeats = int(getattr(args, "repeats", 0) or 30)
    rng = np.random.default_rng(0)
    grid = BinGrid(Pose())
    frame = _bin_frame(rng, grid)
    noisy = DepthFrame(noisy_depth(frame.depth, frame.intrinsics.fx, NOMINAL, rng), frame.intrinsics, frame.pose)
    station, tcp = _station_frame()
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    result: dict[str, Any] = {"image": f"{WIDTH}x{HEIGHT}", "repeats": repeats}
    try:
        for key, fn in (
            ("heightmap", lambda: build_heightmap(frame, grid)),
            ("heightmap_nominal_noise", lambda: build_heightmap(noisy, grid)),
            ("measure", lambda: measure_box(station, tcp)),
        ):
            result[f"{key}_ms"], result[f"{key}_cpu_ms"] = _median_ms(fn, repeats)
    finally:
        cv2.setNumThreads(threads)
    result["target_ms"] = 10.0
    return result
