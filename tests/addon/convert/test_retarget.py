"""Retargeting onto Rigify-style and Mixamo-style hands built here, with their own rolls and rest angles."""

import json
import math

import bpy
import numpy as np
import pytest
from mathutils import Matrix

from addon.convert import retarget
from addon.convert.keyframes import fcurve_keys, key_pose
from addon.convert.rig import build_rig
from engine.errors import RigError
from engine.model.rig import load_rig
from engine.synth.motion import motion

pytestmark = pytest.mark.blender

DIGITS = {
    "thumb": ("meta", "prox", "dist"),
    "index": ("meta", "prox", "mid", "dist"),
    "middle": ("meta", "prox", "mid", "dist"),
    "ring": ("meta", "prox", "mid", "dist"),
    "little": ("meta", "prox", "mid", "dist"),
}
RIGIFY = {"thumb": "thumb", "index": "f_index", "middle": "f_middle", "ring": "f_ring", "little": "f_pinky"}
MIXAMO = {"thumb": "Thumb", "index": "Index", "middle": "Middle", "ring": "Ring", "little": "Pinky"}


def _rot_about(axis, deg):
    return np.array(Matrix.Rotation(math.radians(deg), 3, axis.tolist()))


def build_hand(style, rig, rng, prefix="mixamorig:"):
    """A hand armature on ``rig``'s side in the Rigify metarig's or Mixamo's naming (Mixamo's
    bones start with ``prefix``: "mixamorig:", or "mixamorig1:" as in a second character of one
    file), unlike ours at rest.

    Fingers rest curled 8-20 deg per joint and splayed, every bone has a random roll, bones are
    10 % longer, the hand hangs off a forearm bone, and the object is moved, turned and scaled.
    """
    side, Side = rig.side, "Right" if rig.side == "R" else "Left"
    arm = bpy.data.objects.new(style, bpy.data.armatures.new(style))
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    eb = arm.data.edit_bones
    rest = rig.rest[:, :3, :3]
    heads = rig.rest[:, :3, 3] / 1000.0
    name_of = {}

    def new(name, head, direction, length, parent, connect=False):
        b = eb.new(name)
        b.head = tuple(head)
        b.tail = tuple(head + length * direction / np.linalg.norm(direction))
        b.roll = float(rng.uniform(-math.pi, math.pi))
        b.parent = parent
        b.use_connect = connect
        return b

    mixamo = style == "mixamo"
    forearm = new(
        f"{prefix}{Side}ForeArm" if mixamo else f"forearm.{side}",
        np.array([0.0, -0.25, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        0.25,
        None,
    )
    hand_name = f"{prefix}{Side}Hand" if mixamo else f"hand.{side}"
    hand_dir = _rot_about(np.array([1.0, 0.0, 0.0]), 7.0) @ np.array([0.0, 1.0, 0.0])
    hand = new(hand_name, np.zeros(3), hand_dir, 0.08, forearm, connect=True)
    name_of["hand"] = hand.name
    for d, parts in DIGITS.items():
        parent = hand
        pos = None
        curl = 0.0
        count = 0
        for j, part in enumerate(parts):
            link = rig.link_index(f"{d}.{part}")
            if mixamo and part == "meta" and d != "thumb":
                continue  # Mixamo hands have no finger metacarpals
            count += 1
            if mixamo:
                name = f"{prefix}{Side}Hand{MIXAMO[d]}{count}"
            elif part == "meta" and d != "thumb":
                name = f"palm.0{list(DIGITS).index(d)}.{side}"
            else:
                name = f"{RIGIFY[d]}.0{j + (1 if d == 'thumb' else 0)}.{side}"
            curl += rng.uniform(8.0, 20.0)
            spread = rng.uniform(-6.0, 6.0)
            R = rest[link]
            direction = _rot_about(R[:, 2], spread) @ _rot_about(R[:, 0], curl) @ R[:, 1]
            head = heads[link] if pos is None else pos
            length = 1.1 * rig.lengths[link] / 1000.0
            b = new(name, head, direction, length, parent, connect=pos is not None)
            name_of[f"{d}.{part}"] = b.name
            pos = np.array(b.tail)
            parent = b
    bpy.ops.object.mode_set(mode="OBJECT")
    arm.location = (0.3, -0.1, 0.05)
    arm.rotation_euler = (math.radians(90.0), 0.0, math.radians(-20.0)) if mixamo else (0.0, 0.0, 0.3)
    arm.scale = (1.3, 1.3, 1.3) if mixamo else (1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION" if mixamo else "XYZ"
    return arm, name_of


def keyed_source(side="R"):
    """A HandHull rig of ``side`` keyed with 6 frames of the test motion: (armature, rig, frames)."""
    rig = load_rig(side=side)
    arm, _ = build_rig(rig, location=(0.0, 0.0, 0.0))
    poses = motion(rig, 24)[::4]  # 6 frames: open, closing, fist, pointing, with the wrist turning
    frames = np.arange(1, len(poses) + 1)
    key_pose(arm, rig, frames, poses)
    return arm, rig, frames


@pytest.fixture
def source():
    return keyed_source("R")


def _world_dirs(obj, names):
    mw = np.array(obj.matrix_world)
    out = []
    for n in names:
        m = mw @ np.array(obj.pose.bones[n].matrix)
        y = m[:3, 1]
        out.append(y / np.linalg.norm(y))
    return np.array(out)


def _rest_dirs(obj, names):
    mw = np.array(obj.matrix_world)
    out = []
    for n in names:
        y = (mw @ np.array(obj.data.bones[n].matrix_local))[:3, 1]
        out.append(y / np.linalg.norm(y))
    return np.array(out)


def _prefixed(preset, prefix):
    """The preset's bone map with its "mixamorig:" prefix replaced (what a user edits after Save Bone Map)."""
    bm = retarget.load_bonemap(preset)
    bm["bones"] = {k: v.replace("mixamorig:", prefix) for k, v in bm["bones"].items()}
    return bm


#: (style, side, Mixamo bone prefix, bone map, seed of the target's random rest): the Rigify
#: metarig and Mixamo on either hand, and a Mixamo hand whose bones carry another prefix
#: ("mixamorig1:", the second character of a file) through an edited copy of the preset.
CASES = [
    ("rigify", "R", None, "rigify_metarig", 3),
    ("mixamo", "R", "mixamorig:", "mixamo", 4),
    ("rigify", "L", None, "rigify_metarig", 5),
    ("mixamo", "L", "mixamorig:", "mixamo", 6),
    ("mixamo", "R", "mixamorig1:", "prefixed", 8),
]


@pytest.mark.parametrize(
    "style,side,prefix,preset,seed", CASES, ids=["rigify", "mixamo", "rigify-L", "mixamo-L", "mixamorig1"]
)
def test_retarget_matches_world_directions(style, side, prefix, preset, seed):
    src, rig, frames = keyed_source(side)
    target, name_of = build_hand(style, rig, np.random.default_rng(seed), prefix=prefix)
    if preset == "prefixed":  # the stock preset names bones this hand does not have ...
        with pytest.raises(
            RigError, match=f"has no bone 'mixamorig:{'Right' if side == 'R' else 'Left'}Hand'"
        ):
            retarget.retarget(src, target, frames.tolist(), bonemap="mixamo")
        preset = _prefixed("mixamo", prefix)  # ... its edited copy maps them
    out = retarget.retarget(src, target, frames.tolist(), bonemap=preset)
    pairs = out["pairs"]
    assert len(pairs) == (20 if style == "rigify" else 16)
    s_names, t_names = [p[0] for p in pairs], [p[1] for p in pairs]
    assert all(n.endswith(f".{side}") for n in s_names)
    assert set(t_names) == set(name_of.values())  # every bone of the hand, by its own name
    # the rests really differ (else the test would prove nothing)
    rest_gap = np.degrees(
        np.arccos(np.clip((_rest_dirs(src, s_names) * _rest_dirs(target, t_names)).sum(1), -1, 1))
    )
    assert rest_gap.max() > 15.0
    assert target.animation_data.action.name == out["action"]
    worst = 0.0
    for f in frames:
        bpy.context.scene.frame_set(int(f))
        a, b = _world_dirs(src, s_names), _world_dirs(target, t_names)
        err = np.degrees(np.arccos(np.clip((a * b).sum(1), -1.0, 1.0)))
        worst = max(worst, float(err.max()))
        # measured 0.0198-0.028 deg at most over every case and frame: arccos's resolution on
        # float32 unit vectors (1 - cos = 6e-8), not a retargeting error. 0.5 deg is 18 times
        # that and still far below a wrong mapping or a copied local rotation (the rests differ
        # by over 15 deg)
        assert err.max() < 0.5, f"frame {f}: {t_names[int(err.argmax())]} off by {err.max():.2f} deg"
    print(f"{style} {side} {prefix}: worst world-direction error {worst:.4f} deg over {len(frames)} frames")
    # the fingers really moved: the fist frame is far from the rest
    bpy.context.scene.frame_set(int(frames[2]))
    moved = np.degrees(
        np.arccos(np.clip((_world_dirs(target, t_names) * _rest_dirs(target, t_names)).sum(1), -1, 1))
    )
    assert moved.max() > 60.0
    channel = "rotation_quaternion" if style == "mixamo" else "rotation_euler"
    keys = fcurve_keys(target, f'pose.bones["{name_of["index.dist"]}"].{channel}', 0)
    assert keys[:, 0].tolist() == frames.astype(float).tolist()


def test_bonemap_presets_and_round_trip(tmp_path):
    rig = load_rig(forearm=True)  # the presets name the forearm too (used when the rig has it)
    for name in retarget.PRESETS:
        bm = retarget.load_bonemap(name)
        assert set(bm["bones"]) <= set(rig.link_names) and "index.prox" in bm["bones"]
        assert "forearm" in bm["bones"]
    bm = retarget.load_bonemap("mixamo")
    bm["bones"]["index.prox"] = "MyIndex1"
    path = retarget.save_bonemap(tmp_path / "maps" / "mine.json", bm)
    assert retarget.load_bonemap(path)["bones"]["index.prox"] == "MyIndex1"
    assert json.loads(path.read_text())["bones"]["hand"] == "mixamorig:{Side}Hand"


def test_retarget_refuses_bad_maps_and_targets(source, tmp_path):
    from engine.errors import HandHullError

    src, rig, frames = source
    target, _ = build_hand("rigify", rig, np.random.default_rng(1))
    with pytest.raises(RigError, match="has no bone 'mixamorig:RightHand'"):
        retarget.retarget(src, target, frames, bonemap="mixamo")
    with pytest.raises(RigError, match="does not have"):
        retarget.retarget(src, target, frames, bonemap={"bones": {"index.nail": "f_index.01.R"}})
    with pytest.raises(RigError, match="mapped twice"):
        retarget.retarget(src, target, frames, bonemap={"bones": {"index.prox": "hand.R", "hand": "hand.R"}})
    with pytest.raises(RigError, match="not found"):
        retarget.load_bonemap(tmp_path / "missing.json")
    with pytest.raises(RigError, match="itself"):
        retarget.retarget(src, src, frames)
    with pytest.raises(HandHullError, match="empty"):
        retarget.retarget(src, target, [])
    assert target.animation_data is None  # nothing was keyed by the refused calls


def test_swing_is_the_smallest_rotation():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        R = retarget.swing(a, b)
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        axis = np.cross(a, b)
        assert np.allclose(R @ axis, axis, atol=1e-9)  # turns about a x b only
    a = np.array([0.0, 1.0, 0.0])
    assert np.allclose(retarget.swing(a, -a) @ a, -a)


def test_operators_retarget_and_export(source, tmp_path):
    import addon

    src, rig, frames = source
    target, _ = build_hand("mixamo", rig, np.random.default_rng(7))
    addon.register()
    try:
        s = bpy.context.scene.handhull
        s.rig = src
        assert not bpy.ops.handhull.retarget.poll()  # no target yet
        s.retarget_target, s.bonemap = target, "mixamo"
        s.frame_start, s.frame_end = 1, int(frames[-1])
        assert bpy.ops.handhull.retarget() == {"FINISHED"}
        assert target.animation_data.action is not None
        path = tmp_path / "t.bvh"
        assert bpy.ops.handhull.export_bvh(filepath=str(path), which="TARGET") == {"FINISHED"}
        assert (
            "mixamorig:RightHandIndex1" in path.read_text() and f"Frames: {len(frames)}" in path.read_text()
        )
        lines = [
            {
                "frame": f,
                "rig": "hand31",
                "side": "R",
                "dofs": {"index.pip.flex": 5.0 * f},
                "quality": {"outside_fraction": 0.01 * f, "residual_mm": 0.1, "lost": f == 3},
            }
            for f in (20, 21, 3)
        ]
        jsonl = tmp_path / "poses.jsonl"
        jsonl.write_text("".join(json.dumps(x) + "\n" for x in lines))
        assert bpy.ops.handhull.import_poses(filepath=str(jsonl)) == {"FINISHED"}
        assert fcurve_keys(src, '["handhull_lost"]')[:, 1].tolist() == [1.0, 0.0, 0.0]
        pip = fcurve_keys(src, 'pose.bones["index.mid.R"].rotation_euler', 0)
        assert np.allclose(np.degrees(pip[pip[:, 0] == 21, 1]), 105.0, atol=1e-4)
        saved = tmp_path / "map.json"
        assert bpy.ops.handhull.save_bonemap(filepath=str(saved)) == {"FINISHED"}
        assert s.bonemap == "FILE" and retarget.load_bonemap(saved)["name"] == "Mixamo"
    finally:
        addon.unregister()


def test_animation_panel_draws(source):
    from types import SimpleNamespace

    import addon
    from addon.ui.ops.animation import HANDHULL_PT_animation
    from tests.helpers.recorder import Recorder

    addon.register()
    try:
        s = bpy.context.scene.handhull
        s.bonemap = "FILE"
        log = []
        HANDHULL_PT_animation.draw(SimpleNamespace(layout=Recorder(log)), bpy.context)
        ops = {x[1] for x in log if x[0] == "operator"}
        assert ops == {
            "handhull.import_poses",
            "handhull.retarget",
            "handhull.save_bonemap",
            "handhull.export_bvh",
            "handhull.export_fbx",
            "handhull.export_keypoints",
        }
        assert ("prop", "bonemap_file") in log and ("prop", "retarget_target") in log
    finally:
        addon.unregister()
