"""The panel's settings: one PropertyGroup on every scene, ``scene.handhull``."""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..convert.rig import is_rig_object


def _is_rig(self, obj):
    return is_rig_object(obj)


def _is_other_armature(self, obj):
    return obj.type == "ARMATURE" and not is_rig_object(obj)


def _is_camera(self, obj):
    return obj.type == "CAMERA"


SOLVERS = [
    ("lm", "Levenberg-Marquardt", "Two-sided fit of all joints at once (model inside and covering the data)"),
    ("torque", "Torque", "The paper's torque-driven joint-by-joint fit"),
]


#: The forearm modes (the engine's ``on``/``off``/``auto``, engine.capture.border): the enum's
#: identifiers in lower case are what the engine takes.
FOREARM = [
    (
        "AUTO",
        "Auto",
        "Model the forearm when the masks run out of the pictures as a bare arm does "
        "(decided on the first frame)",
    ),
    ("ON", "On", "Always model the forearm (wrist.flex, wrist.dev): a bare arm in every view"),
    ("OFF", "Off", "The hand alone (a sleeve, a glove or a crop at the wrist)"),
]


class HandHullSettings(bpy.types.PropertyGroup):
    # rig
    side: EnumProperty(
        name="Side", items=[("R", "Right", "Right hand"), ("L", "Left", "Left hand")], default="R"
    )
    hand_length_mm: FloatProperty(
        name="Hand length",
        description="Wrist crease to middle fingertip, mm",
        default=189.0,
        min=100.0,
        max=300.0,
    )
    rig: PointerProperty(
        name="Rig",
        type=bpy.types.Object,
        poll=_is_rig,
        description="The rig to estimate (empty: the active rig, or the scene's only rig)",
    )
    # cameras
    layout: EnumProperty(
        name="Layout",
        items=[
            ("sphere", "Sphere", "View lines spread over a sphere"),
            ("ring", "Ring", "A ring round the hand's long axis"),
        ],
        default="sphere",
    )
    camera_count: IntProperty(name="Count", default=8, min=1, max=64)
    camera_radius_mm: FloatProperty(
        name="Radius", description="Distance from the hand, mm", default=500.0, min=130.0, max=10000.0
    )
    resolution_x: IntProperty(name="Width", default=640, min=16, max=8192, subtype="PIXEL")
    resolution_y: IntProperty(name="Height", default=480, min=16, max=8192, subtype="PIXEL")
    focal_mm: FloatProperty(
        name="Focal length",
        description="Lens on a 36 mm sensor, mm (0 = frame the hand automatically)",
        default=0.0,
        min=0.0,
        max=5000.0,
    )
    camera_collection: PointerProperty(
        name="Cameras",
        type=bpy.types.Collection,
        description="Use the cameras of this collection (empty: every camera in the scene)",
    )
    # silhouettes
    masks_dir: StringProperty(
        name="Masks",
        subtype="DIR_PATH",
        default="",
        description="Folder of masks: <camera>.png (one frame) or <camera>/<frame:06d>.png (a sequence)",
    )
    render_method: EnumProperty(
        name="Renderer",
        items=[
            ("gpu", "GPU", "Offscreen draw of the mesh (fast)"),
            ("workbench", "Workbench", "One Workbench render per camera"),
        ],
        default="gpu",
    )
    frame_start: IntProperty(name="Start", default=1, min=0)
    frame_end: IntProperty(name="End", default=10, min=0)
    preview_camera: PointerProperty(
        name="View", type=bpy.types.Object, poll=_is_camera, description="Camera whose mask the preview shows"
    )
    # real cameras (addon/realcams.py)
    calib_images_dir: StringProperty(
        name="Board images",
        subtype="DIR_PATH",
        default="",
        description="ChArUco board images or one video per camera: <folder>/<camera>/...",
    )
    board_file: StringProperty(
        name="Board",
        subtype="FILE_PATH",
        default="",
        description="board.json from 'python -m engine calib board'",
    )
    images_dir: StringProperty(
        name="Images",
        subtype="DIR_PATH",
        default="",
        description="Camera images: <camera>.png, <camera>/<frame:06d>.png or <camera>.mp4",
    )
    plates_dir: StringProperty(
        name="Plates", subtype="DIR_PATH", default="", description="Clean plates (empty scene): <camera>.png"
    )
    # estimate
    level: IntProperty(
        name="Octree level",
        description="Voxel = 512 mm / 2^level (7: 4 mm, 8: 2 mm)",
        default=7,
        min=3,
        max=10,
    )
    solver: EnumProperty(name="Solver", items=SOLVERS, default="lm")
    max_iter: IntProperty(
        name="Iterations",
        description="Iteration cap per frame (a search from the rest pose can take about 1000)",
        default=1500,
        min=1,
        max=100000,
    )
    step_deg: FloatProperty(
        name="Step", description="Angle step per iteration, degrees", default=1.0, min=0.01, max=20.0
    )
    forearm: EnumProperty(
        name="Forearm",
        items=FOREARM,
        default="AUTO",
        description="Model the forearm too: the rig gets its forearm bone when the estimate turns it on",
    )
    # results
    hull_mode: EnumProperty(
        name="Display",
        items=[("POINTS", "Points", "One vertex per voxel"), ("CUBES", "Cubes", "One cube per voxel")],
        default="POINTS",
    )
    hull_cap: IntProperty(
        name="Max voxels", description="Show at most this many voxels (0 = all)", default=50000, min=0
    )
    # animation: retarget and export (addon/animation_ui.py)
    retarget_target: PointerProperty(
        name="Target",
        type=bpy.types.Object,
        poll=_is_other_armature,
        description="The armature to retarget the HandHull rig's motion onto",
    )
    bonemap: EnumProperty(
        name="Bone map",
        items=[
            (
                "rigify_metarig",
                "Rigify metarig",
                "Rigify's human metarig hand (hand, palm.0N, f_index.0N, thumb.0N)",
            ),
            ("rigify", "Rigify rig", "A generated Rigify rig's FK finger controls"),
            ("mixamo", "Mixamo", "mixamorig:RightHandIndex1 and so on"),
            ("FILE", "JSON file", "A bone map file (Save Bone Map writes one to edit)"),
        ],
        default="rigify_metarig",
    )
    bonemap_file: StringProperty(name="Map file", subtype="FILE_PATH", default="")
    # runtime state shown by the panel
    running: BoolProperty(name="Running", default=False, options={"SKIP_SAVE"})
    progress: FloatProperty(
        name="Progress", default=0.0, min=0.0, max=100.0, subtype="PERCENTAGE", options={"SKIP_SAVE"}
    )
    status: StringProperty(name="Status", default="", options={"SKIP_SAVE"})


CLASSES = (HandHullSettings,)


def register_properties():
    bpy.types.Scene.handhull = PointerProperty(type=HandHullSettings)


def unregister_properties():
    del bpy.types.Scene.handhull
