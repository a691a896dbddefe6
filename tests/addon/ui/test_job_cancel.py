"""The long-job operators' modal path without an event loop: start, tick, finish, and Blender's
``cancel()`` (file load, window closed) that must leave no job marked as running.

Blender makes operator instances only inside an operator call, so :class:`StandIn` plays one: the
operator class's own Python methods bound to a plain object, with a recording ``report``. The
window manager is :class:`FakeWM` (headless Blender has no window to put a timer on).
"""

import bpy
import pytest

import addon
from addon.convert import keyframes
from addon.convert.posing import apply_pose
from addon.ui.ops.base import RUNNING
from addon.ui.ops.estimate import HANDHULL_OT_estimate_range
from addon.ui.ops.silhouettes import HANDHULL_OT_render_silhouettes_range
from tests.helpers.addon_scene import make_scene, perturbed
from tests.helpers.modal import TIMER, StandIn, start_modal

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


@pytest.fixture(autouse=True)
def no_job_left():
    RUNNING.clear()
    yield
    RUNNING.clear()


def _outside_keys(arm):
    return keyframes.fcurve_keys(arm, '["handhull_outside"]')[:, 0].astype(int).tolist()


def _range_scene(tmp_path, frames=(1, 2, 3)):
    arm, rig, q = make_scene(tmp_path, count=4, render=False)
    s = bpy.context.scene.handhull
    s.frame_start, s.frame_end = frames[0], frames[-1]
    assert bpy.ops.handhull.render_silhouettes_range() == {"FINISHED"}
    apply_pose(arm, rig, perturbed(rig, q))  # the estimate starts off the true pose
    return arm


def test_render_range_runs_modal_to_the_end(tmp_path):
    make_scene(tmp_path, count=2, render=False)
    scene, s = bpy.context.scene, bpy.context.scene.handhull
    s.frame_start, s.frame_end = 3, 5
    scene.frame_set(9)
    op, wm, job = start_modal(HANDHULL_OT_render_silhouettes_range)
    assert not bpy.ops.handhull.estimate_frame.poll()  # one job at a time
    result = {"RUNNING_MODAL"}
    for _ in range(100):
        result = op.modal(bpy.context, TIMER)
        if result != {"RUNNING_MODAL"}:
            break
    assert result == {"FINISHED"} and job.done_frames == [3, 4, 5] and not job.cancelled
    assert wm.removed == wm.timers and wm.progress[0] == "begin" and wm.progress[-1] == "end"
    assert RUNNING == [] and not s.running and s.progress == 0.0
    assert s.status == "render: 3 of 3 frames" and scene.frame_current == 9
    assert [k for k, _ in op.reports] == [{"INFO"}]
    assert sorted(p.name for p in (tmp_path / "masks" / "cam01").iterdir()) == [
        "000003.png",
        "000004.png",
        "000005.png",
    ]


def test_cancel_stops_the_estimate_and_frees_the_operators(tmp_path):
    arm = _range_scene(tmp_path)
    scene, s = bpy.context.scene, bpy.context.scene.handhull
    scene.frame_set(7)
    op, wm, job = start_modal(HANDHULL_OT_estimate_range)
    # one step per tick: with the default 50 ms budget a fast machine finishes all three frames in
    # the first tick (the three small frames take under 50 ms once the kernels are compiled)
    op._runner.budget_s = 0.0
    for _ in range(10000):  # tick until one frame is keyed and the next one is under way
        assert op.modal(bpy.context, TIMER) == {"RUNNING_MODAL"}
        if job.done_frames:
            break
    assert job.done_frames == [1] and not job.finished
    assert not bpy.ops.handhull.render_silhouettes_range.poll()
    with pytest.raises(RuntimeError, match="A HandHull job is running"):
        bpy.ops.handhull.estimate_frame()

    assert HANDHULL_OT_estimate_range.cancel(op, bpy.context) is None  # Blender aborts the modal op
    assert job.finished and job.cancelled and job.done_frames == [1]
    assert _outside_keys(arm) == [1]  # the finished frame is kept, the one under way is not keyed
    assert RUNNING == [] and not s.running and s.progress == 0.0
    assert s.status == "estimate: cancelled after 1 of 3 frames (those are kept)"
    assert wm.removed == wm.timers and wm.progress[-1] == "end"
    assert op.reports == [({"WARNING"}, "estimate cancelled after 1 of 3 frames (those are kept)")]
    assert scene.frame_current == 7

    HANDHULL_OT_estimate_range.cancel(op, bpy.context)  # a second cancel is a no-op
    assert len(wm.removed) == 1 and len(op.reports) == 1
    # every job operator may start again, in this process
    assert bpy.ops.handhull.estimate_frame.poll() and bpy.ops.handhull.render_silhouettes_range.poll()
    s.frame_start, s.frame_end = 2, 2
    assert bpy.ops.handhull.render_silhouettes_range() == {"FINISHED"}


def test_cancel_before_any_frame_changes_nothing(tmp_path):
    make_scene(tmp_path, count=2, render=False)
    s = bpy.context.scene.handhull
    s.frame_start, s.frame_end = 1, 2
    op, wm, job = start_modal(HANDHULL_OT_render_silhouettes_range)
    HANDHULL_OT_render_silhouettes_range.cancel(op, bpy.context)
    assert job.cancelled and job.done_frames == [] and not (tmp_path / "masks").exists()
    assert RUNNING == [] and not s.running and wm.removed == wm.timers
    assert s.status == "render: cancelled after 0 of 2 frames (those are kept)"


def test_cancel_frees_the_operators_even_if_the_cleanup_fails(tmp_path):
    make_scene(tmp_path, count=2, render=False)
    s = bpy.context.scene.handhull
    s.frame_start, s.frame_end = 1, 3
    op, wm, job = start_modal(HANDHULL_OT_render_silhouettes_range)

    def gone():  # what a job sees when the file it worked on is being unloaded
        raise ReferenceError("StructRNA of type Scene has been removed")

    job._cleanup = gone
    with pytest.raises(ReferenceError, match="has been removed"):
        HANDHULL_OT_render_silhouettes_range.cancel(op, bpy.context)
    assert RUNNING == [] and not s.running and wm.removed == wm.timers
    assert bpy.ops.handhull.render_silhouettes_range.poll()


def test_cancel_without_a_modal_job_does_nothing(tmp_path):
    make_scene(tmp_path, count=2, render=False)
    op = StandIn(HANDHULL_OT_estimate_range)
    assert HANDHULL_OT_estimate_range.cancel(op, bpy.context) is None
    assert op.reports == [] and RUNNING == [] and bpy.context.scene.handhull.status == ""
