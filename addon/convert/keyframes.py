"""Bulk keyframes on an object's action: a slot's channelbag (Blender 4.4+) or the action's own
F-curves (4.2), through :mod:`addon.core.compat`.

Reusable pieces: :func:`ensure_channelbag` (the object's action, slot and channelbag, created
when missing and always assigned), :func:`write_keys` (one F-curve's keys set in bulk, merged
with the keys it already has: a key on an existing frame replaces it), :func:`key_pose` (pose
vectors on the pose bones of a HandHull armature) and :func:`key_property` (a custom property,
e.g. the fit quality ``handhull_outside``).

Values are what Blender stores: rotation channels in radians, location channels in metres
(bone rest frame), as :func:`addon.posing.pose_channels` gives them.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..core import compat
from ..core.runtime import engine_module
from .posing import pose_channels

#: The armature property keyed with each frame's fit quality (fraction of the surface outside).
OUTSIDE_PROP = "handhull_outside"

ACTION_PREFIX = "HandHull"
PROPERTY_GROUP = "HandHull"


def ensure_channelbag(obj, action_name: str | None = None):
    """Where ``obj``'s keys go, creating the action (and slot) when needed; always assigned.

    Returns
    -------
    (action, slot, channelbag)
        ``slot`` is None and ``channelbag`` is the action itself on Blender without slotted
        actions (4.2, 4.3); see :mod:`addon.core.compat`.
    """
    ad = obj.animation_data or obj.animation_data_create()
    action = ad.action
    if action is None:
        action = bpy.data.actions.new(action_name or f"{ACTION_PREFIX} {obj.name}")
    slot = compat.ensure_slot(obj, action)
    return action, slot, compat.channelbag(action, slot, ensure=True)


def write_keys(cb, data_path: str, index: int, frames, values, group: str | None = None):
    """Set keys ``(frames[i], values[i])`` on one F-curve of channelbag ``cb`` in bulk.

    Existing keys on other frames are kept, keys on the same frames replaced. Returns the F-curve.
    """
    frames = np.asarray(frames, dtype=np.float64).ravel()
    values = np.asarray(values, dtype=np.float64).ravel()
    if frames.shape != values.shape:
        raise ValueError(f"{frames.size} frames for {values.size} values")
    fc = cb.fcurves.find(data_path, index=index)
    if fc is None:
        fc = compat.new_fcurve(cb, data_path, index=index, group=group or "")
    n_old = len(fc.keyframe_points)
    if n_old:
        old = np.empty(2 * n_old, np.float32)
        fc.keyframe_points.foreach_get("co", old)
        old = old.reshape(-1, 2)
        keep = ~np.isin(np.round(old[:, 0], 3), np.round(frames, 3))
        frames = np.concatenate([old[keep, 0], frames])
        values = np.concatenate([old[keep, 1], values])
        fc.keyframe_points.clear()
    order = np.argsort(frames, kind="stable")
    co = np.column_stack([frames[order], values[order]]).astype(np.float32)
    fc.keyframe_points.add(len(co))
    fc.keyframe_points.foreach_set("co", co.ravel())
    fc.update()
    return fc


def bone_path(bone_name: str, channel: str) -> str:
    return f'pose.bones["{bpy.utils.escape_identifier(bone_name)}"].{channel}'


def pose_fcurve_channels(rig) -> list:
    """``(bone, channel, axis)`` of every pose-bone channel a DOF of ``rig`` drives, rig order."""
    kinds = engine_module("model.rig")
    out = []
    for k in range(rig.n_dofs):
        bone = rig.bone_names[rig.dof_link[k]]
        channel = "location" if rig.dof_kind[k] == kinds.KIND_LOCATION else "rotation_euler"
        key = (bone, channel, int(rig.dof_axis[k]))
        if key not in out:
            out.append(key)
    return out


def key_pose(arm, rig, frames, poses) -> int:
    """Key pose vectors on the armature's pose bones.

    Parameters
    ----------
    arm : bpy.types.Object
        A HandHull armature of ``rig``.
    frames : (n,) frame numbers
    poses : (n, d) float64, degrees / mm (the rig's DOF vectors)

    Returns the number of F-curves written.
    """
    frames = np.asarray(frames, dtype=np.float64).ravel()
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if poses.shape != (frames.size, rig.n_dofs):
        raise ValueError(f"poses have shape {poses.shape}, expected ({frames.size}, {rig.n_dofs})")
    index = {name: i for i, name in enumerate(rig.bone_names)}
    euler = np.empty((frames.size, rig.n_links, 3))
    loc = np.empty((frames.size, rig.n_links, 3))
    for j, q in enumerate(poses):
        euler[j], loc[j] = pose_channels(rig, q)
    _, _, cb = ensure_channelbag(arm)
    channels = pose_fcurve_channels(rig)
    for bone, channel, axis in channels:
        src = loc if channel == "location" else euler
        write_keys(cb, bone_path(bone, channel), axis, frames, src[:, index[bone], axis], group=bone)
    return len(channels)


def key_property(obj, prop: str, frames, values, group: str = PROPERTY_GROUP):
    """Key the float custom property ``obj[prop]`` (created when missing). Returns the F-curve."""
    values = np.asarray(values, dtype=np.float64).ravel()
    if prop not in obj:
        obj[prop] = float(values[0]) if values.size else 0.0
    _, _, cb = ensure_channelbag(obj)
    return write_keys(cb, f'["{bpy.utils.escape_identifier(prop)}"]', 0, frames, values, group=group)


def fcurve_keys(obj, data_path: str, index: int = 0) -> np.ndarray:
    """Keys ``(k, 2)`` (frame, value) of one F-curve of ``obj``'s assigned slot (empty if none)."""
    cb = compat.object_channelbag(obj)
    fc = None if cb is None else cb.fcurves.find(data_path, index=index)
    if fc is None:
        return np.zeros((0, 2))
    co = np.empty(2 * len(fc.keyframe_points), np.float32)
    fc.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2).astype(np.float64)


def keyed_pose(arm, rig, frame: float) -> np.ndarray:
    """The pose vector (d,) stored in the keys at ``frame`` (NaN where a channel has no key there)."""
    kinds = engine_module("model.rig")
    q = np.full(rig.n_dofs, np.nan)
    for k in range(rig.n_dofs):
        bone = rig.bone_names[rig.dof_link[k]]
        is_loc = rig.dof_kind[k] == kinds.KIND_LOCATION
        keys = fcurve_keys(
            arm, bone_path(bone, "location" if is_loc else "rotation_euler"), int(rig.dof_axis[k])
        )
        hit = keys[np.isclose(keys[:, 0], frame)] if len(keys) else keys
        if len(hit):
            v = hit[0, 1]
            q[k] = rig.dof_sign[k] * (v * 1000.0 if is_loc else np.degrees(v))
    return q
