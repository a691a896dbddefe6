"""Estimate Frame with the forearm: the panel's Forearm setting reaches the engine's tracker. On
the masks of a generated subject whose bare forearm runs out of the pictures, Auto turns the
forearm on (the armature gets its forearm bone, wrist.flex and wrist.dev keyed) and fits the
fingers better than Off; on the rig's own hand (no arm) Auto leaves it off and the armature as it
was. Small case: 6 cameras 200 x 150, octree level 7, from the rest pose."""

import dataclasses

import bpy
import numpy as np
import pytest

import addon
from addon.convert.inputs import camera_objects, engine_cameras, rig_object
from addon.convert.keyframes import fcurve_keys
from addon.convert.posing import apply_pose, armature_base_mm, read_pose
from addon.convert.rig import has_forearm, rig_from_object
from addon.jobs.estimate import EstimateRangeJob
from engine.capture.masks import save_masks
from engine.errors import HandHullError
from engine.synth.poses import make_pose
from engine.synth.subjects import FOREARM_START_MM, matching_hand_length, random_subject, subject_masks
from tests.helpers.addon_scene import make_scene

pytestmark = pytest.mark.blender
#: The case: subject seed, pose class and index, the subject's wrist (flexion, deviation in its own
#: convention: the rig's wrist.flex is minus the first). Measured on 9 such cases (seeds 1-9,
#: natural, fist, point and open poses, wrists within +-40 / -20..15 deg), finger median error
#: with Auto / Off: 1.1-12.1 / 2.0-20.7 deg; Auto was better in 8 and worse in one (2.67 against
#: 2.28). This one: Auto 2.34, Off 8.14 deg; the wrist within 1.7 deg (on the arm of sessions 3-6;
#: with the simulator's default arm since, which meets the hand: Auto 2.18, Off 4.55, the wrist
#: within 2.7 deg; with the arm random_subject now draws for seed 5 the wrist was 5.0 deg off).
SEED, POSE_CLASS, POSE_INDEX, WRIST = 5, "natural", 1, (21.94, -3.52)
#: Bound on the estimated wrist against the truth with Auto (deg): about 2x the measured 2.7.
WRIST_TOL_DEG = 5.0


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _finger_median(est, truth):
    return float(np.median(np.abs(est[6:31] - truth[6:31])))


def test_auto_turns_the_forearm_on_for_an_arm_in_view(tmp_path):
    # the hand of SEED with the simulator's default arm (engine.synth.subjects: the arms that
    # random_subject draws differ; this test is about the setting reaching the engine)
    sub = dataclasses.replace(
        random_subject(SEED, forearm=True),
        arm_start_mm=FOREARM_START_MM,
        arm_wrist_scale=(1.0, 1.0),
        arm_far_scale=(1.0, 1.0),
    )
    scene = bpy.context.scene
    scene.cursor.location = (0.05, -0.02, 0.01)
    assert bpy.ops.handhull.add_rig(side="R", hand_length_mm=matching_hand_length(sub)) == {"FINISHED"}
    assert bpy.ops.handhull.add_camera_rig(count=6, width=200, height=150) == {"FINISHED"}
    arm = rig_object(bpy.context)
    bpy.context.view_layer.update()
    cams = engine_cameras(bpy.context)
    q = make_pose(sub.rig, POSE_CLASS, POSE_INDEX, seed=SEED)
    save_masks(tmp_path / "masks", cams, subject_masks(sub, q, cams, WRIST, base=armature_base_mm(arm)))
    s = scene.handhull
    s.masks_dir, s.level = str(tmp_path / "masks"), 7
    assert s.forearm == "AUTO"  # the default
    errors = {}
    for mode in ("OFF", "AUTO"):  # Off first: the armature is still the hand alone
        s.forearm = mode
        rig = rig_from_object(arm)
        apply_pose(arm, rig, rig.zero_pose())  # from the rest pose
        assert bpy.ops.handhull.estimate_frame() == {"FINISHED"}
        rig = rig_from_object(arm)
        est = read_pose(arm, rig)
        errors[mode] = _finger_median(est, q)
        if mode == "OFF":
            assert not has_forearm(arm) and rig.n_dofs == 31 and len(arm.data.bones) == 20
    print(f"\nfinger median error: Auto {errors['AUTO']:.2f}, Off {errors['OFF']:.2f} deg")
    assert has_forearm(arm) and rig.has_forearm and "forearm.R" in arm.data.bones
    wrist = est[rig.dof_index("wrist.flex")], est[rig.dof_index("wrist.dev")]
    print(f"wrist {wrist[0]:.2f}, {wrist[1]:.2f} for {-WRIST[0]:.2f}, {WRIST[1]:.2f}")
    assert abs(wrist[0] + WRIST[0]) < WRIST_TOL_DEG and abs(wrist[1] - WRIST[1]) < WRIST_TOL_DEG
    keys = fcurve_keys(arm, 'pose.bones["forearm.R"].rotation_euler', 0)
    assert keys[:, 0].tolist() == [float(scene.frame_current)]
    assert errors["AUTO"] <= errors["OFF"]


def test_auto_leaves_the_rigs_own_hand_alone(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=6, level=6)  # the rig's own hand: no arm in view
    ctx = bpy.context
    job = EstimateRangeJob(
        ctx, arm, camera_objects(ctx), tmp_path / "masks", [ctx.scene.frame_current], forearm="auto"
    )
    assert not job.rig.has_forearm
    ctx.scene.handhull.forearm = "AUTO"
    assert bpy.ops.handhull.estimate_frame() == {"FINISHED"}
    assert not has_forearm(arm) and len(arm.data.bones) == 20 and rig_from_object(arm).n_dofs == 31
    assert np.abs(read_pose(arm, rig)[6:] - q[6:]).mean() < 2.0  # and it still fits the hand
    for bad in ("sometimes", "AUTO", True):
        with pytest.raises(HandHullError, match="forearm must be one of on, off, auto"):
            EstimateRangeJob(ctx, arm, camera_objects(ctx), tmp_path / "masks", [1], forearm=bad)
