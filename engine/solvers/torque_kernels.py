"""Numba kernels of the paper's torque fit (:mod:`engine.solvers.torque`): the per-joint torques from
the circle probes around each vertex, and the windowed nearest-voxel search of the global stage.

Units: world mm; the hull's dense grid is ``(g0, h, occ)`` (origin mm, voxel edge mm, occupancy),
and inside means :func:`engine.voxels.contain.point_in_grid` (the engine's one containment test).
A kernel and the jitted helpers it calls stay in this file (numba's cache sees only the caller's
file; the shared containment kernel is the documented exception).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..voxels.contain import cell_floor

RUNNING, AT_LIMIT, OSCILLATION = 0, 1, 2
#: Half-width (cells) of the window searched for a vertex's nearest occupied voxel before the
#: exact distance field is consulted: vertices in the global stage are mostly just outside.
WINDOW_CELLS = 4
_REASONS = {RUNNING: "running", AT_LIMIT: "limit", OSCILLATION: "oscillation"}


@njit(cache=True)
def _nearest_in_window(points, g0, h, occ, radius, near, found):
    """Closest point of the nearest occupied voxel cube within ``radius`` cells of each point
    (exact in that window); ``found[i]`` False where the window holds none (the caller falls
    back to the exact distance field). The window is centred on the point's cell by the rule of
    :func:`engine.voxels.contain.point_in_grid`, ``floor((p - g0) / h)``."""
    nx, ny, nz = occ.shape
    for i in range(points.shape[0]):
        px = points[i, 0]
        py = points[i, 1]
        pz = points[i, 2]
        cx = int(np.floor((px - g0[0]) / h))
        cy = int(np.floor((py - g0[1]) / h))
        cz = int(np.floor((pz - g0[2]) / h))
        best = np.inf
        found[i] = False
        for x in range(max(cx - radius, 0), min(cx + radius + 1, nx)):
            qx = min(max(px, g0[0] + x * h), g0[0] + (x + 1) * h)
            for y in range(max(cy - radius, 0), min(cy + radius + 1, ny)):
                qy = min(max(py, g0[1] + y * h), g0[1] + (y + 1) * h)
                for z in range(max(cz - radius, 0), min(cz + radius + 1, nz)):
                    if occ[x, y, z] == 0:
                        continue
                    qz = min(max(pz, g0[2] + z * h), g0[2] + (z + 1) * h)
                    d = (qx - px) ** 2 + (qy - py) ** 2 + (qz - pz) ** 2
                    if d < best:
                        best = d
                        near[i, 0] = qx
                        near[i, 1] = qy
                        near[i, 2] = qz
                        found[i] = True


@njit(cache=True)
def _joint_torques(
    verts,
    vlink,
    outside_idx,
    dof_link,
    axes,
    pivots,
    active,
    descendant,
    up_rad,
    down_rad,
    probe_rad,
    cos_m,
    sin_m,
    g0,
    h,
    occ,
    out,
):
    """Per DOF: sum over related outside vertices of (v - p) x f . a, with f the unit force
    perpendicular to the joint axis, tangent to the vertex's circle about the axis, pointing the
    way along that circle in which the vertex reaches the voxel model first (searched in steps
    of ``probe_rad`` within the DOF's remaining range). |(v - p) x f . a| = the vertex's
    distance from the axis; a vertex that meets no voxel either way contributes nothing."""
    # the probes' containment is point_in_grid written out (its reciprocal and the grid's shape
    # hoisted, cell_floor's exact floor): 2.5x faster than the call, the same answers
    inv = 1.0 / h
    nx, ny, nz = occ.shape
    for k in range(dof_link.shape[0]):
        out[k] = 0.0
        if not active[k]:
            continue
        L = dof_link[k]
        a0 = axes[k, 0]
        a1 = axes[k, 1]
        a2 = axes[k, 2]
        n_up = min(int(up_rad[k] / probe_rad), cos_m.shape[0] - 1)
        n_down = min(int(down_rad[k] / probe_rad), cos_m.shape[0] - 1)
        n = max(n_up, n_down)
        s = 0.0
        for v in outside_idx:
            if not descendant[L, vlink[v]]:
                continue
            r0 = verts[v, 0] - pivots[k, 0]
            r1 = verts[v, 1] - pivots[k, 1]
            r2 = verts[v, 2] - pivots[k, 2]
            ra = r0 * a0 + r1 * a1 + r2 * a2
            c0 = pivots[k, 0] + ra * a0
            c1 = pivots[k, 1] + ra * a1
            c2 = pivots[k, 2] + ra * a2
            u0 = r0 - ra * a0
            u1 = r1 - ra * a1
            u2 = r2 - ra * a2
            rho = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            if rho < 1e-9:
                continue
            w0 = a1 * u2 - a2 * u1  # a x u: the direction of motion for a positive step
            w1 = a2 * u0 - a0 * u2
            w2 = a0 * u1 - a1 * u0
            for m in range(1, n + 1):
                cs = cos_m[m]  # cos / sin of m probe steps, tabulated by the caller
                sn = sin_m[m]
                if m <= n_up:
                    gx = cell_floor((c0 + cs * u0 + sn * w0) - g0[0], h, inv)
                    gy = cell_floor((c1 + cs * u1 + sn * w1) - g0[1], h, inv)
                    gz = cell_floor((c2 + cs * u2 + sn * w2) - g0[2], h, inv)
                    if 0.0 <= gx < nx and 0.0 <= gy < ny and 0.0 <= gz < nz:
                        if occ[int(gx), int(gy), int(gz)] != 0:
                            s += rho
                            break
                if m <= n_down:
                    gx = cell_floor((c0 + cs * u0 - sn * w0) - g0[0], h, inv)
                    gy = cell_floor((c1 + cs * u1 - sn * w1) - g0[1], h, inv)
                    gz = cell_floor((c2 + cs * u2 - sn * w2) - g0[2], h, inv)
                    if 0.0 <= gx < nx and 0.0 <= gy < ny and 0.0 <= gz < nz:
                        if occ[int(gx), int(gy), int(gz)] != 0:
                            s -= rho
                            break
        out[k] = s
