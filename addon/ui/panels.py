"""The "HandHull" tab of the 3D Viewport sidebar: one panel per step of the job.

Drawing reads Blender state only (no engine import): Rig, Cameras, Silhouettes, Estimate,
Results. The main panel also shows the kernels' state (``addon.core.kernels``: compiling in the
background after enable, loading, ready, failed); its first draw starts loading kernels the cache
already holds, and :func:`watch_kernels`, a timer, redraws it until they are compiled and loaded.
"""

from __future__ import annotations

import bpy

from ..convert import inputs
from ..convert.keyframes import OUTSIDE_PROP
from ..convert.sequence import LOST_PROP
from ..core import kernels
from .ops.base import RUNNING


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "HandHull"


class HANDHULL_PT_main(_Panel, bpy.types.Panel):
    bl_idname = "HANDHULL_PT_main"
    bl_label = "HandHull"

    def draw(self, context):
        s = inputs.settings(context)
        col = self.layout.column(align=True)
        if RUNNING:
            if hasattr(col, "progress"):
                col.progress(factor=s.progress / 100.0, type="BAR", text=f"{s.progress:.0f} % (Esc cancels)")
            else:
                col.label(text=f"Running: {s.progress:.0f} % (Esc cancels)")
        elif s.status:
            col.label(text=s.status)
        now = kernels.state()
        if now in ("cached", "pending"):  # first draw: load them now, before the first Estimate
            now = kernels.preload()
        if now in kernels.BUSY:
            watch()
        col.label(
            text=kernels.status_text(),
            icon={"compiling": "TIME", "loading": "TIME", "failed": "ERROR"}.get(now, "CHECKMARK"),
        )


def _redraw_views():
    wm = getattr(bpy.context, "window_manager", None)
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def has_ui() -> bool:
    """True when Blender has windows to redraw. In background mode (``bpy.app.background``: the
    PyPI bpy, ``blender -b``) timers never fire, and bpy 4.2 run as a Python module crashes on
    exit (SIGSEGV) after a timer was left registered, or dropped by a file load (see
    :func:`watch`)."""
    return not bpy.app.background


def watch() -> None:
    """Start :func:`watch_kernels` (when there is a UI and it is not running). Persistent: a file
    load drops other timers, and bpy 4.2 then keeps a reference to the dropped function (and so
    to this module's globals and ``bpy``) for the life of the process."""
    if has_ui() and not bpy.app.timers.is_registered(watch_kernels):
        bpy.app.timers.register(watch_kernels, first_interval=1.0, persistent=True)


def watch_kernels():
    """``bpy.app.timers`` callback: redraw the panel each second while the kernels compile or
    load, and once when they are done; then stop (returns None). Polling the state starts the
    loading thread once the child is done."""
    running = kernels.preload() in kernels.BUSY
    _redraw_views()
    return 1.0 if running else None


class _Sub(_Panel):
    bl_parent_id = "HANDHULL_PT_main"


class HANDHULL_PT_rig(_Sub, bpy.types.Panel):
    bl_idname = "HANDHULL_PT_rig"
    bl_label = "Rig"

    def draw(self, context):
        s = inputs.settings(context)
        layout = self.layout
        row = layout.row(align=True)
        row.prop(s, "side", expand=True)
        layout.prop(s, "hand_length_mm")
        op = layout.operator("handhull.add_rig", icon="ARMATURE_DATA")
        op.side, op.hand_length_mm, op.forearm = s.side, s.hand_length_mm, s.forearm == "ON"
        layout.prop(s, "rig")
        arm = inputs.rig_object(context)
        layout.label(
            text=f"Using: {arm.name}" if arm else (inputs.why_no_rig(context) or ""),
            icon="CHECKMARK" if arm else "INFO",
        )


class HANDHULL_PT_cameras(_Sub, bpy.types.Panel):
    bl_idname = "HANDHULL_PT_cameras"
    bl_label = "Cameras"

    def draw(self, context):
        s = inputs.settings(context)
        layout = self.layout
        col = layout.column(align=True)
        col.row(align=True).prop(s, "layout", expand=True)
        col.prop(s, "camera_count")
        col.prop(s, "camera_radius_mm")
        row = col.row(align=True)
        row.prop(s, "resolution_x")
        row.prop(s, "resolution_y")
        col.prop(s, "focal_mm")
        op = layout.operator("handhull.add_camera_rig", icon="OUTLINER_OB_CAMERA")
        op.layout_kind, op.count, op.radius_mm = s.layout, s.camera_count, s.camera_radius_mm
        op.width, op.height, op.focal_mm = s.resolution_x, s.resolution_y, s.focal_mm
        layout.prop(s, "camera_collection")
        n = len(inputs.camera_objects(context))
        where = f"collection {s.camera_collection.name}" if s.camera_collection else "the scene"
        layout.label(text=f"{n} cameras from {where}")
        row = layout.row(align=True)
        row.operator("handhull.import_cameras", icon="IMPORT", text="Import")
        row.operator("handhull.export_cameras", icon="EXPORT", text="Export")


class HANDHULL_PT_silhouettes(_Sub, bpy.types.Panel):
    bl_idname = "HANDHULL_PT_silhouettes"
    bl_label = "Silhouettes"

    def draw(self, context):
        s = inputs.settings(context)
        layout = self.layout
        layout.prop(s, "masks_dir")
        layout.prop(s, "render_method")
        row = layout.row(align=True)
        row.prop(s, "frame_start")
        row.prop(s, "frame_end")
        row.operator("handhull.frame_range_from_scene", text="", icon="TIME")
        row = layout.row(align=True)
        row.operator("handhull.render_silhouettes", text="Render Frame", icon="RENDER_STILL")
        row.operator("handhull.render_silhouettes_range", text="Render Range", icon="RENDER_ANIMATION")
        layout.prop(s, "preview_camera")
        layout.operator("handhull.preview_mask", icon="IMAGE_DATA")
        img = bpy.data.images.get("HandHull mask")
        if img is not None and img.preview is not None:
            layout.template_icon(icon_value=img.preview.icon_id, scale=8.0)
        box = layout.box()  # real cameras: calibrate, cut and preview (ops/realcams.py)
        box.prop(s, "calib_images_dir")
        box.prop(s, "board_file")
        box.operator("handhull.calibrate", icon="OUTLINER_OB_CAMERA")
        box.prop(s, "images_dir")
        box.prop(s, "plates_dir")
        row = box.row(align=True)
        row.operator("handhull.cut_silhouettes", icon="IMAGE_ZDEPTH")
        row.operator("handhull.preview_silhouette", icon="IMAGE_DATA")
        if RUNNING:
            box.label(text=f"{s.progress:.0f} % done (Esc cancels)")
        img = bpy.data.images.get("HandHull silhouette")
        if img is not None and img.preview is not None:
            box.template_icon(icon_value=img.preview.icon_id, scale=8.0)


class HANDHULL_PT_estimate(_Sub, bpy.types.Panel):
    bl_idname = "HANDHULL_PT_estimate"
    bl_label = "Estimate"

    def draw(self, context):
        s = inputs.settings(context)
        layout = self.layout
        col = layout.column(align=True)
        col.prop(s, "level")
        col.prop(s, "solver")
        col.prop(s, "max_iter")
        col.prop(s, "step_deg")
        layout.row(align=True).prop(s, "forearm", expand=True)
        row = layout.row(align=True)
        row.operator("handhull.estimate_frame", icon="POSE_HLT")
        row.operator("handhull.estimate_range", icon="ACTION")
        layout.operator("handhull.fit_hand_shape", icon="MOD_ARMATURE")
        if RUNNING:
            layout.label(text=f"{s.progress:.0f} % done (Esc cancels)")


class HANDHULL_PT_results(_Sub, bpy.types.Panel):
    bl_idname = "HANDHULL_PT_results"
    bl_label = "Results"

    def draw(self, context):
        from ..convert.hull import hull_object
        from ..convert.keyframes import fcurve_keys

        s = inputs.settings(context)
        layout = self.layout
        row = layout.row(align=True)
        row.prop(s, "hull_mode", expand=True)
        layout.prop(s, "hull_cap")
        row = layout.row(align=True)
        row.operator("handhull.show_hull", icon="MESH_CUBE")
        hull = hull_object(context.scene)
        row.operator(
            "handhull.toggle_hull", text="", icon="HIDE_ON" if hull and hull.hide_get() else "HIDE_OFF"
        )
        if hull is not None:
            layout.label(
                text=f"{hull.get('handhull_voxels', 0)} voxels of {hull.get('handhull_voxel_mm', 0):g} mm"
            )
        arm = inputs.rig_object(context)
        if arm is None:
            return
        keys = fcurve_keys(arm, f'["{OUTSIDE_PROP}"]')
        if not len(keys):
            layout.label(text="No estimated frames yet")
            return
        now = arm.get(OUTSIDE_PROP)
        if now is not None:
            layout.label(
                text=f"Frame {context.scene.frame_current}: {100 * now:.2f} % of the surface outside"
            )
        worst = keys[keys[:, 1].argmax()]
        layout.label(text=f"{len(keys)} frames keyed, worst {int(worst[0])}: {100 * worst[1]:.2f} % outside")
        lost = fcurve_keys(arm, f'["{LOST_PROP}"]')
        lost = lost[lost[:, 1] > 0.5, 0].astype(int) if len(lost) else lost
        if len(lost):
            if int(context.scene.frame_current) in set(lost.tolist()):
                layout.label(text=f"Frame {context.scene.frame_current}: the fit looks lost", icon="ERROR")
            shown = ", ".join(str(f) for f in lost[:6]) + (" ..." if len(lost) > 6 else "")
            layout.label(text=f"{len(lost)} frames look lost: {shown}", icon="ERROR")


CLASSES = (
    HANDHULL_PT_main,
    HANDHULL_PT_rig,
    HANDHULL_PT_cameras,
    HANDHULL_PT_silhouettes,
    HANDHULL_PT_estimate,
    HANDHULL_PT_results,
)
