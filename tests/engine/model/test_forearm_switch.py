"""The same rig with and without its forearm (engine.model.forearm.with_forearm), pose vectors
moved between the two by name (engine.model.pose.convert_pose), and the rig of a forearm mode
(engine.capture.border.forearm_rig)."""

import tomllib

import numpy as np
import pytest

from engine.capture.border import forearm_rig
from engine.errors import HandHullError, PoseError, RigError
from engine.model.forearm import with_forearm
from engine.model.pose import convert_pose
from engine.model.rig import load_rig, parse_rig, rig_path


def _same(a, b):
    assert a.dof_names == b.dof_names and a.link_names == b.link_names
    assert a.side == b.side and a.hand_length_mm == b.hand_length_mm
    for name in ("rest", "lengths", "radius", "radius_end", "dof_min", "dof_max", "dof_sign", "arm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("side, length", [("R", None), ("L", 171.5)])
def test_with_forearm_reloads_the_same_rig(side, length):
    hand = load_rig(side=side, hand_length_mm=length)
    arm = with_forearm(hand, True)
    _same(arm, load_rig(side=side, hand_length_mm=length, forearm=True))
    assert arm.has_forearm and arm.optional_links == ("forearm",) == hand.optional_links
    _same(with_forearm(arm, False), hand)
    assert with_forearm(hand, False) is hand and with_forearm(arm, True) is arm


def test_with_forearm_refuses():
    hand = load_rig()
    with pytest.raises(RigError, match="forearm must be True or False, not 'on'"):
        with_forearm(hand, "on")
    data = tomllib.loads(rig_path("hand31").read_text(encoding="utf-8"))
    from_dict = parse_rig(data)  # has the optional link, but no file to load it from
    with pytest.raises(RigError, match="not loaded from a rig file"):
        with_forearm(from_dict, True)
    data["link"] = [lk for lk in data["link"] if not lk.get("optional")]
    bare = parse_rig(data)
    assert bare.optional_links == ()
    with pytest.raises(RigError, match="has no forearm: its file marks no link optional"):
        with_forearm(bare, True)


def test_convert_pose_by_name():
    hand, arm = load_rig(), load_rig(forearm=True)
    rng = np.random.default_rng(4)
    q = rng.uniform(hand.dof_min, hand.dof_max)
    qa = convert_pose(q, hand, arm)
    assert qa.shape == (33,) and qa[:31].tolist() == q.tolist() and qa[31:].tolist() == [0.0, 0.0]
    qa[31:] = (35.0, -12.0)
    back = convert_pose(qa, arm, hand)  # the wrist is dropped
    assert back.tolist() == q.tolist()
    np.testing.assert_array_equal(convert_pose(qa, arm, arm), qa)
    with pytest.raises(PoseError, match="shape|31|33"):
        convert_pose(q[:30], hand, arm)
    qa[31] = 95.0
    with pytest.raises(PoseError, match="wrist.flex"):
        convert_pose(qa, arm, arm)
    data = tomllib.loads(rig_path("hand31").read_text(encoding="utf-8"))
    data["link"][0]["dofs"][0]["name"] = "global.x"  # another rig's DOF is not dropped silently
    other = parse_rig(data)
    with pytest.raises(PoseError, match="unknown DOF 'global.x'"):
        convert_pose(other.zero_pose(), other, hand)


def test_forearm_rig_of_each_mode():
    hand = load_rig()
    inner = np.zeros((40, 40), np.uint8)
    inner[10:30, 10:30] = 1
    arm = np.zeros((40, 40), np.uint8)
    arm[15:30, 0:25] = 1  # runs out of the left border, 15 px wide
    assert forearm_rig(hand, "on").has_forearm and forearm_rig(hand, "off") is hand
    assert forearm_rig(hand, "auto", [inner] * 4) is hand
    assert forearm_rig(hand, "auto", [arm] * 4).has_forearm
    assert not forearm_rig(load_rig(forearm=True), "auto", [inner] * 4).has_forearm
    with pytest.raises(HandHullError, match="forearm must be one of on, off, auto, not 'AUTO'"):
        forearm_rig(hand, "AUTO", [arm] * 4)
    with pytest.raises(HandHullError, match="decides on the masks"):
        forearm_rig(hand, "auto")


def test_forearm_rig_of_a_rig_file_without_a_forearm(tmp_path):
    """auto cannot turn on what the file lacks (the hand stays), on says so."""
    text = rig_path("hand31").read_text(encoding="utf-8")
    bare_text = text[: text.index('[[link]]\nname = "forearm"')]
    path = tmp_path / "bare.toml"
    path.write_text(bare_text, encoding="utf-8")
    bare = load_rig(path)
    assert bare.optional_links == () and bare.n_dofs == 31
    arm = np.zeros((40, 40), np.uint8)
    arm[15:30, 0:25] = 1
    assert forearm_rig(bare, "auto", [arm] * 4) is bare and forearm_rig(bare, "off") is bare
    with pytest.raises(RigError, match="has no forearm"):
        forearm_rig(bare, "on")
