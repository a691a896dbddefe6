"""Estimate Range is the engine's tracker: same poses, same recovery, keyed frame by frame."""

import bpy
import numpy as np
import pytest

import addon
from addon.convert import keyframes
from addon.convert.inputs import camera_objects, engine_cameras, masks_folder
from addon.convert.posing import apply_pose, armature_base_mm, read_pose
from addon.convert.rig import hand_mesh, rig_from_object
from addon.jobs.base import run_job
from addon.jobs.estimate import EstimateRangeJob
from addon.jobs.render import RenderRangeJob
from engine.tracking.sequence import RECOVERY_MIN_ITER, SequenceJob
from tests.helpers.addon_scene import make_scene, perturbed

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _scene(tmp_path, frames, count):
    arm, rig, q = make_scene(tmp_path, count=count, render=False)
    ctx = bpy.context
    run_job(RenderRangeJob(ctx, camera_objects(ctx), hand_mesh(arm), masks_folder(ctx), frames))
    return arm, rig, q


def _engine_run(arm, init, frames, **kw):
    """The engine's tracker on the scene's masks, set up by hand from the Blender state."""
    ctx = bpy.context
    ctx.view_layer.update()
    rig = rig_from_object(arm)
    job = SequenceJob(
        rig,
        engine_cameras(ctx, camera_objects(ctx)),
        masks_folder(ctx),
        frames,
        init=init,
        base=armature_base_mm(arm),
        **kw,
    )
    while job.step():
        pass
    return job.result()


def test_estimate_range_keys_the_engine_trackers_poses(tmp_path):
    frames = [1, 2, 3, 4]
    arm, rig, q = _scene(tmp_path, frames, count=4)
    apply_pose(arm, rig, perturbed(rig, q))
    bpy.context.view_layer.update()
    start = np.clip(read_pose(arm, rig), rig.dof_min, rig.dof_max)
    ctx = bpy.context
    job = EstimateRangeJob(ctx, arm, camera_objects(ctx), masks_folder(ctx), frames, level=6, max_iter=60)
    assert isinstance(job.tracker, SequenceJob)
    run_job(job)
    assert job.error is None and job.done_frames == frames
    ref = _engine_run(arm, start, frames, level=6, solver_options={"max_iter": 60})
    assert ref.frames.tolist() == frames
    got = job.result()
    for f, rec in zip(frames, ref.records):
        assert np.array_equal(got[f].pose, rec.pose)  # the very same fit, not a look-alike
        assert got[f].outside_fraction == rec.fit.outside_fraction
        assert np.abs(keyframes.keyed_pose(arm, rig, f) - rec.pose).max() < 1e-3  # keys: float32
    outside = keyframes.fcurve_keys(arm, '["handhull_outside"]')
    assert outside[:, 0].tolist() == frames
    assert np.allclose(outside[:, 1], [r.fit.outside_fraction for r in ref.records], atol=1e-6)
    assert job.recovered_frames == [int(f) for f in ref.frames[ref.recovered]]


def test_estimate_range_reads_and_carves_the_next_frame_off_the_main_thread(tmp_path, monkeypatch):
    import threading

    frames = [1, 2, 3]
    arm, rig, q = _scene(tmp_path, frames, count=4)
    threads = []
    read = EstimateRangeJob._read_masks

    def spy(self, frame):
        threads.append((frame, threading.current_thread().name))
        return read(self, frame)

    monkeypatch.setattr(EstimateRangeJob, "_read_masks", spy)
    ctx = bpy.context
    ctx.view_layer.update()
    start = np.clip(read_pose(arm, rig), rig.dof_min, rig.dof_max)
    job = EstimateRangeJob(ctx, arm, camera_objects(ctx), masks_folder(ctx), frames, level=6, max_iter=60)
    run_job(job)
    assert job.error is None and job.done_frames == frames
    main = threading.current_thread().name
    assert [f for f, _ in threads] == frames  # each frame read once, in order
    assert threads[0][1] == main and all(name == "handhull-read-ahead" for _, name in threads[1:])
    assert not [t for t in threading.enumerate() if t.name == "handhull-read-ahead"]  # joined
    ref = _engine_run(arm, start, frames, level=6, solver_options={"max_iter": 60}, read_ahead=False)
    for f, rec in zip(frames, ref.records):  # the hull carved ahead is the hull carved in turn
        assert np.array_equal(job.result()[f].pose, rec.pose)


def test_a_lost_frame_is_recovered_the_same_way(tmp_path):
    arm, rig, q = _scene(tmp_path, [1], count=6)
    turned = q.copy()  # a start turned 180 deg: only the LM's global search finds the hand
    k = rig.dof_index("global.rz")
    turned[k] = turned[k] + 180.0 if turned[k] < 0 else turned[k] - 180.0
    ctx = bpy.context
    job = EstimateRangeJob(
        ctx, arm, camera_objects(ctx), masks_folder(ctx), [1], level=7, solver="lm", max_iter=60, init=turned
    )
    run_job(job)
    assert job.error is None
    ref = _engine_run(arm, turned, [1], level=7, solver="lm", solver_options={"max_iter": 60})
    rec = ref.records[0]
    # lost from the turned start, recovered by the search, which got more than the 60-iteration cap
    assert rec.recovered and not rec.lost and rec.init == "search"
    assert 60 < rec.iterations <= RECOVERY_MIN_ITER
    mine = job.tracker.records[0]
    assert (mine.recovered, mine.lost, mine.init, mine.iterations) == (True, False, "search", rec.iterations)
    assert job.recovered_frames == [1]
    assert np.array_equal(job.result()[1].pose, rec.pose)
    assert np.median(np.abs(rec.pose - q)[rig.dof_link != 0]) < 3.0
    bpy.context.scene.frame_set(1)
    assert np.allclose(read_pose(arm, rig), rec.pose, atol=1e-3)  # the recovered pose is the keyed one


def test_an_empty_frame_fails_with_the_engines_message_and_keeps_the_rest(tmp_path):
    import cv2

    frames = [1, 2, 3]
    arm, rig, q = _scene(tmp_path, frames, count=4)
    ctx = bpy.context
    blank = masks_folder(ctx) / "cam01" / "000003.png"
    cv2.imwrite(str(blank), np.zeros_like(cv2.imread(str(blank), cv2.IMREAD_GRAYSCALE)))
    job = EstimateRangeJob(ctx, arm, camera_objects(ctx), masks_folder(ctx), frames, level=6, max_iter=60)
    assert run_job(job).keys() == {1, 2}
    assert job.error.startswith("frame 3: the voxel model is empty (no voxel inside every silhouette)")
    assert "failed after 2 of 3 frames: frame 3" in job.status()
    assert keyframes.fcurve_keys(arm, '["handhull_outside"]')[:, 0].tolist() == [1, 2]
