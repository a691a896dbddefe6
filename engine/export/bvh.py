"""A motion as BVH, without Blender: the rig's hierarchy and every frame's joint rotations.

The skeleton is the rig's links (one joint per link, named as the Blender bones: ``index.prox.R``),
parents before children as in the rig, with an ``End Site`` at the tail of every leaf link. The
joints' rest frames are the world's axes (the rig frame: +Y along the fingers, +Z dorsal, +X
ulnar for a right hand; the same axes as the armature of the add-on and Blender's own BVH export
of it, Z up): at the rest pose every rotation channel is 0.

- ``OFFSET`` of a joint: its rest head minus its parent's rest head, in ``unit`` (mm by default;
  ``cm``, ``m``, ``in`` scale it); the root's is 0 and its position channels are where it is
  (so readers that add the two and readers that take the channels as they are agree).
  ``End Site``: tail minus head.
- Channels: the root ``Xposition Yposition Zposition`` then three rotations; every other joint
  three rotations. The rotation channels are listed in ``order`` (default ``ZXY``) and compose
  as BVH does, in the listed order: for ``ZXY`` the joint's local rotation is
  ``Rz(z) @ Rx(x) @ Ry(y)`` (degrees, right-handed, about the parent joint's axes).
- Forward kinematics of the file: ``G[root] = T(position) @ R[root]``,
  ``G[j] = G[parent] @ T(offset[j]) @ R[j]``; a joint's world position is ``G[j]``'s translation.
  A joint's rotation is its link's posed rotation relative to the link's rest rotation,
  expressed in the parent's: ``R[j] = W[parent]^T @ W[j]`` with ``W[j] = M[j].R @ rest[j].R^T``
  (``M`` the link frames of :func:`engine.model.kinematics.forward`), so the file's joint
  positions are the engine's link heads, frame by frame (tested to 1e-6 mm).
- Frames: the motion's, one per line in file order, at ``1 / fps`` seconds. They must run
  consecutively (a gap would be played back as no time at all).

Only the root link may carry location DOFs (hand31's ``global.t*``): BVH moves only the root.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import HandHullError, RigError
from ..model.rig import KIND_LOCATION

#: Length units of the file: the factor from millimetres.
UNITS = {"mm": 1.0, "cm": 0.1, "m": 0.001, "in": 1.0 / 25.4}
#: Rotation orders offered (the channels' order in the file).
ORDERS = ("ZXY", "XYZ", "XZY", "YXZ", "YZX", "ZYX")
DEFAULT_ORDER = "ZXY"
#: Significant digits written: 1e-6 mm over a 200 mm chain needs about 1e-9 rad.
DIGITS = 12


def _check_options(unit, order, fps):
    if unit not in UNITS:
        raise HandHullError(f"unknown BVH unit {unit!r}; choose one of {', '.join(UNITS)}")
    if not isinstance(order, str) or order.upper() not in ORDERS:
        raise HandHullError(f"unknown rotation order {order!r}; choose one of {', '.join(ORDERS)}")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not np.isfinite(fps) or fps <= 0:
        raise HandHullError(f"fps must be a positive number, not {fps!r}")
    return order.upper()


def _check_rig(rig):
    moved = sorted({int(rig.dof_link[k]) for k in range(rig.n_dofs) if rig.dof_kind[k] == KIND_LOCATION})
    roots = [i for i in range(rig.n_links) if rig.parents[i] < 0]
    if len(roots) != 1:
        raise RigError(f"rig {rig.name} has {len(roots)} root links; a BVH skeleton has one")
    if any(i != roots[0] for i in moved):
        raise RigError(
            f"rig {rig.name}: link {rig.link_names[moved[-1]]!r} has location DOFs; BVH moves only the root"
        )


def euler_angles(R, order: str) -> np.ndarray:
    """Angles (deg) ``a`` with ``R = R_{order[0]}(a0) @ R_{order[1]}(a1) @ R_{order[2]}(a2)``.

    ``R`` is (3, 3) or (..., 3, 3); the middle angle is within -90..90 deg. Exact (to rounding)
    for any rotation, gimbal lock included (there the first angle takes the whole turn).
    """
    R = np.asarray(R, dtype=np.float64)
    i, j, k = ("XYZ".index(c) for c in order)
    # sign of the permutation (i, j, k): +1 for cyclic orders
    s = 1.0 if (j - i) % 3 == 1 else -1.0
    # R = Ri Rj Rk: R[i,k] = s sin(b); R[j,k] = -s sin(a) cos(b); R[k,k] = cos(a) cos(b);
    # R[i,j] = -s cos(b) sin(c); R[i,i] = cos(b) cos(c)
    b = np.arcsin(np.clip(s * R[..., i, k], -1.0, 1.0))
    cb = np.hypot(R[..., i, i], R[..., i, j])
    a = np.arctan2(-s * R[..., j, k], R[..., k, k])
    c = np.arctan2(-s * R[..., i, j], R[..., i, i])
    lock = cb < 1e-9
    if np.any(lock):  # c folds into a: take c = 0, a from the remaining block
        a_l = np.arctan2(s * R[..., k, j], R[..., j, j])
        a = np.where(lock, a_l, a)
        c = np.where(lock, 0.0, c)
    out = np.empty(R.shape[:-2] + (3,))
    out[..., 0], out[..., 1], out[..., 2] = a, b, c
    return np.rad2deg(out)


def skeleton(rig) -> dict:
    """The file's skeleton: ``names`` (bone names), ``parents`` (n,), ``offsets`` (n, 3) mm (the root's 0),
    ``end_sites`` {joint: (3,) mm} (the tail of every leaf link, relative to its head)."""
    _check_rig(rig)
    heads = rig.rest[:, :3, 3]
    offsets = np.array([heads[i] - heads[p] if p >= 0 else np.zeros(3) for i, p in enumerate(rig.parents)])
    parents = set(int(p) for p in rig.parents)
    leaves = [i for i in range(rig.n_links) if i not in parents]
    ends = {i: rig.rest[i, :3, 1] * rig.lengths[i] for i in leaves}
    return {
        "names": rig.bone_names,
        "parents": np.asarray(rig.parents),
        "offsets": offsets,
        "end_sites": ends,
    }


def motion_channels(rig, poses, order: str = DEFAULT_ORDER) -> np.ndarray:
    """Channel values of every frame: (n, 3 + 3 n_links) - the root position (mm), then per joint
    its three angles (deg) in ``order``."""
    from ..model.kinematics import forward_nb

    order = _check_options("mm", order, 1.0)
    _check_rig(rig)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != rig.n_dofs:
        raise HandHullError(f"poses have shape {poses.shape}; expected (n, {rig.n_dofs}) for rig {rig.name}")
    rest_t = np.transpose(rig.rest[:, :3, :3], (0, 2, 1))
    out = np.empty((len(poses), 3 + 3 * rig.n_links))
    root = int(np.flatnonzero(rig.parents < 0)[0])
    for f, q in enumerate(poses):
        M = forward_nb(rig, q)
        W = M[:, :3, :3] @ rest_t
        local = np.array([W[i] if p < 0 else W[p].T @ W[i] for i, p in enumerate(rig.parents)])
        out[f, :3] = M[root, :3, 3]
        out[f, 3:] = euler_angles(local, order).reshape(-1)
    return out


def bvh_text(rig, frames, poses, unit: str = "mm", order: str = DEFAULT_ORDER, fps: float = 30.0) -> str:
    """The BVH file of ``poses`` (n, d) at ``frames`` (n,) of ``rig`` (module doc)."""
    order = _check_options(unit, order, fps)
    frames = np.asarray(frames, dtype=np.int64).ravel()
    if len(frames) == 0:
        raise HandHullError("no frames: nothing to export")
    gaps = np.flatnonzero(np.diff(frames) != 1)
    if len(gaps):
        g = gaps[0]
        raise HandHullError(
            f"frame {frames[g + 1]} follows frame {frames[g]}: BVH frames play back one per "
            "1/fps, so the frames must run consecutively (export each run of frames on its own)"
        )
    scale = UNITS[unit]
    sk = skeleton(rig)
    values = motion_channels(rig, poses, order)
    values[:, :3] *= scale

    def num(v):
        return f"{v:.{DIGITS}g}"

    rot = " ".join(f"{c}rotation" for c in order)
    children = {i: [j for j, p in enumerate(sk["parents"]) if p == i] for i in range(len(sk["names"]))}
    lines = ["HIERARCHY"]

    def joint(i, depth):
        pad = "  " * depth
        kind = "ROOT" if sk["parents"][i] < 0 else "JOINT"
        lines.append(f"{pad}{kind} {sk['names'][i]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET " + " ".join(num(v * scale) for v in sk["offsets"][i]))
        if kind == "ROOT":
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {rot}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {rot}")
        for c in children[i]:
            joint(c, depth + 1)
        if i in sk["end_sites"]:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET " + " ".join(num(v * scale) for v in sk["end_sites"][i]))
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    # the file lists channels depth first; motion_channels lists joints in rig order
    visit = []

    def walk(i):
        visit.append(i)
        for c in children[i]:
            walk(c)

    root = int(np.flatnonzero(sk["parents"] < 0)[0])
    joint(root, 0)
    walk(root)
    lines += ["MOTION", f"Frames: {len(frames)}", f"Frame Time: {num(1.0 / fps)}"]
    cols = [0, 1, 2] + [3 + 3 * i + a for i in visit for a in range(3)]
    lines += [" ".join(num(v) for v in row[cols]) for row in values]
    return "\n".join(lines) + "\n"


def write_bvh(
    path, rig, frames, poses, unit: str = "mm", order: str = DEFAULT_ORDER, fps: float = 30.0
) -> Path:
    """Write :func:`bvh_text` to ``path`` (``.bvh``) atomically; returns the path."""
    from ..io.atomic import write_text

    path = check_bvh_path(path)
    write_text(path, bvh_text(rig, frames, poses, unit, order, fps))
    return path


def check_bvh_path(path) -> Path:
    """Refuse an output name that does not end in ``.bvh`` (before any work)."""
    path = Path(path)
    if path.suffix.lower() != ".bvh":
        raise HandHullError(f"{path.name}: the file name must end in .bvh")
    return path
