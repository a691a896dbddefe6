"""Numba kernels of the paper's torque fit (:mod:`engine.solvers.torque`): the per-joint torques from
the circle probes around each vertex, the windowed nearest-voxel search of the global stage, the
DOF steps (:func:`apply_steps`) and the compiled iteration (:func:`torque_iteration`: the finger
stage and the model's evaluation at the new pose, everything of an iteration but the global stage
and the history, in one call; bit-identical to the Python it replaced, which
``tests/helpers/torque_reference.py`` keeps as the tests' reference).

Units: world mm; the hull's dense grid is ``(g0, h, occ)`` (origin mm, voxel edge mm, occupancy),
and inside means :func:`engine.voxels.contain.point_in_grid` (the engine's one containment test).
A kernel and the jitted helpers it calls stay in this file (numba's cache sees only the caller's
file), with two documented exceptions: the shared containment kernel and the forward kinematics
(:mod:`engine.model.kinematics`' forward, DOF-axis and vertex-posing kernels, which the iteration
calls so that its pose is the one :func:`~engine.model.kinematics.forward_nb` gives). After an
edit of either file this file's cache is stale until its ``__pycache__`` entries are deleted.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..model.kinematics import _dof_axes_kernel, _forward_kernel, _pose_points_kernel
from ..voxels.contain import cell_floor, contains_serial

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


@njit(cache=True)
def apply_steps(
    active, torque, q, state, last_sign, reversals, step_size, dof_min, dof_max, adaptive, min_step
):
    """Step every active DOF with a torque by its sign (``q``, ``state``, ``last_sign``,
    ``reversals`` and ``step_size`` updated in place); returns whether a DOF moved.

    A reversal of the torque's sign counts; with ``adaptive`` it halves the step (the DOF stops,
    OSCILLATION, once the step is below ``min_step``), else the second reversal in a row stops
    it. A step that reaches a limit is clamped there and stops the DOF (AT_LIMIT)."""
    moved = False
    for k in range(q.shape[0]):
        if not active[k] or torque[k] == 0.0:
            continue
        s = 1.0 if torque[k] > 0 else -1.0
        if last_sign[k] != 0 and s != last_sign[k]:
            reversals[k] += 1
            if adaptive:
                step_size[k] *= 0.5
                if step_size[k] < min_step:
                    state[k] = OSCILLATION
            elif reversals[k] >= 2:
                state[k] = OSCILLATION
        elif last_sign[k] != 0:
            reversals[k] = 0
        last_sign[k] = s
        if state[k] != RUNNING:
            continue
        new = q[k] + s * step_size[k]
        lo = dof_min[k]
        hi = dof_max[k]
        if new <= lo or new >= hi:
            # min(max(new, lo), hi) with Python's tie rule (the first argument wins a tie)
            new = lo if lo > new else new
            new = hi if hi < new else new
            state[k] = AT_LIMIT
        if new != q[k]:
            moved = True
        q[k] = new
    return moved


@njit(cache=True)
def _finger_step(
    rig_args,
    dof_min,
    dof_max,
    base,
    vlink,
    descendant,
    finger,
    chains,
    chain_len,
    grid,
    probes,
    options,
    q,
    state,
    last_sign,
    reversals,
    step_size,
    focus,
    sweep,
    frames,
    verts,
    inside,
):
    """The finger stage of one iteration (torques of the focused DOFs, their steps, the focus and
    sweep bookkeeping): :meth:`engine.solvers.torque.TorqueFit.step`'s rules, in place."""
    dof_link = rig_args[3]
    g0, h, occ = grid
    probe_rad, reach, cos_m, sin_m = probes
    adaptive, min_step, max_sweeps, focused = options
    d = q.shape[0]
    active = np.zeros(d, np.bool_)
    if focused:
        for c in range(chains.shape[0]):
            if focus[c] < chain_len[c]:
                k = chains[c, focus[c]]
                active[k] = finger[k] and state[k] == RUNNING
    else:
        for k in range(d):
            active[k] = finger[k] and state[k] == RUNNING
    torque = np.zeros(d)
    n_out = 0
    for v in range(inside.shape[0]):
        if not inside[v]:
            n_out += 1
    if n_out > 0 and active.any():  # else no vertex, or no DOF, to feel a torque
        outside_idx = np.empty(n_out, np.int64)
        n_out = 0
        for v in range(inside.shape[0]):
            if not inside[v]:
                outside_idx[n_out] = v
                n_out += 1
        axes = np.empty((d, 3))
        pivots = np.empty((d, 3))
        _dof_axes_kernel(*rig_args, q, base, frames, axes, pivots)
        up = np.empty(d)
        down = np.empty(d)
        for k in range(d):
            x = (dof_max[k] - q[k]) * (np.pi / 180.0)  # np.minimum(np.radians(...), reach)
            up[k] = x if x < reach else reach
            x = (q[k] - dof_min[k]) * (np.pi / 180.0)
            down[k] = x if x < reach else reach
        _joint_torques(
            verts,
            vlink,
            outside_idx,
            dof_link,
            axes,
            pivots,
            active,
            descendant,
            up,
            down,
            probe_rad,
            cos_m,
            sin_m,
            g0,
            h,
            occ,
            torque,
        )
    moved = apply_steps(
        active, torque, q, state, last_sign, reversals, step_size, dof_min, dof_max, adaptive, min_step
    )
    if not focused:
        return moved
    if moved:
        sweep[1] = 1
    # the focused DOF of a digit is done when it stopped or feels no torque
    over = True
    for c in range(chains.shape[0]):
        if focus[c] < chain_len[c]:
            k = chains[c, focus[c]]
            if state[k] != RUNNING or torque[k] == 0.0:
                focus[c] += 1
                moved = True  # the next DOF of the chain gets its turn
        if focus[c] < chain_len[c]:
            over = False
    if over:
        # a sweep down every chain is over: sweep again while the last one moved anything
        sweep[0] += 1
        if sweep[1] != 0 and sweep[0] < max_sweeps:
            for c in range(focus.shape[0]):  # (loops, not slice assignments: those compile 2 s longer)
                focus[c] = 0
            for k in range(d):
                if finger[k]:
                    state[k] = RUNNING
                    last_sign[k] = 0.0
                    reversals[k] = 0
            sweep[1] = 0
            moved = True
        else:
            moved = False
    return moved


@njit(cache=True)
def torque_iteration(
    rig_args,
    dof_min,
    dof_max,
    base,
    local,
    vlink,
    descendant,
    finger,
    chains,
    chain_len,
    grid,
    probes,
    options,
    q,
    q_eval,
    state,
    last_sign,
    reversals,
    step_size,
    focus,
    sweep,
    frames,
    verts,
    inside,
    fingers,
    inside_out,
):
    """The compiled part of one torque iteration: the finger stage (if ``fingers``), then, if
    the pose changed since ``q_eval``, the model's evaluation at it.

    Parameters (world mm, degrees; the rig's arrays as :func:`engine.model.kinematics.kernel_args`)
    ----------
    rig_args : tuple of the rig's 7 kernel arrays ; dof_min, dof_max : (d,) float64
    base : (4, 4) float64 ; local : (v, 3) float64 the surface's vertices in their links' frames
    vlink : (v,) int64 ; descendant : (n, n) bool
    finger : (d,) bool the finger DOFs ; chains : (c, m) int64 each digit's DOFs, proximal first,
        padded ; chain_len : (c,) int64
    grid : (g0, h, occ) the hull's dense grid ; probes : (probe_rad, reach_rad, cos_m, sin_m)
    options : (adaptive, min_step_deg, max_sweeps, focused)
    q, q_eval : (d,) float64 the pose and the pose ``frames, verts, inside`` were evaluated at
    state, reversals : (d,) int64 ; last_sign, step_size : (d,) float64
    focus : (c,) int64 each digit's focused position ; sweep : (2,) int64 sweeps done, whether
        the current one moved anything
    frames : (n, 4, 4) ; verts : (v, 3) ; inside : (v,) bool - the model at ``q_eval``
    inside_out : (v,) bool, written when the pose changed (``inside`` is never written)

    Everything but ``inside`` is updated in place (``frames`` and ``verts`` to the new pose).
    Returns (moved, changed): whether the finger stage moved or its focus or sweep advanced, and
    whether the pose changed (then ``q_eval = q`` and the model was evaluated into ``frames``,
    ``verts``, ``inside_out``; the arm cut is the caller's)."""
    moved = False
    if fingers:
        moved = _finger_step(
            rig_args,
            dof_min,
            dof_max,
            base,
            vlink,
            descendant,
            finger,
            chains,
            chain_len,
            grid,
            probes,
            options,
            q,
            state,
            last_sign,
            reversals,
            step_size,
            focus,
            sweep,
            frames,
            verts,
            inside,
        )
    changed = False
    for k in range(q.shape[0]):
        if q[k] != q_eval[k]:
            changed = True
    if changed:
        for k in range(q.shape[0]):
            q_eval[k] = q[k]
        _forward_kernel(*rig_args, q, base, frames)
        _pose_points_kernel(frames, local, vlink, verts)
        g0, h, occ = grid
        contains_serial(verts, g0, h, occ, inside_out)
    return moved, changed
