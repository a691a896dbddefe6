"""The engine's one containment test: is a world point (mm) in an occupied cell of a dense grid.

Owns the rule that :meth:`engine.voxels.hull.Hull.contains`, the distance queries of
:mod:`engine.voxels.edt` and the solvers share. The grid is :meth:`Hull.occupancy_grid`: cells
indexed ``[x, y, z]``, min corner ``g0`` (3,) float64 mm, edge ``h`` mm; cell ``(x, y, z)`` is
the half-open cube ``g0 + h * ([x, x + 1) x [y, y + 1) x [z, z + 1))``. A point is inside when
its cell ``floor((p - g0) / h)`` (divided by ``h``, never multiplied by ``1 / h``, which rounds
differently on cell faces) lies in the grid and ``occ`` is non-zero there. A point outside the
grid, or with a NaN coordinate, is outside.

Speed, same answer: :func:`cell_floor` first multiplies by ``inv = 1 / h`` (a division costs
several multiplications) and divides only when the product lies within ``8 u |y|`` of an integer
(u = 2^-53): the product is within ``3 u |y|`` of the true quotient and the rounded quotient
within ``u |y|`` of it, so away from an integer both have the same floor, and ``y - floor(y)``
and ``floor(y) + 1 - y`` are exact. Measured 2.5x faster on 4,820 hand vertices (issue 15:
:func:`contains_serial` 74 -> 30 us).

Kernels (``@njit(cache=True)``): :func:`point_in_grid` for one point (inside other kernels'
loops), :func:`contains_serial` and :func:`contains_parallel` for (n, 3) points (serial for the
solvers' few thousand points per call, where a thread pool costs more than the work). Callers
validate (finite (n, 3) float64, contiguous). As for every kernel imported by another module:
numba's cache of a caller does not notice edits to this file (see :mod:`engine.cameras.projection`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange


@njit(cache=True, inline="always")
def cell_floor(d, h, inv):
    """``floor(d / h)`` exactly, for ``inv = 1 / h`` (module doc: multiply, divide near integers)."""
    y = d * inv
    f = np.floor(y)
    tol = 8.9e-16 * abs(y)
    if y - f > tol and f + 1.0 - y > tol:
        return f
    return np.floor(d / h)


@njit(cache=True, inline="always")
def point_in_cells(px, py, pz, g0, h, inv, occ):
    """:func:`point_in_grid` with ``inv = 1 / h`` given (hoisted out of a caller's loop)."""
    gx = cell_floor(px - g0[0], h, inv)
    gy = cell_floor(py - g0[1], h, inv)
    gz = cell_floor(pz - g0[2], h, inv)
    inside = False
    if 0.0 <= gx < occ.shape[0] and 0.0 <= gy < occ.shape[1] and 0.0 <= gz < occ.shape[2]:
        inside = occ[int(gx), int(gy), int(gz)] != 0
    return inside


@njit(cache=True)
def point_in_grid(px, py, pz, g0, h, occ):
    """Whether the point (px, py, pz) mm lies in an occupied cell.

    g0 : (3,) float64, mm ; h : float, mm ; occ : (nx, ny, nz) uint8, non-zero = occupied."""
    return point_in_cells(px, py, pz, g0, h, 1.0 / h, occ)


@njit(cache=True)
def contains_serial(points, g0, h, occ, out):
    """Grid membership of (n, 3) float64 points -> out (n,) bool, one thread."""
    inv = 1.0 / h
    nx, ny, nz = occ.shape
    for i in range(points.shape[0]):  # point_in_cells written out, the shape hoisted: 2.5x faster
        gx = cell_floor(points[i, 0] - g0[0], h, inv)
        gy = cell_floor(points[i, 1] - g0[1], h, inv)
        gz = cell_floor(points[i, 2] - g0[2], h, inv)
        inside = False
        if 0.0 <= gx < nx and 0.0 <= gy < ny and 0.0 <= gz < nz:
            inside = occ[int(gx), int(gy), int(gz)] != 0
        out[i] = inside


@njit(parallel=True, cache=True)
def contains_parallel(points, g0, h, occ, out):
    """Grid membership of (n, 3) float64 points -> out (n,) bool, over all threads."""
    inv = 1.0 / h
    nx, ny, nz = occ.shape
    for i in prange(points.shape[0]):  # point_in_cells written out, the shape hoisted: 2.5x faster
        gx = cell_floor(points[i, 0] - g0[0], h, inv)
        gy = cell_floor(points[i, 1] - g0[1], h, inv)
        gz = cell_floor(points[i, 2] - g0[2], h, inv)
        inside = False
        if 0.0 <= gx < nx and 0.0 <= gy < ny and 0.0 <= gz < nz:
            inside = occ[int(gx), int(gy), int(gz)] != 0
        out[i] = inside
