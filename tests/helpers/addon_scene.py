"""Helpers for the operator tests: a small rig-and-cameras scene built through the operators,
the starts of the estimate tests and the check of an estimate against its truth and its start."""

import bpy  # noqa: TID251 (add-on test helper)
import numpy as np

from addon.convert.inputs import camera_objects, rig_object
from addon.convert.keyframes import key_pose
from addon.convert.posing import apply_pose
from addon.convert.rig import rig_from_object
from addon.core import compat

SIZE = (200, 150)

#: The far start of the end-to-end estimate tests, a user's rough pose: every finger DOF off by
#: up to +-FAR_DEG, the wrist turned by FAR_WRIST_DEG and moved by FAR_SHIFT_MM (rig frame). Doing
#: nothing from it scores, on the test pose, 5 mm, 8 deg, finger mean 6.3-7.5 and max 14-15 deg
#: (seeds 0-7): far outside :data:`LIMITS`. From the old +-6 deg start (3 deg at the wrist) the
#: tracking fit's 8 iterations barely move (finger mean 2.54 -> 2.22, one DOF 5.6 -> 13.4 deg),
#: so no bound could tell it from doing nothing; from this one the first fit looks lost and the
#: recovery's global search finds the hand.
FAR_DEG, FAR_WRIST_DEG, FAR_SHIFT_MM = 15.0, (8.0, -6.0, 7.0), (5.0, -4.0, 4.0)

#: Absolute bounds of an estimate (6 cameras 200x150, octree level 7, the far start): translation
#: max (mm), global rotation max (deg), finger DOF mean and max (deg). On the test pose the frame
#: and range estimates score at most 0.27 mm, 1.34 deg, 0.97 and 3.33 deg (every start seed gives
#: the same result: the search from rest decides). Over five other poses (random wrist +-15 deg,
#: flexions 5-35 deg; frame and 4-frame range runs) wherever the search found the hand: at most
#: 0.81 mm, 3.64 deg, 1.56 and 8.4 deg. The bounds are 1.1-2.5 times that worst and 2-7 times
#: the test pose's, all below what doing nothing from the far start scores. (Two of those poses
#: would fail them, rightly: on one the search left a finger DOF 26 deg off (mean 2.97); on the
#: other the recovery kept a re-fit 2.07 % outside, under the 2.5 % lost rule, finger mean 8.4.)
LIMITS = {"translation_mm": 2.0, "rotation_deg": 4.0, "finger_mean_deg": 2.0, "finger_max_deg": 10.0}
#: Every measure of an estimate must also be at most this share of its start's (doing nothing
#: scores 1; the estimates above score 0.05-0.24).
START_RATIO = 0.5


def evaluated_world_mm(mesh_obj):
    """Evaluated mesh vertices in world mm (depsgraph, modifiers applied)."""
    bpy.context.view_layer.update()
    ev = mesh_obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    co = np.empty(len(ev.data.vertices) * 3, np.float32)
    ev.data.attributes["position"].data.foreach_get("vector", co)
    mw = np.array(ev.matrix_world)
    return (co.reshape(-1, 3) @ mw[:3, :3].T + mw[:3, 3]) * 1000.0


def true_pose(rig):
    """A moderate pose: fingers flexed 5-35 deg, the wrist turned a little (fixed values)."""
    rng = np.random.default_rng(5)
    q = rig.zero_pose()
    for k, name in enumerate(rig.dof_names):
        if k >= 6 and name.endswith("flex"):
            q[k] = np.clip(rng.uniform(5, 35), rig.dof_min[k], rig.dof_max[k])
    q[3:6] = (10.0, -5.0, 15.0)
    return q


def perturbed(rig, q, seed=2, deg=6.0, wrist_deg=(3.0, -2.0, 2.0), shift_mm=(0.0, 0.0, 0.0)):
    """``q`` with every finger DOF moved by up to +-``deg`` (uniform, ``seed``), the wrist turned by
    ``wrist_deg`` and moved by ``shift_mm``; clipped to the limits."""
    rng = np.random.default_rng(seed)
    p = q.copy()
    p[6:] += rng.uniform(-deg, deg, rig.n_dofs - 6)
    p[3:6] += wrist_deg
    p[:3] += shift_mm
    return np.clip(p, rig.dof_min, rig.dof_max)


def far_start(rig, q, seed=2):
    """The far start (:data:`FAR_DEG`) from the truth ``q``."""
    return perturbed(rig, q, seed, FAR_DEG, FAR_WRIST_DEG, FAR_SHIFT_MM)


def pose_errors(est, truth) -> dict:
    """The measures of :data:`LIMITS` of a pose (d,) against the truth (d,)."""
    e = np.abs(np.asarray(est, dtype=np.float64) - truth)
    return {
        "translation_mm": float(e[:3].max()),
        "rotation_deg": float(e[3:6].max()),
        "finger_mean_deg": float(e[6:].mean()),
        "finger_max_deg": float(e[6:].max()),
    }


def check_estimate(est, truth, start, limits=None, ratio=START_RATIO, what="estimate") -> dict:
    """Assert that ``est`` is within ``limits`` of ``truth`` and at most ``ratio`` times as far as
    ``start`` on every measure; returns the errors (printed with the start's)."""
    limits = LIMITS if limits is None else limits
    err, err0 = pose_errors(est, truth), pose_errors(start, truth)
    print(f"\n{what}: " + ", ".join(f"{k} {err[k]:.2f} (start {err0[k]:.2f})" for k in err), end="")
    for k, bound in limits.items():
        assert err[k] < bound, (what, k, err[k], bound)
        assert err[k] <= ratio * err0[k], (what, k, err[k], "start", err0[k])
    return err


#: The moving range of the tracking tests, per frame: the MP, PIP, DIP and thumb MP/IP flexions
#: close by FLEX_STEP_DEG, the wrist turns by WRIST_STEP_DEG and moves by SHIFT_STEP_MM.
FLEX_STEP_DEG, WRIST_STEP_DEG, SHIFT_STEP_MM = 4.0, (1.5, -1.0, 1.0), (1.0, 0.5, -0.5)


def moving_poses(rig, q, n):
    """``n`` poses (n, d) from ``q``, each a step of the moving range further (clipped)."""
    flex = np.array([k >= 6 and d.endswith("flex") and ".cm." not in d for k, d in enumerate(rig.dof_names)])
    out = np.repeat(np.asarray(q, dtype=np.float64)[None], n, axis=0)
    steps = np.arange(n)[:, None]
    out[:, flex] += FLEX_STEP_DEG * steps
    out[:, 3:6] += steps * np.asarray(WRIST_STEP_DEG)
    out[:, :3] += steps * np.asarray(SHIFT_STEP_MM)
    return np.clip(out, rig.dof_min, rig.dof_max), flex


def render_moving_range(arm, rig, q, first, n):
    """Key the moving range on frames ``first .. first + n - 1`` and render its masks with the
    operator; the keys are then removed (the estimate keys its own action). Returns
    (frames (n,), truths (n, d), mask of the moving DOFs (d,))."""
    frames = np.arange(first, first + n)
    truths, flex = moving_poses(rig, q, n)
    key_pose(arm, rig, frames, truths)
    s = bpy.context.scene.handhull
    s.frame_start, s.frame_end = int(frames[0]), int(frames[-1])
    assert bpy.ops.handhull.render_silhouettes_range() == {"FINISHED"}
    arm.animation_data_clear()
    return frames, truths, flex


def make_scene(tmp_path, count=6, level=6, render=True):
    """Rig at (0.05, -0.02, 0.01) m, ``count`` sphere cameras, the test pose, masks rendered.

    Returns (arm, rig, q_true).
    """
    scene = bpy.context.scene
    scene.cursor.location = (0.05, -0.02, 0.01)
    assert bpy.ops.handhull.add_rig(side="R") == {"FINISHED"}
    assert bpy.ops.handhull.add_camera_rig(count=count, width=SIZE[0], height=SIZE[1]) == {"FINISHED"}
    arm = rig_object(bpy.context)
    rig = rig_from_object(arm)
    q = true_pose(rig)
    apply_pose(arm, rig, q)
    bpy.context.view_layer.update()
    s = scene.handhull
    s.masks_dir = str(tmp_path / "masks")
    s.level, s.max_iter = level, 150
    if render:
        assert bpy.ops.handhull.render_silhouettes() == {"FINISHED"}
    assert len(camera_objects(bpy.context)) == count
    return arm, rig, q


def state(scene=None):
    """Everything a refused operator must leave alone: objects, actions, keys, frame, images."""
    scene = scene or bpy.context.scene
    keys = []
    for a in bpy.data.actions:
        bags = [compat.channelbag(a, slot) for slot in a.slots] if compat.slotted_actions() else [a]
        for cb in bags:
            if cb is not None:
                keys += [(fc.data_path, fc.array_index, len(fc.keyframe_points)) for fc in cb.fcurves]
    return {
        "objects": sorted(o.name for o in bpy.data.objects),
        "actions": sorted(a.name for a in bpy.data.actions),
        "keys": sorted(keys),
        "frame": scene.frame_current,
        "images": sorted(i.name for i in bpy.data.images),
        "collections": sorted(c.name for c in bpy.data.collections),
    }
