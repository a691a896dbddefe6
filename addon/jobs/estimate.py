"""Blender's *Estimate Range*: a thin adapter over the engine's tracker.

:class:`EstimateRangeJob` reads the Blender state once (the armature's rig, base frame and
current pose, the cameras, the masks folder), builds the engine's
:class:`engine.tracking.sequence.SequenceJob` and steps it. The engine drives the tracking (its
lost rule, recovery, defaults and messages); the add-on keys: each frame record, as soon as it
is final, is keyed on the pose bones and its fit's outside fraction on the armature's
``handhull_outside`` property; a frame whose fit looks lost (the engine's one lost rule, the
record's ``lost``) is marked with ``handhull_lost`` = 1 (keyed; a frame that is not lost gets 0
once the property has keys, so a re-estimate clears an old mark) and listed in ``lost_frames``
for the operator's warning. A frame is keyed only once its fit has finished, so a cancelled
or failed run keeps exactly the frames finished so far. Units: engine mm and degrees in, the
armature's own channels (radians, metres) out. While a frame is fitted, the next frame's masks
are read and carved on the engine's read-ahead thread (``read_ahead=True``: reading a masks
folder touches no Blender data), so the UI's ticks carry only the fit; the tracker's
``finish()`` in the cleanup joins that thread however the job ends.

The forearm (``forearm``: ``"on"``, ``"off"``, ``"auto"``, the panel's setting in lower case) is
the engine's: ``SequenceJob`` decides it on the first frame's masks by the same rule as
``python -m engine fit/track --forearm``, and :attr:`EstimateRangeJob.rig` is its rig. When it
turns the forearm on for an armature built without one, the armature gets its forearm bone and
mesh part (:func:`addon.convert.rig.add_forearm`) as the first frame is keyed; an armature with
a forearm estimated with the forearm off gets wrist.flex = wrist.dev = 0 keyed (the pose moved
onto the armature's rig by name, ``engine.model.pose.convert_pose``).
"""

from __future__ import annotations

import time

import numpy as np

from ..convert.inputs import SINGLE, check_frames, mask_layout
from ..core import kernels
from ..core.runtime import apply_threads, engine_module
from .base import Job

#: The longest a step waits for the background compile (``addon.core.kernels``): a modal tick
#: holds the UI about this long while the kernels compile.
WAIT_TICK_S = 0.04


def frame_list_text(frames, most=8) -> str:
    """``"frame 4"`` or ``"frames 3, 5, 9"`` (the first ``most`` and how many more)."""
    frames = [int(f) for f in frames]
    text = ", ".join(str(f) for f in frames[:most])
    if len(frames) > most:
        text += f" and {len(frames) - most} more"
    return f"frame{'s' if len(frames) > 1 else ''} {text}"


class EstimateRangeJob(Job):
    """Estimate and key the rig's pose for every frame of ``frames``.

    Parameters
    ----------
    context : bpy.types.Context
    arm : bpy.types.Object
        The HandHull armature to key.
    camera_objects : list of bpy.types.Object
        Perspective cameras, read once at the start (static capture rig).
    folder : Path
        Masks: ``<camera>.png`` (one frame) or ``<camera>/<frame:06d>.png`` (a sequence).
    frames : list of int
    level, solver, max_iter, step_deg, partial : optional
        Carving and fitting settings (``engine.voxels.carve.carve``, ``engine.solvers.make_fit``);
        None leaves the engine's default (``SequenceJob`` and the solver's).
    init : (d,) float64, optional
        The first frame's start pose (default: the rig's current pose), clamped to the limits.
    forearm : {None, "on", "off", "auto"}
        Model the forearm (module doc); None keeps the armature's rig as it is.
    recover : bool
        Re-fit a frame whose fit looks lost, the engine's way (``SequenceJob``'s default
        recovery: from the last good frame, then the rest fingers at the previous global pose,
        and with the LM last its global search from the rest pose, given at least
        ``engine.tracking.sequence.RECOVERY_MIN_ITER`` iterations), keeping the best fit;
        ``recovered_frames`` lists the frames that looked lost and no longer do. False: no re-fit.

    All inputs are checked when the job is made (``HandHullError``), before anything changes.
    """

    def __init__(
        self,
        context,
        arm,
        camera_objects,
        folder,
        frames,
        level=None,
        solver=None,
        max_iter=None,
        step_deg=None,
        partial=None,
        init=None,
        recover=True,
        forearm=None,
    ):
        super().__init__(frames)
        from ..convert.inputs import engine_cameras
        from ..convert.posing import armature_base_mm, read_pose
        from ..convert.rig import rig_from_object

        self.context, self.scene, self.arm = context, context.scene, arm
        self.arm_rig = rig = rig_from_object(arm)  # the armature's; self.rig is the engine's
        self.cameras = engine_cameras(context, list(camera_objects))
        names = [c.name for c in self.cameras]
        self.layout = mask_layout(folder, names)
        check_frames(folder, names, self.layout, self.frames)
        self.folder = folder
        q = read_pose(arm, rig) if init is None else np.asarray(init, dtype=np.float64)
        context.view_layer.update()
        options = {}
        if max_iter is not None:
            options["max_iter"] = int(max_iter)
        if step_deg is not None and solver == "torque":  # the torque method's step; lm has none
            options["step_deg"] = float(step_deg)
        settings = {"recovery": "none"} if not recover else {}
        if level is not None:
            settings["level"] = int(level)
        if partial is not None:
            settings["partial"] = partial
        self.tracker = engine_module("tracking.sequence").SequenceJob(
            rig,
            self.cameras,
            self._read_masks,
            self.frames,
            solver=solver,
            solver_options=options,
            init=np.clip(q, rig.dof_min, rig.dof_max),
            base=armature_base_mm(arm),
            on_record=self._key,
            forearm=forearm,
            read_ahead=True,  # the next frame read and carved on a thread: _read_masks is bpy-free
            **settings,
        )
        self.rig = self.tracker.rig
        self.results: dict = {}
        self.recovered_frames: list = []
        self.lost_frames: list = []
        self._threads_set = False
        self.waited_s, self._wait_from = 0.0, None  # seconds waited for the background compile

    @property
    def progress(self) -> float:
        return 1.0 if self.finished or not self.frames else self.tracker.progress

    @property
    def last_hull(self):
        """The voxel hull of the frame carved last (None before the first)."""
        return self.tracker.last_hull

    def _read_masks(self, frame):
        return engine_module("capture.masks").load_masks(
            self.folder, self.cameras, frame=None if self.layout == SINGLE else frame
        )

    def _step(self):
        if kernels.preload() in kernels.BUSY:  # the kernels are being prepared: wait, a tick stays short
            if self._wait_from is None:
                self._wait_from = time.monotonic()
            kernels.wait(WAIT_TICK_S)
            return True
        if self._wait_from is not None:
            self.waited_s, self._wait_from = time.monotonic() - self._wait_from, None
        if not self._threads_set:
            apply_threads()
            self._threads_set = True
        return self.tracker.step()

    def _key(self, rec):
        """Key one final frame record (the engine's ``on_record``)."""
        from ..convert.keyframes import OUTSIDE_PROP, fcurve_keys, key_pose, key_property
        from ..convert.rig import add_forearm, has_forearm
        from ..convert.sequence import LOST_PROP

        if self.rig.has_forearm and not has_forearm(self.arm):
            self.arm_rig = add_forearm(self.arm, self.rig, context=self.context)
        q = engine_module("model.pose").convert_pose(rec.pose, self.rig, self.arm_rig)
        key_pose(self.arm, self.arm_rig, [rec.frame], q[None])
        key_property(self.arm, OUTSIDE_PROP, [rec.frame], [rec.fit.outside_fraction])
        if rec.lost or len(fcurve_keys(self.arm, f'["{LOST_PROP}"]')):
            key_property(self.arm, LOST_PROP, [rec.frame], [1.0 if rec.lost else 0.0])
        self.results[rec.frame] = rec.fit
        if rec.recovered:
            self.recovered_frames.append(rec.frame)
        if rec.lost:
            self.lost_frames.append(rec.frame)
        self.done_frames.append(rec.frame)

    @property
    def waiting_for_kernels(self) -> bool:
        """True while the job waits for the background compile (no frame started yet)."""
        return not self.finished and not self._threads_set and kernels.state() in kernels.BUSY

    def status(self) -> str:
        s = super().status()
        if self.waiting_for_kernels:
            return f"waiting for the kernels to compile (first run only), {kernels.elapsed_s():.0f} s"
        if self.lost_frames:
            s += f"; {len(self.lost_frames)} look lost ({frame_list_text(self.lost_frames)})"
        return s

    def _cleanup(self):
        if self.cancelled:
            self.tracker.cancel()
        self.tracker.finish()
        if self.done_frames:  # show the keyed pose at the current frame
            self.scene.frame_set(self.scene.frame_current)

    def result(self) -> dict:
        """``{frame: engine FitResult}`` of the finished frames."""
        return dict(self.results)
