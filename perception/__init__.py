"""Depth images to heightmaps, pick targets and box measurements, with sensor noise.

Plain numpy/OpenCV (and numba kernels) on arrays: no scene code, so it would run on
real RGB-D frames.
"""
