"""Numba kernels of the octree's bookkeeping between carving levels and after the last one.

Owns no policy (:mod:`engine.voxels.carve` documents the octree and calls these): the split of
a level's partial nodes into the next level's children, the per-level state counts, and the
assembly of the finest-level voxels from the kept nodes of every level. Indices only (ijk int32
at a node's own level), no units. Serial on purpose: these are memory-bound passes of a few
microseconds to a millisecond, less than a parallel launch costs on shared cores.
"""

from __future__ import annotations

import numpy as np
from numba import njit

EMPTY, FULL, PARTIAL = 0, 1, 2  # as engine.hull (kept literal here: numba globals are frozen)


@njit(cache=True)
def next_level(ijk, state, views, first, child):
    """Split the partial nodes of a level.

    Parameters
    ----------
    ijk : (n, 3) int32 ; state : (n,) int8 ; views : (n,) int64
        The level's nodes, their states and views still partial.
    first : int
        Global index of the next level's first node.
    child : (n,) int32, out
        ``first + 8 * rank`` for the rank-th partial node (its first child), -1 otherwise.

    Returns
    -------
    parents (p, 3) int32, pviews (p,) int64 : the partial nodes in node order and their views;
    children (8 p, 3) int32 : child k = a + 2 b + 4 c of parent p at ``8 p + k`` is
    ``2 parents[p] + (a, b, c)``.
    """
    n = ijk.shape[0]
    npart = 0
    for q in range(n):
        if state[q] == PARTIAL:
            npart += 1
    parents = np.empty((npart, 3), np.int32)
    pviews = np.empty(npart, np.int64)
    children = np.empty((8 * npart, 3), np.int32)
    m = 0
    for q in range(n):
        if state[q] != PARTIAL:
            child[q] = -1
            continue
        child[q] = first + 8 * m
        i = ijk[q, 0]
        j = ijk[q, 1]
        k = ijk[q, 2]
        parents[m, 0] = i
        parents[m, 1] = j
        parents[m, 2] = k
        pviews[m] = views[q]
        for s in range(8):
            children[8 * m + s, 0] = 2 * i + (s & 1)
            children[8 * m + s, 1] = 2 * j + ((s >> 1) & 1)
            children[8 * m + s, 2] = 2 * k + ((s >> 2) & 1)
        m += 1
    return parents, pviews, children


@njit(cache=True)
def count_states(state, ntests):
    """(empty, full, partial, node-view tests) of one level: counts of ``state`` (n,) int8 and
    the sum of ``ntests`` (n,) int32."""
    ne = 0
    nf = 0
    npart = 0
    t = 0
    for q in range(state.shape[0]):
        s = state[q]
        if s == EMPTY:
            ne += 1
        elif s == FULL:
            nf += 1
        else:
            npart += 1
        t += ntests[q]
    return ne, nf, npart, t


@njit(cache=True)
def assemble_voxels(node_ijk, node_state, level_start, keep_partial):
    """Finest-level voxels (N, 3) int32 of the kept nodes: every FULL node of every level
    expanded to its ``8^(L - l)`` voxels, and the finest level's PARTIAL nodes when
    ``keep_partial``; level by level, each node's voxels in (i, j, k) order, k fastest."""
    finest = level_start.shape[0] - 2
    total = 0
    for lev in range(finest + 1):
        s = 1 << (finest - lev)
        for q in range(level_start[lev], level_start[lev + 1]):
            st = node_state[q]
            if st == FULL or (keep_partial and lev == finest and st == PARTIAL):
                total += s * s * s
    out = np.empty((total, 3), np.int32)
    o = 0
    for lev in range(finest + 1):
        s = 1 << (finest - lev)
        for q in range(level_start[lev], level_start[lev + 1]):
            st = node_state[q]
            if not (st == FULL or (keep_partial and lev == finest and st == PARTIAL)):
                continue
            i0 = node_ijk[q, 0] * s
            j0 = node_ijk[q, 1] * s
            k0 = node_ijk[q, 2] * s
            for a in range(s):
                for b in range(s):
                    for c in range(s):
                        out[o, 0] = i0 + a
                        out[o, 1] = j0 + b
                        out[o, 2] = k0 + c
                        o += 1
    return out


@njit(cache=True)
def ijk_range(ijk):
    """(lo (3,) int64, hi (3,) int64): the per-axis minimum and maximum of the (n >= 1, 3) voxel
    indices, in one pass over the rows (numpy's reduction along the short axis is many times
    slower)."""
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    for a in range(3):
        lo[a] = ijk[0, a]
        hi[a] = ijk[0, a]
    for q in range(1, ijk.shape[0]):
        for a in range(3):
            v = ijk[q, a]
            if v < lo[a]:
                lo[a] = v
            if v > hi[a]:
                hi[a] = v
    return lo, hi


@njit(cache=True)
def occupancy(ijk, lo, shape0, shape1, shape2):
    """(shape0, shape1, shape2) uint8 grid, 1 at every voxel ``ijk - lo`` (all inside), else 0."""
    occ = np.zeros((shape0, shape1, shape2), np.uint8)
    for q in range(ijk.shape[0]):
        occ[ijk[q, 0] - lo[0], ijk[q, 1] - lo[1], ijk[q, 2] - lo[2]] = 1
    return occ
