"""Serial kernels of the LM's shape slack (:mod:`engine.solvers.lm.slack`): the rows' slack
columns and the pose columns as a dense block, from the kernels' rows.

Each is the numpy statement it replaced, operation for operation (the same products and sums in
the same order, no fused multiply-add), so the slack stage's normal equations are bit for bit
the same (tests/engine/solvers/lm/test_slack_kernels.py); they save the interpreter's dozens of
small array calls a stage evaluation (about 3 ms of a tracked frame's 2,700 rows).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def root_gradient(cols, J, root_loc, axes, out):
    """``out[i]`` (m, 3) = sum over the root translation DOFs a of row i's column ``root_loc[a]``
    (0 where the row has none) times ``axes[a]``: d r_i / d its vertex (world), the root's parent
    axes being orthonormal."""
    m, w = cols.shape
    for i in range(m):
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        for a in range(root_loc.shape[0]):
            s = 0.0
            for j in range(w):
                if cols[i, j] == root_loc[a]:
                    s = J[i, j]
            g0 = g0 + s * axes[a, 0]
            g1 = g1 + s * axes[a, 1]
            g2 = g2 + s * axes[a, 2]
        out[i, 0] = g0
        out[i, 1] = g1
        out[i, 2] = g2


@njit(cache=True)
def frame_moves(frames, ch_link, ch_param, ch_child, ch_parent, offset, out):
    """``out[link, k]`` (links, n, 3) = rotation of ``frames[parent]`` times ``offset[child]``
    for every (link, parameter, child, parent) of the chains, else 0: how each link's frame moves
    per length parameter."""
    out[:] = 0.0
    for e in range(ch_link.shape[0]):
        L, k, c, p = ch_link[e], ch_param[e], ch_child[e], ch_parent[e]
        for r in range(3):
            f = frames[p, r]
            out[L, k, r] = f[0] * offset[c, 0] + f[1] * offset[c, 1] + f[2] * offset[c, 2]


@njit(cache=True)
def slack_columns(frames, vidx, vlink, grad, T, v_lp, v_tp, v_len, v_th, out):
    """``out`` (m, n) = the slack columns of :meth:`~engine.solvers.lm.slack.ShapeSlack.columns`:
    per row, ``grad . T[vlink, k]`` for every parameter k, plus ``(grad R_link) . v_len`` at the
    vertex's length parameter and ``. v_th`` at its thickness parameter. The three-term dot
    products sum as numpy's ``einsum`` does them here, ``(x0 y0 + x2 y2) + x1 y1`` (its two-lane
    accumulation); the rotation into the link's frame as ``(x0 y0 + x1 y1) + x2 y2``."""
    m = vidx.shape[0]
    n = out.shape[1]
    for i in range(m):
        L = vlink[i]
        a0, a1, a2 = grad[i, 0], grad[i, 1], grad[i, 2]
        for k in range(n):
            out[i, k] = (a0 * T[L, k, 0] + a2 * T[L, k, 2]) + a1 * T[L, k, 1]
        v = vidx[i]
        lp, tp = v_lp[v], v_tp[v]
        if lp >= 0 or tp >= 0:
            gl0 = a0 * frames[L, 0, 0] + a1 * frames[L, 1, 0] + a2 * frames[L, 2, 0]
            gl1 = a0 * frames[L, 0, 1] + a1 * frames[L, 1, 1] + a2 * frames[L, 2, 1]
            gl2 = a0 * frames[L, 0, 2] + a1 * frames[L, 1, 2] + a2 * frames[L, 2, 2]
            if lp >= 0:
                out[i, lp] += (gl0 * v_len[v, 0] + gl2 * v_len[v, 2]) + gl1 * v_len[v, 1]
            if tp >= 0:
                out[i, tp] += (gl0 * v_th[v, 0] + gl2 * v_th[v, 2]) + gl1 * v_th[v, 1]


@njit(cache=True)
def dense_pose_columns(cols, J, P, out):
    """``out`` (m, P + 1) = the rows' sparse pose columns as a dense block: ``out[i, cols[i, j]]
    += J[i, j]``, a column -1 (none) into column P."""
    out[:] = 0.0
    m, w = cols.shape
    for i in range(m):
        for j in range(w):
            c = cols[i, j]
            out[i, P if c < 0 else c] += J[i, j]


@njit(cache=True)
def shift_frames(frames, parents, len_param, offset, theta, out):
    """``out`` = ``frames`` with every link's origin moved by its ancestors' lengths: ``move[i] =
    move[parent] + theta[k] (R_parent offset[i])`` for the parent's length parameter k (when it
    has one and ``theta[k]`` is not 0), links in order (parents first)."""
    nl = frames.shape[0]
    out[:] = frames
    move = np.zeros((nl, 3))
    for i in range(nl):
        p = parents[i]
        if p < 0:
            continue
        for r in range(3):
            move[i, r] = move[p, r]
        k = len_param[p]
        if k >= 0 and theta[k] != 0.0:
            t = theta[k]
            for r in range(3):
                f = frames[p, r]
                move[i, r] += t * (f[0] * offset[i, 0] + f[1] * offset[i, 1] + f[2] * offset[i, 2])
    for i in range(nl):
        for r in range(3):
            out[i, r, 3] += move[i, r]
