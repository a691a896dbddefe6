"""Export an armature's animation for a frame range: BVH (Blender's exporter), FBX, and the 21
keypoints per frame of a HandHull armature (the engine's CSV / NPY / NPZ).

Either armature can be exported: the HandHull rig or a retarget target. BVH is written by
``bpy.ops.export_anim.bvh`` in Blender's axes (Z up) and units (metres times ``global_scale``);
with ``root_transform_only`` (the default here) only the root joint has position channels, so a
file has ``6 + 3 (joints - 1)`` channels, each joint's rotation relative to its parent in the
armature's axes, in the bone's own Euler order (``rotate_mode="NATIVE"``). FBX is written by
``bpy.ops.export_scene.fbx`` with the armature (and its skinned meshes when ``with_mesh``),
the animation baked over the range (the scene's range is set for the export and restored).
(A BVH that needs no Blender is the engine's: ``python -m engine export bvh``.)
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..core.runtime import engine_module


def _check(obj, frame_start, frame_end, path, suffix):
    errors = engine_module("errors")
    if obj is None or obj.type != "ARMATURE":
        raise errors.RigError(f"{getattr(obj, 'name', obj)!r} is not an armature: nothing to export")
    if int(frame_end) < int(frame_start):
        raise errors.HandHullError(
            f"frame range {frame_start}-{frame_end} is empty: the end frame must not be before the start"
        )
    path = Path(path)
    if path.suffix.lower() != suffix:
        raise errors.HandHullError(f"{path.name}: the file name must end in {suffix}")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


class _Selected:
    """Make ``objs[0]`` active and only ``objs`` selected, in Object Mode; restore on exit."""

    def __init__(self, context, objs):
        self.context, self.objs = context, objs

    def __enter__(self):
        vl = self.context.view_layer
        self.active = vl.objects.active
        self.selected = [o for o in vl.objects if o.select_get()]
        if self.context.mode != "OBJECT":
            bpy.ops.object.mode_set(mode="OBJECT")
        for o in self.selected:
            o.select_set(False)
        for o in self.objs:
            o.select_set(True)
        vl.objects.active = self.objs[0]
        return self

    def __exit__(self, *exc):
        vl = self.context.view_layer
        for o in self.objs:
            o.select_set(False)
        for o in self.selected:
            if o.name in vl.objects:
                o.select_set(True)
        vl.objects.active = self.active


def export_bvh(obj, path, frame_start, frame_end, context=None, global_scale=1.0, root_transform_only=True):
    """Write ``obj``'s animation over ``frame_start..frame_end`` (inclusive) as BVH; returns the path."""
    ctx = context or bpy.context
    path = _check(obj, frame_start, frame_end, path, ".bvh")
    with _Selected(ctx, [obj]):
        result = bpy.ops.export_anim.bvh(
            filepath=str(path),
            check_existing=False,
            frame_start=int(frame_start),
            frame_end=int(frame_end),
            global_scale=float(global_scale),
            rotate_mode="NATIVE",
            root_transform_only=bool(root_transform_only),
        )
    if "FINISHED" not in result or not path.is_file():
        raise engine_module("errors").HandHullError(f"the BVH exporter did not write {path}")
    return path


def export_fbx(obj, path, frame_start, frame_end, context=None, with_mesh=True):
    """Write ``obj`` (and its skinned meshes) with the animation of the range as FBX; returns the path."""
    ctx = context or bpy.context
    path = _check(obj, frame_start, frame_end, path, ".fbx")
    scene = ctx.scene
    objs = [obj] + ([c for c in obj.children if c.type == "MESH"] if with_mesh else [])
    saved = (scene.frame_start, scene.frame_end, scene.frame_current)
    scene.frame_start, scene.frame_end = int(frame_start), int(frame_end)
    try:
        with _Selected(ctx, objs):
            result = bpy.ops.export_scene.fbx(
                filepath=str(path),
                check_existing=False,
                use_selection=True,
                object_types={"ARMATURE", "MESH"} if with_mesh else {"ARMATURE"},
                add_leaf_bones=False,
                bake_anim=True,
                bake_anim_use_all_actions=False,
                bake_anim_use_nla_strips=False,
                bake_anim_force_startend_keying=True,
            )
    finally:
        scene.frame_start, scene.frame_end = saved[0], saved[1]
        scene.frame_set(saved[2])
    if "FINISHED" not in result or not path.is_file():
        raise engine_module("errors").HandHullError(f"the FBX exporter did not write {path}")
    return path


def export_keypoints(obj, path, frame_start, frame_end, context=None):
    """Write the 21 keypoints of the HandHull armature ``obj`` on every frame of the range (the
    engine's :mod:`engine.export.keypoints`: CSV, NPY or NPZ by the suffix, mm in the armature's
    own frame, the numbers ``python -m engine export keypoints`` gives for the same poses).

    Each frame's pose is read from the pose bones' channels after ``frame_set`` (keys and drivers
    count; constraints do not, as in the engine's poses); the current frame is restored.
    Returns the path.
    """
    from .posing import read_pose
    from .rig import rig_from_object

    ctx = context or bpy.context
    errors = engine_module("errors")
    kp = engine_module("export.keypoints")
    if obj is None or obj.type != "ARMATURE":
        raise errors.RigError(f"{getattr(obj, 'name', obj)!r} is not an armature: nothing to export")
    rig = rig_from_object(obj)
    if int(frame_end) < int(frame_start):
        raise errors.HandHullError(
            f"frame range {frame_start}-{frame_end} is empty: the end frame must not be before the start"
        )
    path = kp.check_keypoints_path(path)
    engine_module("io.atomic").check_output(path, "file")
    scene = ctx.scene
    saved = scene.frame_current
    frames = list(range(int(frame_start), int(frame_end) + 1))
    poses = []
    try:
        for f in frames:
            scene.frame_set(f)
            poses.append(read_pose(obj, rig))
    finally:
        scene.frame_set(saved)
    return kp.write_keypoints(path, frames, kp.motion_keypoints(rig, np.array(poses)))
