"""The handhull.* operators on a fresh factory scene: what each does, and its refusals."""

from pathlib import Path

import bpy
import numpy as np
import pytest

import addon
from addon.convert.cameras import camera_from_blender
from addon.convert.hull import hull_object
from addon.convert.inputs import camera_objects, rig_object
from addon.convert.keyframes import fcurve_keys, keyed_pose, pose_fcurve_channels
from addon.convert.posing import apply_pose, armature_base_mm
from addon.convert.render import render_masks
from addon.convert.rig import find_rigs, hand_mesh, rig_from_object
from addon.core import compat
from engine.cameras.camera import load_cameras, make_layout, save_cameras
from engine.capture.masks import load_masks, read_mask
from tests.helpers.addon_scene import (
    SIZE,
    check_estimate,
    far_start,
    make_scene,
    perturbed,
    render_moving_range,
    state,
)

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _raises(op, match, **kwargs):
    before = state()
    with pytest.raises(RuntimeError, match=match):
        op(**kwargs)
    assert state() == before  # a refusal changes nothing


# -- rig --------------------------------------------------------------------------------------


def test_add_rig_at_cursor():
    bpy.context.scene.cursor.location = (0.1, 0.2, -0.3)
    assert bpy.ops.handhull.add_rig(side="L", hand_length_mm=170.0) == {"FINISHED"}
    (arm,) = find_rigs(bpy.context.scene)
    rig = rig_from_object(arm)
    assert rig.side == "L" and rig.hand_length_mm == pytest.approx(170.0)
    assert len(arm.data.bones) == rig.n_links and hand_mesh(arm) is not None
    assert np.allclose(arm.location, (0.1, 0.2, -0.3))
    assert bpy.context.view_layer.objects.active == arm and bpy.context.scene.handhull.rig == arm


# -- cameras ----------------------------------------------------------------------------------


def test_camera_rig_aims_at_the_hand_and_replaces_itself():
    bpy.context.scene.cursor.location = (0.3, -0.1, 0.2)
    bpy.ops.handhull.add_rig()
    arm = rig_object(bpy.context)
    arm.rotation_euler = (0.4, 0.0, 1.0)
    bpy.context.view_layer.update()
    assert bpy.ops.handhull.add_camera_rig(layout_kind="ring", count=5, width=320, height=240) == {"FINISHED"}
    objs = camera_objects(bpy.context)
    assert len(objs) == 5 and bpy.context.scene.handhull.camera_collection is not None
    centre = armature_base_mm(arm) @ np.array([0.0, 95.0, 0.0, 1.0])  # the rest hand's centre
    for o in objs:
        cam = camera_from_blender(o, bpy.context.scene)
        assert (cam.width, cam.height) == (320, 240)
        assert np.linalg.norm(cam.center - centre[:3]) == pytest.approx(500.0, abs=0.5)
        assert np.abs(cam.project(centre[None, :3])[0] - (159.5, 119.5)).max() < 0.5
    assert bpy.ops.handhull.add_camera_rig(count=3, width=100, height=80) == {"FINISHED"}
    assert [o.name for o in camera_objects(bpy.context)] == ["cam01", "cam02", "cam03"]
    assert not [o for o in bpy.data.objects if o.name.startswith("cam0") and o.name > "cam03"]


def test_import_export_cameras(tmp_path):
    cams = make_layout("sphere", 4, 600, 64, 48)
    save_cameras(tmp_path / "in.json", cams)
    assert bpy.ops.handhull.import_cameras(filepath=str(tmp_path / "in.json")) == {"FINISHED"}
    assert [o.name for o in camera_objects(bpy.context)] == [c.name for c in cams]
    assert bpy.ops.handhull.export_cameras(filepath=str(tmp_path / "out.json")) == {"FINISHED"}
    for a, b in zip(cams, load_cameras(tmp_path / "out.json")):
        assert np.allclose(a.K, b.K, atol=1e-6) and np.allclose(a.t, b.t, atol=1e-3)
    (tmp_path / "bad.json").write_text('{"units": "mm", "cameras": [{"name": "x"}]}')
    _raises(bpy.ops.handhull.import_cameras, "x", filepath=str(tmp_path / "bad.json"))
    _raises(bpy.ops.handhull.import_cameras, "not found|No such", filepath=str(tmp_path / "missing.json"))


def test_polls_explain_why():
    checks = [
        (bpy.ops.handhull.export_cameras, "No cameras in the scene"),
        (bpy.ops.handhull.estimate_frame, "No HandHull rig"),
        (bpy.ops.handhull.estimate_range, "No HandHull rig"),
        (bpy.ops.handhull.render_silhouettes, "No HandHull rig"),
        (bpy.ops.handhull.render_silhouettes_range, "No HandHull rig"),
        (bpy.ops.handhull.preview_mask, "No cameras"),
        (bpy.ops.handhull.show_hull, "No cameras"),
        (bpy.ops.handhull.toggle_hull, "No voxel model yet"),
    ]
    for op, message in checks:
        assert not op.poll()
        _raises(op, message)
    bpy.ops.handhull.add_rig()
    _raises(bpy.ops.handhull.estimate_frame, "No cameras in the scene")
    bpy.ops.handhull.add_camera_rig(count=2, width=64, height=48)
    _raises(bpy.ops.handhull.estimate_frame, "Set the masks folder")
    bpy.ops.handhull.add_rig()  # two rigs, none chosen
    bpy.context.scene.handhull.rig = None
    bpy.context.view_layer.objects.active = None
    _raises(bpy.ops.handhull.estimate_frame, "2 HandHull rigs in the scene: select one")


# -- silhouettes ------------------------------------------------------------------------------


def test_render_frame_and_range(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=3)
    scene, objs = bpy.context.scene, camera_objects(bpy.context)
    cams = [camera_from_blender(o, scene) for o in objs]
    expected = render_masks(scene, objs, hand_mesh(arm))
    for m, e in zip(load_masks(tmp_path / "masks", cams), expected):
        assert np.array_equal(m, e) and m.any()
    # a range: the rig animated over frames 3..5, each frame rendered from its own pose
    from addon.convert.keyframes import key_pose

    poses = np.stack([q, perturbed(rig, q, seed=1, deg=15), perturbed(rig, q, seed=3, deg=15)])
    key_pose(arm, rig, [3, 4, 5], poses)
    s = scene.handhull
    s.frame_start, s.frame_end = 3, 5
    scene.frame_set(7)
    assert bpy.ops.handhull.render_silhouettes_range() == {"FINISHED"}
    assert scene.frame_current == 7
    for f, p in zip((3, 4, 5), poses):
        apply_pose(arm, rig, p)
        ref = render_masks(scene, objs, hand_mesh(arm))
        for m, e in zip(load_masks(tmp_path / "masks", cams, frame=f), ref):
            assert np.array_equal(m, e)
    assert sorted(p.name for p in (tmp_path / "masks" / "cam01").iterdir()) == [
        "000003.png",
        "000004.png",
        "000005.png",
    ]
    s.frame_start, s.frame_end = 9, 8
    _raises(bpy.ops.handhull.render_silhouettes_range, "frame range is empty")
    assert not (tmp_path / "masks" / "cam01" / "000009.png").exists()


def test_preview_mask_image(tmp_path):
    make_scene(tmp_path, count=2)
    s = bpy.context.scene.handhull
    s.preview_camera = camera_objects(bpy.context)[1]
    assert bpy.ops.handhull.preview_mask() == {"FINISHED"}
    img = bpy.data.images["HandHull mask"]
    assert tuple(img.size) == SIZE
    px = np.empty(SIZE[0] * SIZE[1] * 4, np.float32)
    img.pixels.foreach_get(px)
    red = px.reshape(SIZE[1], SIZE[0], 4)[::-1, :, 0]
    mask = read_mask(Path(s.masks_dir) / "cam02.png")
    assert np.array_equal(red > 0.5, mask > 0) and mask.any()


# -- estimate ---------------------------------------------------------------------------------


def test_estimate_frame_keys_the_pose(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=6, level=7)
    init = far_start(rig, q)  # doing nothing fails every bound of check_estimate (addon_scene)
    apply_pose(arm, rig, init)
    scene = bpy.context.scene
    scene.frame_set(4)
    assert bpy.ops.handhull.estimate_frame() == {"FINISHED"}
    est = keyed_pose(arm, rig, 4)
    assert not np.isnan(est).any()  # every DOF channel keyed at frame 4
    assert len(fcurve_keys(arm, '["handhull_outside"]')) == 1
    outside = fcurve_keys(arm, '["handhull_outside"]')[0]
    # the keyed share of the surface outside the hull: 0.02 % measured (0.02-0.15 % on three
    # other poses where the search found the hand); the far start itself leaves 50 % outside
    assert outside[0] == 4 and 0 <= outside[1] < 0.005
    assert arm.animation_data.action is not None
    assert (compat.assigned_slot(arm) is not None) == compat.slotted_actions()
    assert len(compat.object_fcurves(arm)) == len(pose_fcurve_channels(rig)) + 1
    check_estimate(est, q, init, what="estimate frame")
    assert scene.frame_current == 4


def test_estimate_refusals(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=3)
    s = bpy.context.scene.handhull
    s.masks_dir = str(tmp_path / "nowhere")
    _raises(bpy.ops.handhull.estimate_frame, "masks folder .* not found")
    s.masks_dir = str(tmp_path / "masks")
    camera_objects(bpy.context)[1].name = "renamed"
    _raises(bpy.ops.handhull.estimate_frame, "no masks for camera.*renamed")
    camera_objects(bpy.context)[-1].name = "cam02"
    s.frame_start, s.frame_end = 5, 4
    _raises(bpy.ops.handhull.estimate_range, "frame range is empty")
    s.frame_start, s.frame_end = 1, 3
    _raises(bpy.ops.handhull.estimate_range, "holds one frame")  # <camera>.png cannot make a range
    (tmp_path / "empty").mkdir()
    for o in camera_objects(bpy.context):
        (tmp_path / "empty" / o.name).mkdir()
    s.masks_dir = str(tmp_path / "empty")
    _raises(bpy.ops.handhull.estimate_range, "000001.png not found")


def test_estimate_range_tracks_and_keeps_the_scene(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=6, level=7, render=False)
    scene = bpy.context.scene
    frames, truths, moving = render_moving_range(arm, rig, q, first=2, n=4)  # the fingers close
    init = far_start(rig, truths[0])
    apply_pose(arm, rig, init)
    scene.frame_set(10)
    assert bpy.ops.handhull.estimate_range("INVOKE_DEFAULT") == {
        "FINISHED"
    }  # background: invoke runs execute
    assert fcurve_keys(arm, '["handhull_outside"]')[:, 0].tolist() == frames.tolist()
    poses = np.array([keyed_pose(arm, rig, f) for f in frames])
    assert not np.isnan(poses).any() and scene.frame_current == 10
    # every keyed frame against its own truth, and against the start (what doing nothing keys)
    for f, est, truth in zip(frames, poses, truths):
        check_estimate(est, truth, init, what=f"estimate range, frame {f}")
    # the estimates follow the motion: the moving flexions close by 12 deg over the range; the
    # keyed estimates closed by 11.68 (0.32 short, the bound is 6 times that); a tracker that
    # kept its first frame would score 0
    closing = (poses[-1] - poses[0])[moving].mean()
    print(f"; the moving flexions closed by {closing:.2f} deg")
    assert abs(closing - (truths[-1] - truths[0])[moving].mean()) < 2.0, closing


# -- results ----------------------------------------------------------------------------------


def test_show_and_toggle_hull(tmp_path):
    arm, rig, q = make_scene(tmp_path, count=6)
    s = bpy.context.scene.handhull
    s.hull_mode, s.hull_cap = "POINTS", 0
    assert bpy.ops.handhull.show_hull() == {"FINISHED"}
    obj = hull_object(bpy.context.scene)
    n = obj["handhull_voxels"]
    assert len(obj.data.vertices) == n > 100
    co = np.empty(3 * n, np.float32)
    obj.data.vertices.foreach_get("co", co)
    hull_lo, hull_hi = co.reshape(-1, 3).min(0), co.reshape(-1, 3).max(0)
    mesh = hand_mesh(arm).evaluated_get(bpy.context.evaluated_depsgraph_get())
    mw = np.array(mesh.matrix_world)
    v = np.array([mw[:3, :3] @ p.co + mw[:3, 3] for p in mesh.data.vertices])
    assert np.abs((hull_lo + hull_hi) / 2 - (v.min(0) + v.max(0)) / 2).max() < 0.02  # metres, world
    s.hull_mode, s.hull_cap = "CUBES", 50
    assert bpy.ops.handhull.show_hull() == {"FINISHED"}
    obj = hull_object(bpy.context.scene)
    assert len(obj.data.vertices) <= 8 * 50 and len(obj.data.polygons) == len(obj.data.vertices) // 8 * 6
    assert bpy.ops.handhull.toggle_hull() == {"FINISHED"} and obj.hide_get()
    assert bpy.ops.handhull.toggle_hull() == {"FINISHED"} and not obj.hide_get()
    assert len([o for o in bpy.data.objects if o.name.startswith("HandHull hull")]) == 1
