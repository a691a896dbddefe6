"""Operators of the real-camera path: calibrate a rig, cut silhouettes, preview one camera's cut.

*Calibrate* and *Cut Silhouettes* are long jobs (:mod:`addon.jobs.realcams`): modal from the UI
(progress in the panel and the status bar, Esc cancels and nothing is written), synchronous from
``execute()``.

Blender state in, engine calls, Blender state out: ``engine.cameras.calib`` writes ``cameras.json``
and the cameras are imported with ``addon.convert.cameras.cameras_to_blender`` (into the "HandHull
cameras" collection); ``engine.capture.silhouettes`` writes masks into the panel's Masks folder;
the preview puts one camera's image with its mask overlaid into the image datablock "HandHull
silhouette".
Settings live on ``scene.handhull`` (``calib_images_dir``, ``board_file``, ``images_dir``,
``plates_dir``, ``preview_camera``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import bpy
import numpy as np

from ...convert import inputs
from ...core.runtime import engine_module
from .base import _first, _JobOperator, _not_running, _refuse, _Reporting

PREVIEW_IMAGE = "HandHull silhouette"


def _path(text):
    return Path(bpy.path.abspath(text)) if text else None


def _why_no_dir(text, what):
    p = _path(text)
    if p is None:
        return f"Set the {what} folder first"
    if not p.is_dir():
        return f"The {what} folder {p} does not exist"
    return None


class HANDHULL_OT_calibrate(_JobOperator, bpy.types.Operator):
    """Calibrate the cameras from ChArUco board images (<folder>/<camera>/...) and import them"""

    bl_idname = "handhull.calibrate"
    bl_label = "Calibrate Cameras"
    bl_options = {"REGISTER", "UNDO"}
    what = "calibrate"

    @classmethod
    def poll(cls, context):
        s = inputs.settings(context)
        why = _why_no_dir(s.calib_images_dir, "board images") or (
            None if s.board_file else "Set the board file (board.json) first"
        )
        return _refuse(cls, _first(why, _not_running(context)))

    def make_job(self, context):
        from ...jobs.realcams import CalibrateJob

        s = inputs.settings(context)

        def import_into(cams):
            from ...convert.cameras import cameras_to_blender
            from .cameras import _camera_collection

            coll = _camera_collection(context)
            objs = cameras_to_blender(cams, context.scene, collection=coll, allow_distortion=True)
            inputs.settings(context).camera_collection = coll
            return objs

        folder = _path(s.calib_images_dir)
        return CalibrateJob(folder, _path(s.board_file), folder / "cameras.json", import_into)

    def log(self, job):
        print(f"handhull: {self.what}: {job.status()}", file=sys.stderr, flush=True)


class HANDHULL_OT_cut_silhouettes(_JobOperator, bpy.types.Operator):
    """Cut masks from camera images against clean plates into the Masks folder"""

    bl_idname = "handhull.cut_silhouettes"
    bl_label = "Cut Silhouettes"
    bl_options = {"REGISTER"}
    what = "cut silhouettes"

    @classmethod
    def poll(cls, context):
        s = inputs.settings(context)
        why = (
            _why_no_dir(s.images_dir, "camera images")
            or _why_no_dir(s.plates_dir, "clean plates")
            or inputs.why_no_masks_folder(context)
        )
        return _refuse(cls, _first(why, _not_running(context)))

    def make_job(self, context):
        from ...jobs.realcams import CutSilhouettesJob

        s = inputs.settings(context)
        return CutSilhouettesJob(_path(s.images_dir), inputs.masks_folder(context), _path(s.plates_dir))

    def log(self, job):
        print(f"handhull: {self.what}: {job.status()}", file=sys.stderr, flush=True)


def _camera_name(context):
    s = inputs.settings(context)
    if s.preview_camera is not None:
        return s.preview_camera.name
    cams = inputs.camera_objects(context)
    return cams[0].name if cams else None


def preview_pixels(image, mask) -> np.ndarray:
    """Blender float RGBA rows (bottom-up) of the overlay of ``mask`` on BGR ``image``."""
    over = engine_module("capture.silhouettes").overlay(image, mask)
    h, w = mask.shape
    rgba = np.ones((h, w, 4), np.float32)
    rgba[..., :3] = over[::-1, :, ::-1] / 255.0
    return rgba


class HANDHULL_OT_preview_silhouette(_Reporting, bpy.types.Operator):
    """Cut the picked camera's image of the current frame and show the mask over it"""

    bl_idname = "handhull.preview_silhouette"
    bl_label = "Preview Silhouette"

    @classmethod
    def poll(cls, context):
        s = inputs.settings(context)
        why = _why_no_dir(s.images_dir, "camera images") or _why_no_dir(s.plates_dir, "clean plates")
        if why is None and _camera_name(context) is None:
            why = "Pick a camera first"
        return _refuse(cls, why)

    def execute(self, context):
        def run():
            sil = engine_module("capture.silhouettes")
            s = inputs.settings(context)
            name = _camera_name(context)
            sources = sil.find_sources(_path(s.images_dir))
            if name not in sources:
                raise engine_module("errors").MaskError(
                    f"camera {name!r} has no images in {_path(s.images_dir)} (found {', '.join(sources)})"
                )
            src = sources[name]
            frame = 0 if src.kind == "single" else context.scene.frame_current
            try:
                image = src.read(frame)
            finally:
                src.close()
            plate = sil.load_plates(_path(s.plates_dir), [name])[name]
            mask = sil.cut(image, plate)
            h, w = mask.shape
            img = bpy.data.images.get(PREVIEW_IMAGE)
            if img is not None and tuple(img.size) != (w, h):
                bpy.data.images.remove(img)
                img = None
            if img is None:
                img = bpy.data.images.new(PREVIEW_IMAGE, w, h, alpha=False)
            img.pixels.foreach_set(preview_pixels(image, mask).ravel())
            img.update()
            img["handhull_camera"] = name
            img.preview_ensure()
            self.report({"INFO"}, f"{name}: {100 * float((mask > 0).mean()):.2f} % of the image is hand")

        return self.guard(run)


CLASSES = (HANDHULL_OT_calibrate, HANDHULL_OT_cut_silhouettes, HANDHULL_OT_preview_silhouette)
