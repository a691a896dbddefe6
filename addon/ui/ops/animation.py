"""The Animation step of the panel: import a tracked sequence, retarget it, export BVH / FBX.

Operators ``handhull.import_poses`` (key ``poses.jsonl`` on the rig), ``handhull.retarget`` (onto
the chosen armature with the chosen bone map), ``handhull.save_bonemap`` (write the map as JSON
to edit; choose "JSON file" to use it), ``handhull.export_bvh`` / ``handhull.export_fbx`` (the rig
or the retarget target, over the panel's frame range), ``handhull.export_keypoints`` (the rig's 21
keypoints per frame of that range). Each poll says why it is unavailable. The same operators are
the File > Import / Export entries (:mod:`addon.ui.menus`).
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ...convert import inputs
from ...convert.rig import is_rig_object
from ...core.runtime import engine_module
from .base import _first, _object_mode, _refuse, _Reporting

#: The keypoint file suffixes (``engine.export.keypoints.SUFFIXES``, kept here so that drawing
#: the file browser imports no engine module).
KEYPOINT_SUFFIXES = (".csv", ".npy", ".npz")

WHICH = [
    ("RIG", "HandHull rig", "The HandHull armature"),
    ("TARGET", "Retarget target", "The retarget armature"),
]


def _why_no_target(context):
    t = inputs.settings(context).retarget_target
    if t is None or t.name not in context.scene.objects:
        return "Choose the armature to retarget onto (Animation > Target)"
    return None


def _bonemap(context):
    s = inputs.settings(context)
    if s.bonemap == "FILE":
        if not s.bonemap_file:
            raise engine_module("errors").HandHullError(
                "choose the bone map JSON file (Animation > Map file)"
            )
        return bpy.path.abspath(s.bonemap_file)
    return s.bonemap


def _export_object(context, which):
    return inputs.rig_object(context) if which == "RIG" else inputs.settings(context).retarget_target


def _why_no_import_rig(context):
    """Import Poses keys the rig in use, or builds one when the scene has none; several rigs and
    none chosen is the one refusal."""
    if inputs.rig_object(context) is None and any(is_rig_object(o) for o in context.scene.objects):
        return inputs.why_no_rig(context)
    return None


class HANDHULL_OT_import_poses(_Reporting, bpy.types.Operator, ImportHelper):
    """Key a tracked poses.jsonl on the rig with its fit quality (with no rig in the scene, add the file's)"""

    bl_idname = "handhull.import_poses"
    bl_label = "Import Poses (.jsonl)"
    bl_options = {"REGISTER", "UNDO"}
    filename_ext = ".jsonl"
    filter_glob: StringProperty(default="*.jsonl", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _first(_object_mode(context), _why_no_import_rig(context)))

    def execute(self, context):
        def run():
            from ...convert.sequence import key_sequence_file

            path = Path(bpy.path.abspath(self.filepath))
            arm = inputs.rig_object(context)
            added = ""
            if arm is None:
                arm = _rig_for_file(context, path)
                added = f" on a new rig {arm.name}"
            frames, _, quality = key_sequence_file(arm, path)
            lost = sum(bool(q.get("lost")) for q in quality)
            self.report(
                {"INFO"}, f"keyed {len(frames)} frames ({frames.min()}-{frames.max()}){added}, {lost} lost"
            )

        return self.guard(run)


def _rig_for_file(context, path):
    """Build, at the 3D cursor, the rig ``path``'s poses name (``engine.export.motion.file_rig``),
    once the whole file has been read without a refusal; it becomes the rig in use."""
    from ...convert.rig import build_rig

    motion = engine_module("export.motion")
    rig = motion.file_rig(path)
    motion.load_motion(path, rig)  # refuses a bad file before anything changes
    arm, _ = build_rig(rig, context=context)
    for o in context.view_layer.objects:
        o.select_set(False)
    arm.select_set(True)
    context.view_layer.objects.active = arm
    inputs.settings(context).rig = arm
    return arm


class HANDHULL_OT_retarget(_Reporting, bpy.types.Operator):
    """Retarget the rig's motion over the frame range onto the target armature and bake it on its action"""

    bl_idname = "handhull.retarget"
    bl_label = "Retarget"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return _refuse(
            cls, _first(_object_mode(context), inputs.why_no_rig(context), _why_no_target(context))
        )

    def execute(self, context):
        def run():
            from ...convert.retarget import retarget

            s = inputs.settings(context)
            frames = inputs.frame_list(s.frame_start, s.frame_end)
            out = retarget(inputs.rig_object(context), s.retarget_target, frames, _bonemap(context), context)
            self.report(
                {"INFO"},
                f"retargeted {len(out['pairs'])} bones over {len(frames)} frames "
                f"onto action {out['action']!r}",
            )

        return self.guard(run)


class HANDHULL_OT_save_bonemap(_Reporting, bpy.types.Operator, ExportHelper):
    """Save the chosen bone map as JSON, to edit it and use it as a map file"""

    bl_idname = "handhull.save_bonemap"
    bl_label = "Save Bone Map"
    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def execute(self, context):
        def run():
            from ...convert.retarget import load_bonemap, save_bonemap

            path = save_bonemap(Path(bpy.path.abspath(self.filepath)), load_bonemap(_bonemap(context)))
            s = inputs.settings(context)
            s.bonemap, s.bonemap_file = "FILE", str(path)
            self.report({"INFO"}, f"wrote {path}; edit it, it is now the map in use")

        return self.guard(run)


class _ExportBase(_Reporting):
    which: EnumProperty(name="Armature", items=WHICH, default="RIG")

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _first(_object_mode(context), inputs.why_no_rig(context)))

    def export(self, obj, path, start, end, context):
        raise NotImplementedError

    def execute(self, context):
        def run():
            obj = _export_object(context, self.which)
            if obj is None:
                raise engine_module("errors").HandHullError("no retarget target chosen (Animation > Target)")
            s = inputs.settings(context)
            path = self.export(
                obj, Path(bpy.path.abspath(self.filepath)), s.frame_start, s.frame_end, context
            )
            self.report({"INFO"}, f"wrote {path} (frames {s.frame_start}-{s.frame_end} of {obj.name})")

        return self.guard(run)


class HANDHULL_OT_export_bvh(_ExportBase, bpy.types.Operator, ExportHelper):
    """Export the rig's (or the target's) animation over the frame range as BVH"""

    bl_idname = "handhull.export_bvh"
    bl_label = "Export BVH"
    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})

    def export(self, obj, path, start, end, context):
        from ...convert.export import export_bvh

        return export_bvh(obj, path, start, end, context)


class HANDHULL_OT_export_fbx(_ExportBase, bpy.types.Operator, ExportHelper):
    """Export the rig (or the target) with its animation over the frame range as FBX"""

    bl_idname = "handhull.export_fbx"
    bl_label = "Export FBX"
    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx", options={"HIDDEN"})

    def export(self, obj, path, start, end, context):
        from ...convert.export import export_fbx

        return export_fbx(obj, path, start, end, context)


class HANDHULL_OT_export_keypoints(_Reporting, bpy.types.Operator, ExportHelper):
    """Export the rig's 21 keypoints per frame of the range (mm, MediaPipe order): .csv, .npy, .npz"""

    bl_idname = "handhull.export_keypoints"
    bl_label = "Export Keypoints"
    filename_ext = ".csv"
    filter_glob: StringProperty(default="*.csv;*.npy;*.npz", options={"HIDDEN"})

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _first(_object_mode(context), inputs.why_no_rig(context)))

    def check(self, context):
        """Keep a name ending in .npy or .npz as it is (ExportHelper would add .csv)."""
        if Path(self.filepath).suffix.lower() in KEYPOINT_SUFFIXES:
            return False
        return super().check(context)

    def execute(self, context):
        def run():
            from ...convert.export import export_keypoints

            s = inputs.settings(context)
            arm = inputs.rig_object(context)
            path = export_keypoints(
                arm, Path(bpy.path.abspath(self.filepath)), s.frame_start, s.frame_end, context
            )
            self.report(
                {"INFO"}, f"wrote 21 keypoints x frames {s.frame_start}-{s.frame_end} of {arm.name} to {path}"
            )

        return self.guard(run)


class HANDHULL_PT_animation(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "HandHull"
    bl_parent_id = "HANDHULL_PT_main"
    bl_idname = "HANDHULL_PT_animation"
    bl_label = "Animation"

    def draw(self, context):
        s = inputs.settings(context)
        layout = self.layout
        layout.operator("handhull.import_poses", icon="IMPORT")
        box = layout.box()
        box.label(text="Retarget", icon="ARMATURE_DATA")
        box.prop(s, "retarget_target")
        box.prop(s, "bonemap")
        if s.bonemap == "FILE":
            box.prop(s, "bonemap_file")
        row = box.row(align=True)
        row.operator("handhull.retarget", icon="CON_ROTLIKE")
        row.operator("handhull.save_bonemap", text="", icon="FILE_TICK")
        box = layout.box()
        box.label(text=f"Export frames {s.frame_start}-{s.frame_end}", icon="EXPORT")
        for which, label in (("RIG", "Rig"), ("TARGET", "Target")):
            row = box.row(align=True)
            row.label(text=label)
            row.operator("handhull.export_bvh", text="BVH").which = which
            row.operator("handhull.export_fbx", text="FBX").which = which
        box.operator("handhull.export_keypoints", text="Keypoints (CSV/NPY)")


CLASSES = (
    HANDHULL_OT_import_poses,
    HANDHULL_OT_retarget,
    HANDHULL_OT_save_bonemap,
    HANDHULL_OT_export_bvh,
    HANDHULL_OT_export_fbx,
    HANDHULL_OT_export_keypoints,
    HANDHULL_PT_animation,
)
