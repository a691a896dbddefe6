"""Retargeting the forearm: a HandHull rig with its forearm moves the target's forearm bone when
the bone map names it (the presets do), on the demo's Rigify-style character whose hand hangs off
forearm.R; without the forearm on either side, or with a map that leaves it out, everything maps
as before and the target's forearm is left alone."""

import bpy
import numpy as np
import pytest

from addon.convert import retarget
from addon.convert.keyframes import fcurve_keys, key_pose
from addon.convert.rig import build_rig
from addon.demo.sequence import build_rigify_style_hand
from engine.model.rig import load_rig
from engine.synth.motion import motion

pytestmark = pytest.mark.blender
#: Wrist flexion and deviation of the 6 keyed frames (deg, within -70..80 and -30..20).
WRIST = [(0.0, 0.0), (30.0, -10.0), (60.0, -25.0), (-20.0, 15.0), (-60.0, 5.0), (10.0, -30.0)]
#: World-direction agreement of every mapped bone (deg): arccos's resolution on float32 unit
#: vectors is about 0.03 deg (tests/addon/convert/test_retarget.py); a wrong mapping is degrees off.
DIRECTION_TOL_DEG = 0.5


def _source(forearm):
    hand = load_rig()
    rig = load_rig(forearm=True) if forearm else hand
    arm, _ = build_rig(rig, location=(0.0, 0.0, 0.0))
    poses = motion(hand, 24)[::4]  # open, closing, fist, pointing, the wrist turning
    if forearm:
        poses = np.column_stack([poses, np.array(WRIST)])
    frames = np.arange(1, len(poses) + 1)
    key_pose(arm, rig, frames, poses)
    return arm, rig, frames.tolist()


def _dirs(obj, names, rest=False):
    mw = np.array(obj.matrix_world)
    out = []
    for n in names:
        m = np.array(obj.data.bones[n].matrix_local if rest else obj.pose.bones[n].matrix)
        y = (mw @ m)[:3, 1]
        out.append(y / np.linalg.norm(y))
    return np.array(out)


def _angle(a, b):
    return np.degrees(np.arccos(np.clip((a * b).sum(-1), -1.0, 1.0)))


def _check_directions(src, target, pairs, frames):
    """Every mapped target bone points the way its source bone does, the forearm the opposite
    way (HandHull's runs from the wrist to the elbow, the character's from the elbow to the wrist)."""
    s_names, t_names = [p[0] for p in pairs], [p[1] for p in pairs]
    sign = np.array([-1.0 if s.startswith("forearm.") else 1.0 for s in s_names])[:, None]
    worst = 0.0
    for f in frames:
        bpy.context.scene.frame_set(f)
        err = _angle(sign * _dirs(src, s_names), _dirs(target, t_names))
        worst = max(worst, float(err.max()))
        assert err.max() < DIRECTION_TOL_DEG, (f, t_names[int(err.argmax())], err.max())
    return worst


def test_the_forearm_maps_onto_the_targets_forearm():
    src, rig, frames = _source(forearm=True)
    hand = load_rig()
    target = build_rigify_style_hand(hand)
    out = retarget.retarget(src, target, frames, bonemap="rigify_metarig")
    pairs = out["pairs"]
    assert ("forearm.R", "forearm.R") in pairs and len(pairs) == 21
    worst = _check_directions(src, target, pairs, frames)
    print(f"\nforearm mapped: worst world-direction error {worst:.4f} deg over {len(frames)} frames")
    assert len(fcurve_keys(target, 'pose.bones["forearm.R"].rotation_quaternion', 0)) == len(frames)
    # the wrist's angle between forearm and hand is the source's on the target, and it is real
    head = np.array(target.pose.bones["forearm.R"].head)
    bent = []
    for f in frames:
        bpy.context.scene.frame_set(f)
        s_fore, s_hand = _dirs(src, ["forearm.R", "hand.R"])
        t_fore, t_hand = _dirs(target, ["forearm.R", "hand.R"])
        assert abs(_angle(-s_fore, s_hand) - _angle(t_fore, t_hand)) < DIRECTION_TOL_DEG
        bent.append(float(_angle(t_fore, t_hand)))
        assert np.abs(np.array(target.pose.bones["forearm.R"].head) - head).max() < 1e-6  # the elbow stays
    bpy.context.scene.frame_set(frames[0])
    assert _angle(_dirs(target, ["forearm.R"]), _dirs(target, ["forearm.R"], rest=True)).max() < 0.05
    print("wrist angle on the target per frame (deg):", np.round(bent, 1))
    assert bent[0] < 1.0 and max(bent) > 55.0  # straight at frame 1, 60 deg of flexion at frame 3


def test_without_the_forearm_everything_maps_as_before():
    """A hand-only source with the preset that names the forearm, and a forearm source with a map
    that leaves it out, give the same 20 pairs as before; the target's forearm is not keyed and
    stays at rest while its hand follows the source's."""
    hand = load_rig()
    bm = retarget.load_bonemap("rigify_metarig")
    assert bm["bones"]["forearm"] == "forearm.{side}"
    no_arm = {**bm, "bones": {k: v for k, v in bm["bones"].items() if k != "forearm"}}
    for forearm, bonemap in ((False, "rigify_metarig"), (True, no_arm)):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        src, rig, frames = _source(forearm)
        target = build_rigify_style_hand(hand)
        rest = _dirs(target, ["forearm.R"], rest=True)
        out = retarget.retarget(src, target, frames, bonemap=bonemap)
        pairs = out["pairs"]
        assert len(pairs) == 20 and all("forearm" not in p[0] for p in pairs)
        _check_directions(src, target, pairs, frames)
        assert len(fcurve_keys(target, 'pose.bones["forearm.R"].rotation_quaternion', 0)) == 0
        for f in frames:
            bpy.context.scene.frame_set(f)
            assert _angle(_dirs(target, ["forearm.R"]), rest).max() < 1e-3


def test_a_target_without_that_forearm_bone_maps_the_hand():
    src, rig, frames = _source(forearm=True)
    target = build_rigify_style_hand(load_rig())
    bm = retarget.load_bonemap("rigify_metarig")
    bm["bones"]["forearm"] = "lowerarm.{side}"  # a bone this character does not have
    pairs = retarget.resolve_bonemap(bm, rig, target)
    assert len(pairs) == 20 and ("forearm.R", "lowerarm.R") not in pairs
    bm["bones"]["hand"] = "wrist.{side}"  # a hand bone it lacks is still refused
    with pytest.raises(Exception, match="has no bone 'wrist.R'"):
        retarget.resolve_bonemap(bm, rig, target)
