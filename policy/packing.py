"""Heightmap bin state: resting height, bounds, the stability rule of SPEC §2, placing.

All kernels are numba-compiled (`cache=True`) because the environment, the Placement
Generator and the heuristics call them millions of times. They work on a *compressed*
view of the heightmap: the x (y) borders are the coordinates where some row (column)
changes height, so the heightmap is constant on every block between borders. On
Bin-100 the RS items are multiples of 10 cells, so a 100 x 100 map has at most
about 10 x 10 blocks and every query costs blocks, not cells.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _borders(mark: np.ndarray):
    """From the coordinates where a block starts: (borders incl. the end, block count, block of each)."""
    n = len(mark)
    borders = np.empty(n + 1, np.int64)
    block = np.empty(n, np.int64)
    count = 0
    for v in range(n):
        if mark[v]:
            borders[count] = v
            count += 1
        block[v] = count - 1
    borders[count] = n
    return borders, count, block


@njit(cache=True)
def compress(hm: np.ndarray):
    """Block view of a heightmap (L, W).

    Returns (xb, nx, yb, ny, bx, by, C): block x-borders xb[0..nx] (xb[0] = 0,
    xb[nx] = L), y-borders yb[0..ny], the block index of every x (bx, (L,)) and y
    (by, (W,)), and the block heights C (nx, ny), C[i, j] = hm[xb[i], yb[j]].
    """
    L, W = hm.shape
    xmark = np.zeros(L, np.bool_)
    ymark = np.zeros(W, np.bool_)
    xmark[0] = True
    ymark[0] = True
    for x in range(L):
        for y in range(W):
            v = hm[x, y]
            if x > 0 and v != hm[x - 1, y]:
                xmark[x] = True
            if y > 0 and v != hm[x, y - 1]:
                ymark[y] = True
    xb, nx, bx = _borders(xmark)
    yb, ny, by = _borders(ymark)
    C = np.empty((nx, ny), np.int64)
    for i in range(nx):
        for j in range(ny):
            C[i, j] = hm[xb[i], yb[j]]
    return xb, nx, yb, ny, bx, by, C


@njit(cache=True)
def block_max(C, i0, i1, j0, j1) -> int:
    """Highest block in the block rectangle [i0, i1] x [j0, j1] (inclusive)."""
    m = C[i0, j0]
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            if C[i, j] > m:
                m = C[i, j]
    return m


@njit(cache=True)
def resting_height(C, bx, by, x, y, l, w) -> int:
    """z at which an item with footprint [x, x+l) x [y, y+w) rests: the highest cell under it."""
    return block_max(C, bx[x], bx[x + l - 1], by[y], by[y + w - 1])


@njit(cache=True)
def _cross(ox, oy, ax, ay, bx_, by_) -> int:
    return (ax - ox) * (by_ - oy) - (ay - oy) * (bx_ - ox)


@njit(cache=True)
def _in_hull(px: np.ndarray, py: np.ndarray, n: int, cx: int, cy: int) -> bool:
    """Is (cx, cy) inside or on the convex hull of the n integer points (px, py)?

    Monotone chain without collinear points; a hull of two points is a segment.
    """
    order = np.argsort(px[:n] * (1 << 32) + py[:n])
    sx = px[:n][order]
    sy = py[:n][order]
    hx = np.empty(2 * n + 1, np.int64)
    hy = np.empty(2 * n + 1, np.int64)
    k = 0
    for i in range(n):  # lower hull
        while k >= 2 and _cross(hx[k - 2], hy[k - 2], hx[k - 1], hy[k - 1], sx[i], sy[i]) <= 0:
            k -= 1
        hx[k] = sx[i]
        hy[k] = sy[i]
        k += 1
    lower = k + 1
    for i in range(n - 2, -1, -1):  # upper hull
        while k >= lower and _cross(hx[k - 2], hy[k - 2], hx[k - 1], hy[k - 1], sx[i], sy[i]) <= 0:
            k -= 1
        hx[k] = sx[i]
        hy[k] = sy[i]
        k += 1
    k -= 1  # last point repeats the first
    if k <= 2:  # all points collinear (the chain is the segment between its two ends)
        ax, ay, bx_, by_ = sx[0], sy[0], sx[n - 1], sy[n - 1]
        return (
            _cross(ax, ay, bx_, by_, cx, cy) == 0
            and min(ax, bx_) <= cx <= max(ax, bx_)
            and min(ay, by_) <= cy <= max(ay, by_)
        )
    for i in range(k):
        if _cross(hx[i], hy[i], hx[i + 1], hy[i + 1], cx, cy) < 0:
            return False
    return True


@njit(cache=True)
def is_stable(C, xb, yb, bx, by, x, y, l, w, z) -> bool:
    """The paper's stability rule (SPEC §2) for an item resting at height z.

    S = footprint cells at height z. z == 0: stable; |S| > l*w/2: stable; |S| <= 1:
    unstable; otherwise the footprint centre (cell-centre coordinates) must lie inside
    or on the convex hull of S. S is a union of block-footprint intersections, so the
    hull of S is the hull of those rectangles' corner cells. Coordinates are doubled
    to stay integer.
    """
    if z == 0:
        return True
    i0, i1 = bx[x], bx[x + l - 1]
    j0, j1 = by[y], by[y + w - 1]
    count = 0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            if C[i, j] == z:
                ax, ax2 = max(xb[i], x), min(xb[i + 1], x + l)
                ay, ay2 = max(yb[j], y), min(yb[j + 1], y + w)
                count += (ax2 - ax) * (ay2 - ay)
    if 2 * count > l * w:
        return True
    if count <= 1:
        return False
    nb = (i1 - i0 + 1) * (j1 - j0 + 1)
    px = np.empty(4 * nb, np.int64)
    py = np.empty(4 * nb, np.int64)
    n = 0
    for i in range(i0, i1 + 1):
        for j in range(j0, j1 + 1):
            if C[i, j] == z:
                ax, ax2 = max(xb[i], x), min(xb[i + 1], x + l) - 1
                ay, ay2 = max(yb[j], y), min(yb[j + 1], y + w) - 1
                for qx in (ax, ax2):
                    for qy in (ay, ay2):
                        px[n] = 2 * qx
                        py[n] = 2 * qy
                        n += 1
    return _in_hull(px, py, n, 2 * x + l - 1, 2 * y + w - 1)


@njit(cache=True)
def feasible_height(hm: np.ndarray, H: int, x: int, y: int, l: int, w: int, h: int) -> int:
    """Resting height of the placement if it is in bounds and stable, else -1.

    The one feasibility rule of SPEC §2, on a raw heightmap (independent of EMSs).
    """
    L, W = hm.shape
    if x < 0 or y < 0 or l <= 0 or w <= 0 or x + l > L or y + w > W:
        return -1
    xb, nx, yb, ny, bx, by, C = compress(hm)
    z = resting_height(C, bx, by, x, y, l, w)
    if z + h > H or not is_stable(C, xb, yb, bx, by, x, y, l, w, z):
        return -1
    return z


@njit(cache=True)
def place(hm: np.ndarray, x: int, y: int, l: int, w: int, z: int, h: int) -> None:
    """Write an item resting at z into the heightmap (in place)."""
    top = z + h
    for i in range(x, x + l):
        for j in range(y, y + w):
            hm[i, j] = top
