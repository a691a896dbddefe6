"""HandHull's entries in Blender's File > Import and File > Export menus.

Each entry is an operator of the panel (the same code, the same refusals): import ``poses.jsonl``
(keys it on the rig) and cameras in every format of ``engine.cameras.formats``
(:mod:`addon.ui.ops.camera_files`); export BVH and FBX of the rig's animation over the panel's frame
range, the rig's 21 keypoints per frame (CSV / NPY / NPZ) and the cameras in use, in those formats.
:func:`register_menus` appends the two draw functions, :func:`unregister_menus` removes them
(both may be called twice: Blender's ``Menu.remove`` ignores a function it does not hold).
"""

from __future__ import annotations

import bpy

#: (operator, menu text, icon) of File > Import and File > Export.
IMPORT_ENTRIES = (
    ("handhull.import_poses", "HandHull Poses (.jsonl)", "ARMATURE_DATA"),
    (
        "handhull.import_camera_file",
        "HandHull Cameras (cameras.json, anipose, EasyMocap, OpenCV, COLMAP)",
        "OUTLINER_OB_CAMERA",
    ),
)
EXPORT_ENTRIES = (
    ("handhull.export_bvh", "HandHull Animation (.bvh)", "ARMATURE_DATA"),
    ("handhull.export_fbx", "HandHull Animation (.fbx)", "ARMATURE_DATA"),
    ("handhull.export_keypoints", "HandHull Keypoints (.csv, .npy)", "EMPTY_DATA"),
    (
        "handhull.export_camera_file",
        "HandHull Cameras (cameras.json, anipose, EasyMocap, OpenCV, COLMAP)",
        "OUTLINER_OB_CAMERA",
    ),
)


def draw_import(self, context):
    for op, text, icon in IMPORT_ENTRIES:
        self.layout.operator(op, text=text, icon=icon)


def draw_export(self, context):
    for op, text, icon in EXPORT_ENTRIES:
        self.layout.operator(op, text=text, icon=icon)


def register_menus() -> None:
    bpy.types.TOPBAR_MT_file_import.append(draw_import)
    bpy.types.TOPBAR_MT_file_export.append(draw_export)


def unregister_menus() -> None:
    bpy.types.TOPBAR_MT_file_import.remove(draw_import)
    bpy.types.TOPBAR_MT_file_export.remove(draw_export)
