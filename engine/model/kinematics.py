"""Forward kinematics of a :class:`~engine.rig.Rig`: link frames from a pose, numpy and numba.

Frames are 4x4 homogeneous matrices in millimetres. A link's posed frame is
``M[i] = M[parent] @ rest_rel[i] @ T(loc_i) @ R_i`` where ``R_i`` is the Blender Euler rotation of
the link's rotation DOFs (mode "ABC": ``R_C @ R_B @ R_A``) - exactly how Blender evaluates a pose
bone (``matrix_basis = Loc @ Rot``), so the engine and the add-on agree to float precision.
``base`` (the armature object's matrix in mm) premultiplies the root.

numba's cache and this module: :mod:`engine.solvers.torque_kernels` calls the kernels here from
its compiled iteration, and numba checks only the caller's file for changes, so after an edit of
this file that cache is stale until its ``__pycache__`` entries are deleted.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..errors import PoseError
from .rig import KIND_LOCATION, Rig


def axis_rotation(axis: int, angle_rad: float) -> np.ndarray:
    """(3, 3) rotation by ``angle_rad`` about coordinate axis 0, 1 or 2 (right-handed)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    r = np.eye(3)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r[i, i] = c
    r[i, j] = -s
    r[j, i] = s
    r[j, j] = c
    return r


def euler_matrix(angles_rad, order) -> np.ndarray:
    """Blender Euler -> (3, 3): ``angles_rad[k]`` about axis k, applied in ``order`` (e.g. (0, 1, 2))."""
    r = np.eye(3)
    for ax in order:
        r = axis_rotation(ax, angles_rad[ax]) @ r
    return r


def link_basis(rig: Rig, q: np.ndarray):
    """Per-link Euler angles (n, 3) rad and locations (n, 3) mm from a pose vector (d,)."""
    n = rig.n_links
    euler = np.zeros((n, 3))
    loc = np.zeros((n, 3))
    val = rig.dof_sign * np.asarray(q, dtype=np.float64)
    rot = rig.dof_kind != KIND_LOCATION
    np.add.at(euler, (rig.dof_link[rot], rig.dof_axis[rot]), np.deg2rad(val[rot]))
    np.add.at(loc, (rig.dof_link[~rot], rig.dof_axis[~rot]), val[~rot])
    return euler, loc


def forward(rig: Rig, q, base=None) -> np.ndarray:
    """Posed link frames.

    Parameters
    ----------
    rig : Rig
    q : (d,) float64
        Pose vector (degrees / millimetres).
    base : (4, 4) float64, optional
        Transform of the rig frame in the world (mm); identity by default.

    Returns
    -------
    (n, 4, 4) float64 : link frames in the world, mm.
    """
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (rig.n_dofs,):
        raise PoseError(f"pose vector has shape {q.shape}; expected ({rig.n_dofs},)")
    euler, loc = link_basis(rig, q)
    out = np.empty((rig.n_links, 4, 4))
    b = np.eye(4) if base is None else np.asarray(base, dtype=np.float64)
    for i in range(rig.n_links):
        basis = np.eye(4)
        basis[:3, :3] = euler_matrix(euler[i], rig.euler_order[i])
        basis[:3, 3] = loc[i]
        p = rig.parents[i]
        parent = b if p < 0 else out[p]
        out[i] = parent @ rig.rest_rel[i] @ basis
    return out


# ---------------------------------------------------------------------------------------------
# numba


def kernel_args(rig: Rig):
    """The rig's arrays in the fixed dtypes the numba kernels take (contiguous, read-only ok)."""
    return (
        np.ascontiguousarray(rig.parents, np.int64),
        np.ascontiguousarray(rig.rest_rel, np.float64),
        np.ascontiguousarray(rig.euler_order, np.int64),
        np.ascontiguousarray(rig.dof_link, np.int64),
        np.ascontiguousarray(rig.dof_kind, np.int64),
        np.ascontiguousarray(rig.dof_axis, np.int64),
        np.ascontiguousarray(rig.dof_sign, np.float64),
    )


@njit(cache=True)
def _forward_kernel(parents, rest_rel, euler_order, dof_link, dof_kind, dof_axis, dof_sign, q, base, out):
    n = parents.shape[0]
    euler = np.zeros((n, 3))
    loc = np.zeros((n, 3))
    for k in range(q.shape[0]):
        v = dof_sign[k] * q[k]
        if dof_kind[k] == 1:
            loc[dof_link[k], dof_axis[k]] += v
        else:
            euler[dof_link[k], dof_axis[k]] += v * (np.pi / 180.0)
    basis = np.empty((4, 4))
    tmp = np.empty((4, 4))
    rot = np.empty((3, 3))
    step = np.empty((3, 3))
    for i in range(n):
        # Euler rotation in the link's order: rot = R_last @ ... @ R_first
        for a in range(3):
            for b in range(3):
                rot[a, b] = 1.0 if a == b else 0.0
        for m in range(3):
            ax = euler_order[i, m]
            c = np.cos(euler[i, ax])
            s = np.sin(euler[i, ax])
            ii = (ax + 1) % 3
            jj = (ax + 2) % 3
            # step = R_ax @ rot, touching only rows ii and jj
            for b in range(3):
                step[ax, b] = rot[ax, b]
                step[ii, b] = c * rot[ii, b] - s * rot[jj, b]
                step[jj, b] = s * rot[ii, b] + c * rot[jj, b]
            for a in range(3):
                for b in range(3):
                    rot[a, b] = step[a, b]
        for a in range(4):
            for b in range(4):
                basis[a, b] = 0.0
        for a in range(3):
            for b in range(3):
                basis[a, b] = rot[a, b]
            basis[a, 3] = loc[i, a]
        basis[3, 3] = 1.0
        p = parents[i]
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for k in range(4):
                    acc += (base[a, k] if p < 0 else out[p, a, k]) * rest_rel[i, k, b]
                tmp[a, b] = acc
        for a in range(4):
            for b in range(4):
                acc = 0.0
                for k in range(4):
                    acc += tmp[a, k] * basis[k, b]
                out[i, a, b] = acc


def forward_nb(rig: Rig, q, base=None) -> np.ndarray:
    """Numba twin of :func:`forward` (same arguments, same result to float rounding)."""
    q = np.ascontiguousarray(q, dtype=np.float64)
    if q.shape != (rig.n_dofs,):
        raise PoseError(f"pose vector has shape {q.shape}; expected ({rig.n_dofs},)")
    b = np.eye(4) if base is None else np.ascontiguousarray(base, dtype=np.float64)
    out = np.empty((rig.n_links, 4, 4))
    _forward_kernel(*kernel_args(rig), q, b, out)
    return out


@njit(cache=True)
def _dof_axes_kernel(
    parents, rest_rel, euler_order, dof_link, dof_kind, dof_axis, dof_sign, q, base, frames, axes, pivots
):
    n = parents.shape[0]
    euler = np.zeros((n, 3))
    for k in range(q.shape[0]):
        if dof_kind[k] != 1:
            euler[dof_link[k], dof_axis[k]] += dof_sign[k] * q[k] * (np.pi / 180.0)
    pre = np.empty((3, 3))
    r = np.empty((3, 3))
    tmp = np.empty((3, 3))
    for k in range(q.shape[0]):
        i = dof_link[k]
        ax = dof_axis[k]
        p = parents[i]
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for m in range(3):
                    acc += (base[a, m] if p < 0 else frames[p, a, m]) * rest_rel[i, m, b]
                pre[a, b] = acc
            pivots[k, a] = frames[i, a, 3]
        if dof_kind[k] == 1:
            for a in range(3):
                axes[k, a] = pre[a, ax] * dof_sign[k]
            continue
        for a in range(3):
            for b in range(3):
                r[a, b] = pre[a, b]
        pos = 0
        for m in range(3):
            if euler_order[i, m] == ax:
                pos = m
        # r = pre @ R_(last) @ ... @ R_(pos+1): apply the later rotations outermost first
        for m in range(2, pos, -1):
            later = euler_order[i, m]
            c = np.cos(euler[i, later])
            s = np.sin(euler[i, later])
            ii = (later + 1) % 3
            jj = (later + 2) % 3
            for a in range(3):
                for b in range(3):
                    tmp[a, b] = r[a, b]
            for a in range(3):
                r[a, ii] = c * tmp[a, ii] + s * tmp[a, jj]
                r[a, jj] = -s * tmp[a, ii] + c * tmp[a, jj]
        for a in range(3):
            axes[k, a] = r[a, ax] * dof_sign[k]


def dof_axes_nb(rig: Rig, q, frames, base=None):
    """World axis and pivot of every DOF at pose ``q`` (frames from :func:`forward_nb`).

    A rotation DOF turns the link about ``axes[k]`` through ``pivots[k]`` (the link's head):
    for Euler order (A, B, C), ``R = R_C R_B R_A``, so the axis of A is the posed frame's own
    axis, that of C the unrotated one. A location DOF moves along ``axes[k]``. Both include
    ``dof_sign``, so d(point)/d(q_k) = axes[k] x (point - pivots[k]) per radian for rotations.
    (Its slow twin is ``tests/helpers/reference.py::dof_axes_reference``.)

    Returns
    -------
    axes : (d, 3) float64 unit vectors ; pivots : (d, 3) float64 mm
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    b = np.eye(4) if base is None else np.ascontiguousarray(base, dtype=np.float64)
    axes = np.empty((rig.n_dofs, 3))
    pivots = np.empty((rig.n_dofs, 3))
    _dof_axes_kernel(*kernel_args(rig), q, b, np.ascontiguousarray(frames), axes, pivots)
    return axes, pivots


@njit(cache=True)
def _pose_points_kernel(frames, local, link, out):
    for v in range(local.shape[0]):
        f = frames[link[v]]
        x = local[v, 0]
        y = local[v, 1]
        z = local[v, 2]
        for a in range(3):
            out[v, a] = f[a, 0] * x + f[a, 1] * y + f[a, 2] * z + f[a, 3]


def pose_points_nb(frames, local, link) -> np.ndarray:
    """Numba twin of :func:`engine.surface.pose_points`."""
    out = np.empty((local.shape[0], 3))
    _pose_points_kernel(
        np.ascontiguousarray(frames),
        np.ascontiguousarray(local, np.float64),
        np.ascontiguousarray(link, np.int64),
        out,
    )
    return out
