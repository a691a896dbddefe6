"""The Rig step: ``handhull.add_rig`` builds the hand rig (armature + skinned mesh) at the 3D cursor,
with its forearm bone when asked (``forearm``; the panel asks when the Forearm setting is On)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty

from ...convert import inputs
from ...core.runtime import engine_module
from .base import _object_mode, _refuse, _Reporting


class HANDHULL_OT_add_rig(_Reporting, bpy.types.Operator):
    """Add a HandHull hand rig (armature + skinned mesh) at the 3D cursor"""

    bl_idname = "handhull.add_rig"
    bl_label = "Add Hand Rig"
    bl_options = {"REGISTER", "UNDO"}

    side: EnumProperty(name="Side", items=[("R", "Right", ""), ("L", "Left", "")], default="R")
    hand_length_mm: FloatProperty(name="Hand length (mm)", default=189.0, min=100.0, max=300.0)
    forearm: BoolProperty(
        name="Forearm",
        default=False,
        description="Also build the forearm bone (wrist.flex, wrist.dev); Estimate adds it when it "
        "turns the forearm on",
    )

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _object_mode(context))

    def execute(self, context):
        def run():
            from ...convert.rig import build_rig

            rig = engine_module("model.rig").load_rig(
                "hand31", side=self.side, hand_length_mm=self.hand_length_mm, forearm=self.forearm
            )
            arm, _ = build_rig(rig, context=context)
            for o in context.view_layer.objects:
                o.select_set(False)
            arm.select_set(True)
            context.view_layer.objects.active = arm
            inputs.settings(context).rig = arm
            self.report({"INFO"}, f"added rig {arm.name} ({rig.n_dofs} DOF)")

        return self.guard(run)


CLASSES = (HANDHULL_OT_add_rig,)
