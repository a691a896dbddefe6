"""Small serial kernels of the LM job (engine/solvers/lm/fit.py): the step's linear solve, the
hull's extent and centroid in one pass, the inverse of an affine 4x4.

Unitless (the normal equations of the parameter columns); calls no jitted helper. The hull
membership behind the result's bookkeeping is the engine's one containment test,
:func:`engine.voxels.contain.contains_serial`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def solve_spd(A, b, out):
    """Solve ``A x = b`` for a symmetric positive definite (n, n) A by Cholesky (serial, no BLAS
    threads: at n = 32 a thread pool costs more than the work). Returns False if A is not SPD."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            acc = A[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if acc <= 0.0:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    y = np.zeros(n)
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * y[k]
        y[i] = acc / L[i, i]
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * out[k]
        out[i] = acc / L[i, i]
    return True


@njit(cache=True)
def ijk_extent(ijk, lo, hi, total):
    """One pass over (n, 3) int voxel indices: per axis their min ``lo`` (3,), max ``hi`` (3,) and
    sum ``total`` (3,) float64 (exact for any hull: integers below 2^53). ``n`` must be > 0.
    Replaces three numpy reductions along the short axis of an (n, 3) array, which are strided
    and cost milliseconds on a fine hull."""
    for a in range(3):
        lo[a] = ijk[0, a]
        hi[a] = ijk[0, a]
        total[a] = 0.0
    s0 = 0
    s1 = 0
    s2 = 0
    for i in range(ijk.shape[0]):
        x = ijk[i, 0]
        y = ijk[i, 1]
        z = ijk[i, 2]
        lo[0] = min(lo[0], x)
        hi[0] = max(hi[0], x)
        lo[1] = min(lo[1], y)
        hi[1] = max(hi[1], y)
        lo[2] = min(lo[2], z)
        hi[2] = max(hi[2], z)
        s0 += x
        s1 += y
        s2 += z
    total[0] = s0
    total[1] = s1
    total[2] = s2


@njit(cache=True)
def inverse_affine(M, out):
    """``out`` = the inverse of a (4, 4) affine ``M`` (last row 0 0 0 1, invertible 3x3 part) by
    the adjugate: a LAPACK call for a 4x4 costs more in dispatch than this does in arithmetic."""
    a, b, c = M[0, 0], M[0, 1], M[0, 2]
    d, e, f = M[1, 0], M[1, 1], M[1, 2]
    g, h, k = M[2, 0], M[2, 1], M[2, 2]
    A = e * k - f * h
    B = f * g - d * k
    Cc = d * h - e * g
    det = a * A + b * B + c * Cc
    inv = 1.0 / det
    out[0, 0] = A * inv
    out[0, 1] = (c * h - b * k) * inv
    out[0, 2] = (b * f - c * e) * inv
    out[1, 0] = B * inv
    out[1, 1] = (a * k - c * g) * inv
    out[1, 2] = (c * d - a * f) * inv
    out[2, 0] = Cc * inv
    out[2, 1] = (b * g - a * h) * inv
    out[2, 2] = (a * e - b * d) * inv
    for i in range(3):
        out[i, 3] = -(out[i, 0] * M[0, 3] + out[i, 1] * M[1, 3] + out[i, 2] * M[2, 3])
        out[3, i] = 0.0
    out[3, 3] = 1.0
