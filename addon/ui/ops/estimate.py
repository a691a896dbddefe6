"""The Estimate step: fit the rig to the masks' voxel hull and key the pose, for the current
frame or the frame range (each frame starts from the previous estimate). Both run as long jobs
(:class:`~.base._JobOperator`): modal from the UI, synchronous from ``execute()``. Frames whose
fit looks lost are keyed all the same, marked on the armature (``handhull_lost``) and named in a
WARNING report: never reported like good ones. The panel's Forearm setting (Auto, On, Off) goes
to the engine as ``auto``/``on``/``off``; a run that modelled the forearm says so in an INFO report.
"""

from __future__ import annotations

import bpy

from ...convert import inputs
from .base import _first, _frames_from_settings, _JobOperator, _needs_rig_cameras_masks, _not_running, _refuse


class _EstimateBase(_JobOperator):
    what = "estimate"

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _first(_needs_rig_cameras_masks(context), _not_running(context)))

    def frames(self, context):
        raise NotImplementedError

    def make_job(self, context):
        from ...jobs.estimate import EstimateRangeJob

        s = inputs.settings(context)
        return EstimateRangeJob(
            context,
            inputs.rig_object(context),
            inputs.camera_objects(context),
            inputs.masks_folder(context),
            self.frames(context),
            level=s.level,
            solver=s.solver,
            max_iter=s.max_iter,
            step_deg=s.step_deg,
            forearm=s.forearm.lower(),
        )

    def report_end(self, context, job) -> set:
        result = _JobOperator.report_end(self, context, job)  # not super(): tests bind stand-ins
        rig = getattr(job, "rig", None)
        if rig is not None and rig.has_forearm and job.done_frames:
            self.report(
                {"INFO"}, f"{self.what}: forearm on (wrist.flex, wrist.dev keyed on the forearm bone)"
            )
        lost = getattr(job, "lost_frames", [])
        if lost:
            from ...jobs.estimate import frame_list_text

            self.report(
                {"WARNING"},
                f"{self.what}: the fit looks lost at {frame_list_text(lost)} (marked handhull_lost); "
                "check the masks and cameras",
            )
        return result


class HANDHULL_OT_estimate_frame(_EstimateBase, bpy.types.Operator):
    """Estimate the hand pose of the current frame from the masks and key it on the rig"""

    bl_idname = "handhull.estimate_frame"
    bl_label = "Estimate Frame"

    def frames(self, context):
        return [context.scene.frame_current]


class HANDHULL_OT_estimate_range(_EstimateBase, bpy.types.Operator):
    """Estimate and key every frame of the range (each frame starts from the previous estimate)"""

    bl_idname = "handhull.estimate_range"
    bl_label = "Estimate Range"

    def frames(self, context):
        return _frames_from_settings(context)


CLASSES = (HANDHULL_OT_estimate_frame, HANDHULL_OT_estimate_range)
