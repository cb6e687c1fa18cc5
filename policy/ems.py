"""Placement Generator: the empty maximal spaces (EMS) of a heightmap and the action mask.

Three passes, as the reference list that SPEC §2 measures (its richness decides how
well a policy can pack):
1. corners whose height differs from both their -x and -y neighbours, grown to +x/+y;
2. every corner (height changes along x and along y, walls infinitely high), grown
   both ways;
3. the -x/-y corners of the "staircase" envelope of the heightmap (each cell takes
   the highest corner at or beyond it in x and y), grown to +x/+y on the real map.
Each corner is grown in both axis orders to the largest rectangle whose cells are no
higher than the corner, giving [x1, y1, z, x2, y2, H] with z the corner's height =
the highest cell of the rectangle, the floor of the empty box. An item placed at the
EMS's FLB corner rests at the highest cell under its own footprint, which can be lower
than z when the EMS grew over lower cells (the reference's floating items); the mask
admits an (orientation, EMS) pair only when that true resting height equals z, so z is
the true resting height of every item the mask lets in. (A placement that would rest
lower is offered by the EMS on that lower floor: 16% of feasible pairs were of that
kind, and first fit packs the same.) Duplicates are removed, the list sorted by
(z, y, x) and clipped to N.

Growth is truly maximal along both axes. (The reference took its y-borders from the x
indices of np.where, so its y-growth stopped at arbitrary rows; a port of it fed to the
same mask packs the same 61.9% first-fit as this list, see the README.)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from policy.packing import block_max, compress, is_stable, resting_height


@njit(cache=True)
def _grow(C, nx, ny, i, j, both_ways, x_first):
    """Largest block rectangle from block (i, j) whose heights are <= C[i, j], one axis first."""
    h = C[i, j]
    ilo, ihi, jlo, jhi = i, i, j, j
    for step in range(2):
        if (step == 0) == x_first:
            while ihi + 1 < nx and block_max(C, ihi + 1, ihi + 1, jlo, jhi) <= h:
                ihi += 1
            while both_ways and ilo > 0 and block_max(C, ilo - 1, ilo - 1, jlo, jhi) <= h:
                ilo -= 1
        else:
            while jhi + 1 < ny and block_max(C, ilo, ihi, jhi + 1, jhi + 1) <= h:
                jhi += 1
            while both_ways and jlo > 0 and block_max(C, ilo, ihi, jlo - 1, jlo - 1) <= h:
                jlo -= 1
    return ilo, ihi, jlo, jhi


@njit(cache=True)
def _differs(C, i, j, di, dj) -> bool:
    """Does block (i, j) differ from its neighbour (i+di, j+dj)? Walls are infinitely high."""
    ni, nj = i + di, j + dj
    if ni < 0 or nj < 0 or ni >= C.shape[0] or nj >= C.shape[1]:
        return True
    return C[ni, nj] != C[i, j]


@njit(cache=True)
def _add(out, n, x1, y1, z, x2, y2, H) -> int:
    out[n, 0] = x1
    out[n, 1] = y1
    out[n, 2] = z
    out[n, 3] = x2
    out[n, 4] = y2
    out[n, 5] = H
    return n + 1


@njit(cache=True)
def _block_corners(blocks):
    """Corner cells of the heightmap; they are always corner cells of its blocks.

    Returns (cx, cy, ch, nc, corner_block, lb_block): nc corner cells (any height; the
    staircase uses all of them), which blocks hold a corner, and which blocks' first
    cell differs from its -x and -y neighbours (pass 1).
    """
    xb, nx, yb, ny, bx, by, C = blocks
    cap = 4 * nx * ny
    cx = np.empty(cap, np.int64)
    cy = np.empty(cap, np.int64)
    ch = np.empty(cap, np.int64)
    nc = 0
    corner_block = np.zeros((nx, ny), np.bool_)
    lb_block = np.zeros((nx, ny), np.bool_)
    for i in range(nx):
        x0, x1 = xb[i], xb[i + 1] - 1
        for j in range(ny):
            y0, y1 = yb[j], yb[j + 1] - 1
            xm, xp = _differs(C, i, j, -1, 0), _differs(C, i, j, 1, 0)
            ym, yp = _differs(C, i, j, 0, -1), _differs(C, i, j, 0, 1)
            lb_block[i, j] = xm and ym
            for cx_i in range(2):  # first / last cell along x that changes height along x
                qx = x0 if cx_i == 0 else x1
                if cx_i == 1 and x1 == x0:
                    continue
                if not ((xm or (x0 == x1 and xp)) if cx_i == 0 else xp):
                    continue
                for cy_i in range(2):
                    qy = y0 if cy_i == 0 else y1
                    if cy_i == 1 and y1 == y0:
                        continue
                    if not ((ym or (y0 == y1 and yp)) if cy_i == 0 else yp):
                        continue
                    cx[nc], cy[nc], ch[nc] = qx, qy, C[i, j]
                    nc += 1
                    corner_block[i, j] = True
    return cx, cy, ch, nc, corner_block, lb_block


@njit(cache=True)
def _staircase(cx, cy, ch, nc, L, W):
    """The staircase envelope stair[x, y] = highest corner (cx, cy) with cx >= x, cy >= y.

    It is constant on the intervals (ux[a-1], ux[a]] of the distinct corner coordinates
    ux (uy), so it is returned on them: (ux, na, uy, nb, S (na+1, nb+1)), where row na
    and column nb stand for "beyond every corner" (height 0).
    """
    xa = np.full(L, -1, np.int64)  # x -> index a in ux, or -1
    ya = np.full(W, -1, np.int64)
    for t in range(nc):
        xa[cx[t]] = 0
        ya[cy[t]] = 0
    ux = np.empty(L, np.int64)
    uy = np.empty(W, np.int64)
    na = 0
    for x in range(L):
        if xa[x] == 0:
            xa[x], ux[na] = na, x
            na += 1
    nb = 0
    for y in range(W):
        if ya[y] == 0:
            ya[y], uy[nb] = nb, y
            nb += 1
    S = np.zeros((na + 1, nb + 1), np.int64)
    for t in range(nc):
        a, b = xa[cx[t]], ya[cy[t]]
        if ch[t] > S[a, b]:
            S[a, b] = ch[t]
    for a in range(na - 1, -1, -1):
        for b in range(nb - 1, -1, -1):
            S[a, b] = max(S[a, b], S[a + 1, b], S[a, b + 1])
    return ux, na, uy, nb, S


@njit(cache=True)
def _generate(hm, blocks, H, n_max, l, w, h):
    """The three passes on the block view: corners, staircase and growth cost blocks, not cells.
    (l, w, h): the item the list is for, when it has to be cut to n_max (0, 0, 0: none)."""
    xb, nx, yb, ny, bx, by, C = blocks
    L, W = hm.shape
    cx, cy, ch, nc, corner_block, lb_block = _block_corners(blocks)
    ux, na, uy, nb, S = _staircase(cx, cy, ch, nc, L, W)
    # growing to +x/+y depends only on the block, so it is cached per block and axis order
    grown = np.full((nx, ny, 2, 2), -1, np.int64)  # [i, j, x_first] -> (ihi, jhi)
    rects = np.empty((2 * (nx * ny + nx * ny + (na + 1) * (nb + 1)), 6), np.int64)
    n = 0
    for pass3 in range(2):
        rows = na + 1 if pass3 else nx
        cols = nb + 1 if pass3 else ny
        for a in range(rows):
            for b in range(cols):
                if pass3:  # -x/-y corners of the staircase
                    x = 0 if a == 0 else ux[a - 1] + 1
                    y = 0 if b == 0 else uy[b - 1] + 1
                    if x >= L or y >= W:
                        continue
                    if not ((a == 0 or S[a - 1, b] != S[a, b]) and (b == 0 or S[a, b - 1] != S[a, b])):
                        continue
                    i, j = bx[x], by[y]
                else:  # pass 1: corners differing from their -x and -y neighbours
                    if not lb_block[a, b]:
                        continue
                    i, j = a, b
                    x, y = xb[i], yb[j]
                h = C[i, j]
                if h >= H:
                    continue
                for xf in range(2):
                    if grown[i, j, xf, 0] < 0:
                        _, grown[i, j, xf, 0], _, grown[i, j, xf, 1] = _grow(C, nx, ny, i, j, False, xf == 1)
                    n = _add(rects, n, x, y, h, xb[grown[i, j, xf, 0] + 1], yb[grown[i, j, xf, 1] + 1], H)
    # pass 2: every corner, grown both ways (the same rectangle for a whole block). Blocks of
    # the same height inside a run already grown along the first axis give that same
    # rectangle again, so they are skipped.
    row_run_end = np.full(ny, -1, np.int64)  # x-first: last block of the run grown in row j
    row_run_h = np.full(ny, -1, np.int64)
    for i in range(nx):
        col_run_end, col_run_h = -1, -1  # y-first, in column i
        for j in range(ny):
            h = C[i, j]
            if not corner_block[i, j] or h >= H:
                continue
            if not (i <= row_run_end[j] and h == row_run_h[j]):
                ilo, ihi, jlo, jhi = _grow(C, nx, ny, i, j, True, True)
                n = _add(rects, n, xb[ilo], yb[jlo], h, xb[ihi + 1], yb[jhi + 1], H)
                row_run_end[j], row_run_h[j] = ihi, h
            if not (j <= col_run_end and h == col_run_h):
                ilo, ihi, jlo, jhi = _grow(C, nx, ny, i, j, True, False)
                n = _add(rects, n, xb[ilo], yb[jlo], h, xb[ihi + 1], yb[jhi + 1], H)
                col_run_end, col_run_h = jhi, h
    # sort by (z, y1, x1, x2, y2) and drop duplicates
    key = np.empty(n, np.int64)
    for r in range(n):
        key[r] = (((rects[r, 2] * (W + 1) + rects[r, 1]) * (L + 1) + rects[r, 0]) * (L + 1) + rects[r, 3]) * (
            W + 1
        ) + rects[r, 4]
    order = np.argsort(key)
    # keep the n_max lowest distinct rectangles; when there are more, those that can hold
    # an l x w x h item (either way round, below H) go first: in a cluttered map the
    # lowest are narrow gaps that would crowd out every space the item fits in
    take = np.zeros(n, np.bool_)
    m = 0
    for holding_pass in range(2):
        for t in range(n):
            r = order[t]
            if m == n_max:
                break
            if take[r] or (t > 0 and key[r] == key[order[t - 1]]):
                continue
            dx, dy = rects[r, 3] - rects[r, 0], rects[r, 4] - rects[r, 1]
            holds = rects[r, 2] + h <= H and ((dx >= l and dy >= w) or (dx >= w and dy >= l))
            if holds == (holding_pass == 0):
                take[r] = True
                m += 1
    ems = np.zeros((n_max, 6), np.int32)
    k = 0
    for t in range(n):
        if take[order[t]]:
            ems[k] = rects[order[t]]
            k += 1
    return ems, m


@njit(cache=True)
def generate_ems(hm: np.ndarray, H: int, n_max: int):
    """EMS list of a heightmap: (ems (n_max, 6) int32, n valid rows), sorted by (z, y, x)."""
    return _generate(hm, compress(hm), H, n_max, 0, 0, 0)


@njit(cache=True)
def ems_and_mask(hm: np.ndarray, H: int, n_max: int, l: int, w: int, h: int):
    """The Placement Generator and the mask in one pass: (ems, n, mask, rest_z)."""
    blocks = compress(hm)
    ems, n = _generate(hm, blocks, H, n_max, l, w, h)
    mask, rest_z = _mask(blocks, H, ems, n, l, w, h)
    return ems, n, mask, rest_z


@njit(cache=True)
def _mask(blocks, H, ems, n, l, w, h):
    """Pairwise (2, N) feasibility of (orientation, EMS) and the resting height of each.

    Orientation 0 puts l along x, 1 is rotated 90 degrees (footprint w x l). Feasible:
    the footprint fits inside the EMS rectangle, its true resting height is the EMS's
    floor z (so the EMS row tells the policy exactly where the item will sit), the item
    stays below H, and it is stable (SPEC §2).
    """
    N = ems.shape[0]
    mask = np.zeros((2, N), np.bool_)
    rest_z = np.zeros((2, N), np.int32)
    xb, nx, yb, ny, bx, by, C = blocks
    for o in range(2):
        fl = l if o == 0 else w
        fw = w if o == 0 else l
        for k in range(n):
            x, y = ems[k, 0], ems[k, 1]
            if x + fl > ems[k, 3] or y + fw > ems[k, 4]:
                continue
            z = resting_height(C, bx, by, x, y, fl, fw)
            rest_z[o, k] = z
            if z == ems[k, 2] and z + h <= H and is_stable(C, xb, yb, bx, by, x, y, fl, fw, z):
                mask[o, k] = True
    return mask, rest_z
