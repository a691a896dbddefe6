"""``engine.export.bvh`` and ``python -m engine export bvh``: the file parsed back by an
independent reader (``tests/helpers/bvh_reader.py``) and its forward kinematics agree with the
engine's own (``engine.model.kinematics.forward``) to 1e-6 mm on every joint of every frame, in
every rotation order and unit, for both hands and the forearm rig; bad input refused."""

import numpy as np
import pytest

from engine.cli import main
from engine.errors import HandHullError
from engine.export.bvh import ORDERS, UNITS, bvh_text, euler_angles, write_bvh
from engine.export.motion import load_motion
from engine.model.kinematics import axis_rotation, forward
from engine.model.rig import load_rig
from tests.helpers.bvh_reader import joint_positions, read_bvh
from tests.helpers.motion_files import sample_motion, write_poses

TOL_MM = 1e-6


def _check_fk(rig, poses, text, scale=1.0):
    bvh = read_bvh(text)
    assert bvh["names"] == list(rig.bone_names)
    assert bvh["motion"].shape == (len(poses), 3 + 3 * rig.n_links)
    worst = 0.0
    for f, q in enumerate(poses):
        M = forward(rig, q)
        heads, ends = joint_positions(bvh, f, scale)
        worst = max(worst, np.abs(heads - M[:, :3, 3]).max())
        for j, end in ends.items():
            tail = M[j, :3, 3] + rig.lengths[j] * M[j, :3, 1]
            worst = max(worst, np.abs(end - tail).max())
    assert worst < TOL_MM, worst
    return bvh


@pytest.mark.parametrize("order", ORDERS)
def test_joint_positions_match_the_engine_every_frame(order):
    rig = load_rig("hand31")
    poses = sample_motion(rig, 30)
    bvh = _check_fk(rig, poses, bvh_text(rig, np.arange(30), poses, order=order))
    rot = " ".join(f"{c}rotation" for c in order)
    assert bvh["channels"][0] == ["Xposition", "Yposition", "Zposition", *rot.split()]
    assert all(c == rot.split() for c in bvh["channels"][1:])
    assert len(bvh["end_sites"]) == 5  # one per digit


@pytest.mark.parametrize("side,forearm", [("L", False), ("R", True)])
def test_left_hand_and_forearm(side, forearm):
    rig = load_rig("hand31", side=side, forearm=forearm)
    poses = sample_motion(rig, 12)
    if forearm:
        poses[:, rig.dof_index("wrist.flex")] = np.linspace(-30, 30, 12)
        poses[:, rig.dof_index("wrist.dev")] = np.linspace(10, -15, 12)
    _check_fk(rig, poses, bvh_text(rig, np.arange(12), poses))


@pytest.mark.parametrize("unit", sorted(UNITS))
def test_units_scale_lengths_only(unit):
    rig = load_rig("hand31")
    poses = sample_motion(rig, 5)
    text = bvh_text(rig, np.arange(5), poses, unit=unit)
    bvh = _check_fk(rig, poses, text, scale=1.0 / UNITS[unit])
    ref = read_bvh(bvh_text(rig, np.arange(5), poses))
    np.testing.assert_allclose(bvh["motion"][:, 3:], ref["motion"][:, 3:], atol=1e-9)  # angles unchanged


def test_rest_pose_has_zero_rotations_and_the_root_offset_is_zero():
    rig = load_rig("hand31")
    bvh = read_bvh(bvh_text(rig, [1], rig.zero_pose()[None]))
    np.testing.assert_allclose(bvh["motion"], 0.0, atol=1e-9)
    np.testing.assert_array_equal(bvh["offsets"][0], 0.0)
    assert bvh["frame_time"] == pytest.approx(1 / 30)


def test_euler_angles_recompose_in_every_order():
    rng = np.random.default_rng(7)
    for order in ORDERS:
        for k in range(200):
            a = rng.uniform(-180, 180, 3)
            a[1] = 90.0 * np.sign(a[1]) if k % 20 == 0 else rng.uniform(-89, 89)  # gimbal lock too
            R = np.eye(3)
            for ax, v in zip(order, a):
                R = R @ axis_rotation("XYZ".index(ax), np.radians(v))
            b = euler_angles(R, order)
            R2 = np.eye(3)
            for ax, v in zip(order, b):
                R2 = R2 @ axis_rotation("XYZ".index(ax), np.radians(v))
            np.testing.assert_allclose(R2, R, atol=1e-11)


def test_bad_input_is_refused(tmp_path):
    rig = load_rig("hand31")
    poses = sample_motion(rig, 3)
    with pytest.raises(HandHullError, match="frame 5 follows frame 2"):
        bvh_text(rig, [1, 2, 5], poses)
    with pytest.raises(HandHullError, match="no frames"):
        bvh_text(rig, [], poses[:0])
    with pytest.raises(HandHullError, match="unknown BVH unit 'ft'"):
        bvh_text(rig, [1, 2, 3], poses, unit="ft")
    with pytest.raises(HandHullError, match="unknown rotation order 'XXY'"):
        bvh_text(rig, [1, 2, 3], poses, order="XXY")
    with pytest.raises(HandHullError, match="fps must be a positive"):
        bvh_text(rig, [1, 2, 3], poses, fps=0)
    with pytest.raises(HandHullError, match=r"expected \(n, 31\)"):
        bvh_text(rig, [1, 2, 3], poses[:, :30])
    with pytest.raises(HandHullError, match="must end in .bvh"):
        write_bvh(tmp_path / "a.txt", rig, [1, 2, 3], poses)
    assert list(tmp_path.iterdir()) == []


def test_command_line(tmp_path, capsys):
    rig = load_rig("hand31")
    poses = sample_motion(rig, 6)
    write_poses(tmp_path / "poses.jsonl", rig, poses, first=10)
    out = tmp_path / "a.bvh"
    args = ["export", "bvh", str(tmp_path / "poses.jsonl"), "--unit", "cm", "--order", "xyz", "--fps", "24"]
    assert main([*args, "--out", str(out)]) == 0
    assert "20 joints x 6 frames (cm, XYZ)" in capsys.readouterr().out
    m = load_motion(tmp_path / "poses.jsonl", rig)
    bvh = _check_fk(rig, m.poses, out.read_text(), scale=10.0)
    assert bvh["frame_time"] == pytest.approx(1 / 24)
    for bad, message in (
        (["--out", str(tmp_path / "b.fbx")], "must end in .bvh"),
        (["--out", str(tmp_path / "b.bvh"), "--unit", "ft"], "invalid choice: 'ft'"),
        (["--out", str(tmp_path / "b.bvh"), "--rig", "nosuchrig"], "nosuchrig.toml not found"),
    ):
        assert main(["export", "bvh", str(tmp_path / "poses.jsonl"), *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bvh", "poses.jsonl"]
