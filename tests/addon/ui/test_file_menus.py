"""File > Import / Export: the entries draw with real operators; poses.jsonl imported through the
menu's operator and exported as keypoints agree with the engine's own export of the same file;
Blender's BVH export of the imported animation, the engine's headless BVH and Blender's BVH
importer reading that headless file all give the engine's joint positions on every frame."""

from types import SimpleNamespace

import bpy
import numpy as np
import pytest

import addon
from addon.ui import menus
from engine.cli import main
from engine.export.keypoints import read_keypoints_csv
from engine.model.kinematics import forward
from engine.model.rig import load_rig
from tests.helpers.bvh_reader import joint_positions, read_bvh
from tests.helpers.motion_files import sample_motion, write_poses
from tests.helpers.recorder import Recorder

pytestmark = pytest.mark.blender

N = 8
FIRST = 3


@pytest.fixture
def scene(tmp_path):
    from addon.convert.rig import build_rig

    addon.register()
    rig = load_rig("hand31")
    build_rig(rig, location=(0.0, 0.0, 0.0))
    poses = sample_motion(rig, N)
    path = tmp_path / "poses.jsonl"
    write_poses(path, rig, poses, first=FIRST)
    s = bpy.context.scene.handhull
    s.frame_start, s.frame_end = FIRST, FIRST + N - 1
    yield rig, path
    addon.unregister()


def _truth(rig, path):
    from engine.export.motion import load_motion

    m = load_motion(path, rig)
    return m.frames, [forward(rig, q) for q in m.poses]


def test_menus_draw_real_operators(scene):
    for draw, entries in (
        (menus.draw_import, menus.IMPORT_ENTRIES),
        (menus.draw_export, menus.EXPORT_ENTRIES),
    ):
        log = []
        draw(SimpleNamespace(layout=Recorder(log)), bpy.context)  # icons checked as they are drawn
        ops = [x[1] for x in log if x[0] == "operator"]
        assert ops == [e[0] for e in entries]
        for op in ops:
            group, name = op.split(".")
            assert getattr(getattr(bpy.ops, group), name).idname_py() == op
    assert bpy.ops.handhull.import_poses.poll() and bpy.ops.handhull.export_keypoints.poll()


def test_import_then_keypoints_agree_with_the_engine(scene, tmp_path):
    rig, path = scene
    assert bpy.ops.handhull.import_poses(filepath=str(path)) == {"FINISHED"}
    ours = tmp_path / "blender.csv"
    assert bpy.ops.handhull.export_keypoints(filepath=str(ours)) == {"FINISHED"}
    assert main(["export", "keypoints", str(path), "--out", str(tmp_path / "engine.csv")]) == 0
    f1, k1 = read_keypoints_csv(ours)
    f2, k2 = read_keypoints_csv(tmp_path / "engine.csv")
    np.testing.assert_array_equal(f1, f2)
    assert f1.tolist() == list(range(FIRST, FIRST + N))
    # F-curves hold float32 radians: 1e-7 of a 200 mm chain
    assert np.abs(k1 - k2).max() < 1e-3
    npy = tmp_path / "blender.npy"
    assert bpy.ops.handhull.export_keypoints(filepath=str(npy)) == {"FINISHED"}
    np.testing.assert_allclose(np.load(npy), k1, atol=2e-6)
    assert bpy.context.scene.frame_current == 1  # restored


def test_keypoint_export_refusals(scene, tmp_path):
    s = bpy.context.scene.handhull
    with pytest.raises(RuntimeError, match="keypoint files end in .csv, .npy, .npz"):
        bpy.ops.handhull.export_keypoints(filepath=str(tmp_path / "k.txt"))
    s.frame_start, s.frame_end = 9, 4
    with pytest.raises(RuntimeError, match="frame range 9-4 is empty"):
        bpy.ops.handhull.export_keypoints(filepath=str(tmp_path / "k.csv"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poses.jsonl"]


def test_blender_bvh_export_headless_bvh_and_blender_import_agree(scene, tmp_path):
    from engine.export.bvh import write_bvh
    from engine.export.motion import load_motion

    rig, path = scene
    frames, truth = _truth(rig, path)
    assert bpy.ops.handhull.import_poses(filepath=str(path)) == {"FINISHED"}
    blender_bvh = tmp_path / "blender.bvh"
    assert bpy.ops.handhull.export_bvh(filepath=str(blender_bvh)) == {"FINISHED"}
    m = load_motion(path, rig)
    headless = write_bvh(tmp_path / "headless.bvh", rig, m.frames, m.poses, unit="m")
    a, b = read_bvh(blender_bvh.read_text()), read_bvh(headless.read_text())
    assert sorted(a["names"]) == sorted(b["names"]) and len(a["motion"]) == len(b["motion"]) == N
    order = [a["names"].index(n) for n in rig.bone_names]
    worst_a = worst_b = 0.0
    for f, M in enumerate(truth):
        ha, _ = joint_positions(a, f, 1000.0)  # metres -> mm
        hb, _ = joint_positions(b, f, 1000.0)
        worst_a = max(worst_a, np.abs(ha[order] - M[:, :3, 3]).max())
        worst_b = max(worst_b, np.abs(hb - M[:, :3, 3]).max())
    assert worst_b < 1e-6  # the headless file is exact
    assert worst_a < 0.01  # Blender's exporter writes 6 decimals of metres and float32 keys

    # Blender's own importer reads the headless file (mm, the rig's axes, Z up) into an armature
    # whose pose bones' heads are the engine's joints
    mm_file = write_bvh(tmp_path / "mm.bvh", rig, m.frames, m.poses)
    before = set(bpy.data.objects)
    result = bpy.ops.import_anim.bvh(
        filepath=str(mm_file),
        global_scale=0.001,
        axis_forward="Y",
        axis_up="Z",
        rotate_mode="NATIVE",
        frame_start=int(frames[0]),
        use_fps_scale=False,
    )
    assert result == {"FINISHED"}
    (imported,) = set(bpy.data.objects) - before
    worst = 0.0
    for f, M in zip(frames, truth):
        bpy.context.scene.frame_set(int(f))
        mw = np.array(imported.matrix_world)
        heads = np.array([(mw @ np.append(imported.pose.bones[n].head, 1.0))[:3] for n in rig.bone_names])
        worst = max(worst, np.abs(heads * 1000.0 - M[:, :3, 3]).max())
    assert worst < 0.01, worst


def test_import_without_a_rig_adds_the_files_rig(tmp_path):
    from addon.convert.inputs import rig_object
    from addon.convert.posing import read_pose
    from addon.convert.rig import build_rig, rig_from_object

    addon.register()
    try:
        rig = load_rig("hand31", side="L", hand_length_mm=172.0)
        poses = sample_motion(rig, 4)
        path = tmp_path / "left.jsonl"
        write_poses(path, rig, poses, first=1)
        bad = tmp_path / "bad.jsonl"
        bad.write_text(path.read_text() + '{"frame": 9, "rig": "hand31", "side": "L", "dofs": {"x": 1}}\n')
        assert bpy.ops.handhull.import_poses.poll()  # no rig: the file's is added
        with pytest.raises(RuntimeError, match="unknown DOF 'x'"):
            bpy.ops.handhull.import_poses(filepath=str(bad))
        assert [o for o in bpy.context.scene.objects] == []  # refused before anything changed
        assert bpy.ops.handhull.import_poses(filepath=str(path)) == {"FINISHED"}
        arm = rig_object(bpy.context)
        assert arm is not None and arm.name == "hand31.L" and arm["handhull_hand_length_mm"] == 172.0
        bpy.context.scene.frame_set(3)
        np.testing.assert_allclose(read_pose(arm, rig_from_object(arm)), poses[2], atol=1e-4)
        build_rig(load_rig("hand31"), location=(0.3, 0.0, 0.0))
        bpy.context.scene.handhull.rig = None
        bpy.context.view_layer.objects.active = None
        assert not bpy.ops.handhull.import_poses.poll()  # two rigs and none chosen
    finally:
        addon.unregister()
