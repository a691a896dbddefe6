"""The long jobs driven directly (no event loop in background mode), the modal runner, keyframes."""

import bpy
import numpy as np
import pytest

import addon
from addon.convert import keyframes
from addon.convert.inputs import camera_objects, masks_folder, rig_object
from addon.convert.posing import apply_pose
from addon.convert.rig import hand_mesh
from addon.core import compat
from addon.jobs.base import run_job
from addon.jobs.estimate import EstimateRangeJob
from addon.jobs.modal import JobRunner
from addon.jobs.render import RenderRangeJob
from tests.helpers.addon_scene import make_scene, perturbed, state

pytestmark = pytest.mark.blender
FRAMES = [1, 2, 3, 4]


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _sequence_scene(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=4, render=False)
    ctx = bpy.context
    run_job(RenderRangeJob(ctx, camera_objects(ctx), hand_mesh(arm), masks_folder(ctx), FRAMES))
    apply_pose(arm, rig, perturbed(rig, q))
    return arm, rig, q


def _job(arm, frames=FRAMES):
    ctx = bpy.context
    return EstimateRangeJob(ctx, arm, camera_objects(ctx), masks_folder(ctx), frames, level=6, max_iter=60)


def _keyed_frames(arm):
    return keyframes.fcurve_keys(arm, '["handhull_outside"]')[:, 0].astype(int).tolist()


@pytest.mark.parametrize("k", [0, 1, 3])
def test_cancel_after_k_frames_keeps_exactly_k(tmp_path, k):
    arm, rig, _ = _sequence_scene(tmp_path)
    job = _job(arm)
    steps = 0
    while len(job.done_frames) < k:
        assert job.step()
        steps += 1
        assert 0.0 <= job.progress <= 1.0
    job.step()  # a step into frame k + 1: started, not finished, not keyed
    job.cancel()
    assert not job.step() and job.finished and job.cancelled
    assert _keyed_frames(arm) == FRAMES[:k]
    assert len(job.result()) == k and job.changed == (k > 0)
    assert "cancelled after" in job.status()
    bone = rig.bone_names[int(rig.dof_link[10])]
    keys = keyframes.fcurve_keys(arm, keyframes.bone_path(bone, "rotation_euler"), int(rig.dof_axis[10]))
    assert keys[:, 0].astype(int).tolist() == FRAMES[:k]


class FakeWM:
    def __init__(self):
        self.calls = []

    def progress_begin(self, a, b):
        self.calls.append(("begin", a, b))

    def progress_update(self, v):
        self.calls.append(("update", v))

    def progress_end(self):
        self.calls.append(("end",))


def test_modal_runner_ticks_and_esc_cancels(tmp_path):
    arm, rig, _ = _sequence_scene(tmp_path)
    job, wm, seen = _job(arm), FakeWM(), []
    runner = JobRunner(job, wm, seen.append, budget_s=0.0)  # one step per tick
    runner.start()
    assert runner.handle("MOUSEMOVE") == {"PASS_THROUGH"}
    while len(job.done_frames) < 2:
        assert runner.handle("TIMER") == {"RUNNING_MODAL"}
    assert runner.handle("ESC") == {"FINISHED"}  # frames were keyed: FINISHED, so undo can restore
    assert _keyed_frames(arm) == FRAMES[:2]
    assert wm.calls[0] == ("begin", 0, 100) and wm.calls[-1] == ("end",)
    ups = [c[1] for c in wm.calls if c[0] == "update"]
    assert ups == sorted(ups) and 0 < max(ups) <= 100  # rises
    assert all(0 <= v <= 1 for v in seen)


def test_modal_runner_esc_before_any_frame_changes_nothing(tmp_path):
    arm, rig, _ = _sequence_scene(tmp_path)
    before = state()
    job = _job(arm)
    runner = JobRunner(job, FakeWM())
    runner.start()
    assert runner.handle("ESC") == {"CANCELLED"}
    assert state() == before and arm.animation_data is None


def test_runner_runs_to_the_end(tmp_path):
    arm, rig, _ = _sequence_scene(tmp_path)
    job = _job(arm)
    runner = JobRunner(job, FakeWM(), budget_s=10.0)
    runner.start()
    result = {"RUNNING_MODAL"}
    while result == {"RUNNING_MODAL"}:
        result = runner.handle("TIMER")
    assert result == {"FINISHED"} and _keyed_frames(arm) == FRAMES and job.progress == 1.0


def test_failed_range_keeps_the_finished_frames(tmp_path):
    arm, rig, _ = _sequence_scene(tmp_path)
    job = _job(arm)
    (masks_folder(bpy.context) / "cam02" / "000003.png").write_bytes(b"not a png")
    assert run_job(job).keys() == {1, 2}
    assert job.error and "000003.png" in job.error and _keyed_frames(arm) == [1, 2]
    assert "failed after 2 of 4 frames" in job.status()


def test_failed_range_through_the_operator_reports_and_keeps(tmp_path):
    arm, rig, _ = _sequence_scene(tmp_path)
    s = bpy.context.scene.handhull
    s.frame_start, s.frame_end = 1, 4
    (masks_folder(bpy.context) / "cam01" / "000004.png").write_bytes(b"")
    with pytest.raises(RuntimeError, match="failed after 3 of 4 frames"):
        bpy.ops.handhull.estimate_range()
    assert _keyed_frames(arm) == [1, 2, 3] and not s.running


def test_render_job_restores_the_frame(tmp_path):
    arm, rig, _ = make_scene(tmp_path, count=2, render=False)
    bpy.context.scene.frame_set(42)
    ctx = bpy.context
    job = RenderRangeJob(ctx, camera_objects(ctx), hand_mesh(arm), masks_folder(ctx), [5, 6, 7])
    assert job.step() and ctx.scene.frame_current == 5
    job.cancel()
    assert not job.step() and ctx.scene.frame_current == 42
    assert [p.name for p in job.result()] == ["000005.png", "000005.png"]


# -- keyframes --------------------------------------------------------------------------------


def test_write_keys_merges_and_replaces():
    obj = bpy.data.objects.new("o", None)
    bpy.context.scene.collection.objects.link(obj)
    action, slot, cb = keyframes.ensure_channelbag(obj)
    assert obj.animation_data.action == action and compat.assigned_slot(obj) == slot
    assert (slot is None) != compat.slotted_actions()  # a slot exactly where Blender has them (4.4+)
    keyframes.write_keys(cb, "location", 1, [3, 1], [30.0, 10.0], group="g")
    keyframes.write_keys(cb, "location", 1, [2, 3], [20.0, 33.0], group="g")
    keys = keyframes.fcurve_keys(obj, "location", 1)
    assert keys.tolist() == [[1, 10], [2, 20], [3, 33]]
    assert cb.fcurves.find("location", index=1).group.name == "g"
    bpy.context.scene.frame_set(2)
    assert obj.location[1] == pytest.approx(20.0)
    assert keyframes.ensure_channelbag(obj)[0] == action  # reused, not duplicated
    assert len(bpy.data.actions) == 1


def test_key_pose_round_trip(tmp_path):
    bpy.ops.handhull.add_rig()
    arm = rig_object(bpy.context)
    from addon.convert.rig import rig_from_object

    rig = rig_from_object(arm)
    rng = np.random.default_rng(0)
    poses = rng.uniform(rig.dof_min, rig.dof_max, (3, rig.n_dofs))
    poses[:, :3] = rng.uniform(-50, 50, (3, 3))
    keyframes.key_pose(arm, rig, [1, 5, 9], poses)
    for f, p in zip([1, 5, 9], poses):
        assert np.abs(keyframes.keyed_pose(arm, rig, f) - p).max() < 1e-3
        bpy.context.scene.frame_set(f)
        from addon.convert.posing import read_pose

        assert np.abs(read_pose(arm, rig) - p).max() < 1e-3  # Blender evaluates the keys
    keyframes.key_property(arm, "handhull_outside", [1, 5], [0.1, 0.2])
    assert np.allclose(keyframes.fcurve_keys(arm, '["handhull_outside"]'), [[1, 0.1], [5, 0.2]])


def test_a_lost_frame_is_fitted_again_from_rest(tmp_path):
    from addon.convert.posing import read_pose

    arm, rig, q = make_scene(tmp_path, count=6, render=False)
    ctx = bpy.context
    run_job(RenderRangeJob(ctx, camera_objects(ctx), hand_mesh(arm), masks_folder(ctx), [1]))
    turned = q.copy()  # a start turned 180 deg: tracking from it cannot find the hand
    k = rig.dof_index("global.rz")
    turned[k] = turned[k] + 180.0 if turned[k] < 0 else turned[k] - 180.0
    jobs = {}
    for recover in (False, True):
        jobs[recover] = EstimateRangeJob(
            ctx,
            arm,
            camera_objects(ctx),
            masks_folder(ctx),
            [1],
            level=7,
            solver="lm",
            init=turned,
            recover=recover,
        )
        run_job(jobs[recover])
        assert jobs[recover].error is None
    finger = rig.dof_link != 0
    lost, found = jobs[False].result()[1], jobs[True].result()[1]
    assert jobs[False].recovered_frames == [] and jobs[True].recovered_frames == [1]
    assert np.median(np.abs(found.pose - q)[finger]) < 3.0 < np.median(np.abs(lost.pose - q)[finger])
    bpy.context.scene.frame_set(1)
    assert np.allclose(read_pose(arm, rig), found.pose, atol=1e-3)  # the keyed pose is the recovered one
