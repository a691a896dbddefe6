"""*Fit Hand Shape*: ``handhull.fit_hand_shape`` estimates the person's own hand from the frame
range's masks (a calibration motion: open and spread, then a slow fist; ``engine shape``) and
gives the rig that shape.

A thin adapter over :func:`engine.shape.fit_shape`: the Blender state (the rig's file, side and
hand length, the cameras, the masks folder, the panel's frame range, level and forearm mode) is
read once, every input is checked before the fit, the rig file is written atomically
(:func:`engine.shape.write_rig`) and only then the armature reshaped
(:func:`addon.convert.rig.reshape_rig`: keys kept, checked before any change). The fit blocks
Blender for its duration (about a minute for 8 cameras at 640x480); the console shows its
iterations.
"""

from __future__ import annotations

import sys
from pathlib import Path

import bpy
from bpy.props import StringProperty

from ...convert import inputs
from ...core.runtime import engine_module
from .base import _first, _frames_from_settings, _needs_rig_cameras_masks, _not_running, _refuse, _Reporting


def default_path(context, arm) -> str:
    """``<blend folder>/<armature name>_shape.toml``; empty for an unsaved file."""
    if not bpy.data.filepath:
        return ""
    return str(Path(bpy.path.abspath("//")) / f"{bpy.path.clean_name(arm.name)}_shape.toml")


class HANDHULL_OT_fit_hand_shape(_Reporting, bpy.types.Operator):
    """Estimate the person's hand shape from the frame range (a calibration motion: open and
    spread, then a slow fist) and give the rig that shape (writes a rig file)"""

    bl_idname = "handhull.fit_hand_shape"
    bl_label = "Fit Hand Shape"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(
        name="Rig file",
        subtype="FILE_PATH",
        description="Where the person's rig file (.toml) goes (default: beside the .blend file)",
        default="",
    )

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _first(_needs_rig_cameras_masks(context), _not_running(context)))

    def execute(self, context):
        return self.guard(lambda: self._run(context))

    def _run(self, context):
        from ...convert.rig import has_forearm, reshape_rig, rig_from_object

        errors = engine_module("errors")
        arm = inputs.rig_object(context)
        s = inputs.settings(context)
        path = bpy.path.abspath(self.filepath) if self.filepath else default_path(context, arm)
        if not path:
            raise errors.HandHullError("save the .blend file first, or give the rig file's path")
        path = Path(path)
        if path.suffix != ".toml":
            raise errors.HandHullError(f"the rig file must end in .toml: {path}")
        if not path.parent.is_dir():
            raise errors.HandHullError(f"the rig file's folder {path.parent} does not exist")
        rig = rig_from_object(arm)
        cams = inputs.engine_cameras(context)
        folder = inputs.masks_folder(context)
        names = [c.name for c in cams]
        if inputs.mask_layout(folder, names) != "sequence":
            raise errors.MaskError(
                f"Fit Hand Shape needs a sequence of masks (<camera>/<frame:06d>.png in {folder}) "
                "of the calibration motion; render or cut the frame range first"
            )
        frames = _frames_from_settings(context)
        min_frames = engine_module("shape.fit").MIN_FRAMES
        if len(frames) < min_frames:
            raise errors.HandHullError(
                f"the frame range has {len(frames)} frames: the shape fit needs at least {min_frames}"
            )
        inputs.check_frames(folder, names, "sequence", frames)
        load_masks = engine_module("capture.masks").load_masks
        masks = [load_masks(folder, cams, frame=f) for f in frames]
        on = engine_module("capture.border").resolve_forearm(s.forearm.lower(), masks[0])
        if on and not rig.optional_links:
            raise errors.RigError(f"rig {rig.name} has no forearm: set Forearm to Off or Auto")
        shape_mod = engine_module("shape")
        res = shape_mod.fit_shape(
            masks,
            cams,
            base=rig.source,
            side=rig.side,
            hand_length_mm=rig.hand_length_mm,
            forearm=bool(on),
            level=int(s.level),
            progress=lambda i, cost: print(
                f"handhull: hand shape iteration {i}, {cost:.3f}", file=sys.stderr
            ),
        )
        comment = (
            f"HandHull rig fitted by Blender's Fit Hand Shape from {folder}, frames {frames[0]}-{frames[-1]}"
        )
        shape_mod.write_rig(res.shape, path, comment=comment, overwrite=True)
        new = engine_module("model.rig").load_rig(path, side=rig.side, forearm=has_forearm(arm))
        reshape_rig(arm, new, context=context)
        print(res.summary(), file=sys.stderr)
        lost = sum(bool(x) for x in res.lost)
        self.report(
            {"WARNING" if lost else "INFO"},
            f"hand shape from {len(res.frames)} frames ({lost} look lost), hand length "
            f"{new.hand_length_mm:.1f} mm; wrote {path} and reshaped {arm.name}",
        )


CLASSES = (HANDHULL_OT_fit_hand_shape,)
