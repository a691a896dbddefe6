"""``engine.export.keypoints`` and ``python -m engine export keypoints``: the benchmark's 21
keypoints per frame, checked against the rig's joints from the numpy kinematics, in the MediaPipe
order, through every file format, and bad input refused."""

import json

import numpy as np
import pytest

from engine.cli import main
from engine.errors import HandHullError, PoseError
from engine.export.keypoints import NAMES, motion_keypoints, read_keypoints_csv, write_keypoints
from engine.export.motion import load_motion
from engine.model.kinematics import forward
from engine.model.rig import load_rig
from tests.helpers.motion_files import sample_motion, write_poses

FINGERS = ("index", "middle", "ring", "little")


@pytest.fixture(scope="module")
def rig():
    return load_rig("hand31")


def _truth(rig, q):
    """The 21 points from the link frames of the numpy kinematics: heads and distal tips."""
    M = forward(rig, q)
    head = {n: M[i, :3, 3] for i, n in enumerate(rig.link_names)}
    out = [head["hand"]]
    for d in ("thumb", *FINGERS):
        joints = ("meta", "prox", "dist") if d == "thumb" else ("prox", "mid", "dist")
        out += [head[f"{d}.{j}"] for j in joints]
        i = rig.link_names.index(f"{d}.dist")
        tip = np.array([0.0, rig.span[i, 1] + rig.radius[i].min(), 0.0, 1.0])
        out.append((M[i] @ tip)[:3])
    return np.array(out)


def test_keypoints_are_the_rig_joints_in_mediapipe_order(rig):
    poses = sample_motion(rig, 8)
    kp = motion_keypoints(rig, poses)
    assert kp.shape == (8, 21, 3) and len(NAMES) == 21
    assert NAMES[:5] == ("wrist", "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip")
    assert NAMES[5:9] == ("index_mcp", "index_pip", "index_dip", "index_tip") and NAMES[-1] == "little_tip"
    for q, k in zip(poses, kp):
        np.testing.assert_allclose(k, _truth(rig, q), atol=1e-9)
    # the wrist is the global translation (the rig's origin moved by global.t*)
    np.testing.assert_allclose(kp[:, 0], poses[:, :3], atol=1e-9)


def test_rest_layout_and_tips_at_the_bone_ends(rig):
    kp = motion_keypoints(rig, rig.zero_pose()[None])[0]
    # right hand, +X ulnar: the thumb on the radial side, the little finger the most ulnar
    mcp_x = [kp[NAMES.index(f"{f}_mcp")][0] for f in FINGERS]
    assert kp[NAMES.index("thumb_tip")][0] < mcp_x[0] < mcp_x[1] < mcp_x[2] < mcp_x[3]
    for f in FINGERS:  # straight fingers: each point further along +Y
        ys = [kp[NAMES.index(f"{f}_{j}")][1] for j in ("mcp", "pip", "dip", "tip")]
        assert np.all(np.diff(ys) > 5)
    for d in ("thumb", *FINGERS):  # the tip is the distal bone's tail to within 0.05 mm
        i = rig.link_names.index(f"{d}.dist")
        tail = rig.rest[i, :3, 3] + rig.lengths[i] * rig.rest[i, :3, 1]
        assert np.linalg.norm(kp[NAMES.index(f"{d}_tip")] - tail) < 0.05


def test_left_hand_is_the_mirror_image(rig):
    left = load_rig("hand31", side="L")
    q = sample_motion(rig, 6)[3].copy()
    q[:6] = 0  # finger pose only: the mirror in x of the same anatomical pose
    kr, kl = motion_keypoints(rig, q[None])[0], motion_keypoints(left, q[None])[0]
    np.testing.assert_allclose(kl, kr * [-1, 1, 1], atol=1e-9)


@pytest.mark.parametrize("suffix", [".csv", ".npy", ".npz"])
def test_every_format_round_trips(tmp_path, rig, suffix):
    poses = sample_motion(rig, 5)
    frames = write_poses(tmp_path / "poses.jsonl", rig, poses, first=40)
    m = load_motion(tmp_path / "poses.jsonl", rig)
    np.testing.assert_array_equal(m.frames, frames)
    np.testing.assert_allclose(m.poses, poses, atol=1e-6)  # the file's 6 decimals
    kp = motion_keypoints(m.rig, m.poses)
    out = write_keypoints(tmp_path / f"kp{suffix}", m.frames, kp)
    if suffix == ".csv":
        f, k = read_keypoints_csv(out)
        np.testing.assert_array_equal(f, frames)
        np.testing.assert_allclose(k, kp, atol=1e-6)
        assert out.read_text().splitlines()[0].startswith("frame,wrist_x,wrist_y,wrist_z,thumb_cmc_x")
    elif suffix == ".npy":
        np.testing.assert_array_equal(np.load(out), kp)
    else:
        z = np.load(out)
        np.testing.assert_array_equal(z["keypoints"], kp)
        np.testing.assert_array_equal(z["frames"], frames)
        assert tuple(z["names"]) == NAMES


def test_a_pose_file_is_one_frame(tmp_path, rig):
    q = sample_motion(rig, 4)[2]
    from engine.model.pose import save_pose

    save_pose(tmp_path / "p.json", rig, q)
    m = load_motion(tmp_path / "p.json", rig)
    assert m.frames.tolist() == [0]
    np.testing.assert_allclose(motion_keypoints(m.rig, m.poses)[0], _truth(rig, q), atol=1e-5)


def test_forearm_poses_read_with_the_forearm(tmp_path, rig):
    arm = load_rig("hand31", forearm=True)
    q = np.zeros((3, arm.n_dofs))
    q[:, arm.dof_index("wrist.flex")] = [0, 10, 20]
    write_poses(tmp_path / "poses.jsonl", arm, q)
    m = load_motion(tmp_path / "poses.jsonl", rig)
    assert m.rig.has_forearm and m.poses.shape == (3, arm.n_dofs)
    assert motion_keypoints(m.rig, m.poses).shape == (3, 21, 3)


def test_bad_input_is_refused(tmp_path, rig):
    poses = sample_motion(rig, 3)
    good = tmp_path / "poses.jsonl"
    write_poses(good, rig, poses)
    with pytest.raises(PoseError, match="not found"):
        load_motion(tmp_path / "missing.jsonl", rig)
    (tmp_path / "poses.txt").write_text(good.read_text())
    with pytest.raises(PoseError, match="cannot tell"):
        load_motion(tmp_path / "poses.txt", rig)
    (tmp_path / "empty.jsonl").write_text("\n")
    with pytest.raises(PoseError, match="no frames"):
        load_motion(tmp_path / "empty.jsonl", rig)
    other = [json.loads(ln) for ln in good.read_text().splitlines()]
    other[1]["rig"] = "hand25"
    (tmp_path / "other.jsonl").write_text("\n".join(map(json.dumps, other)))
    with pytest.raises(PoseError, match=r"other.jsonl:2: pose is for rig 'hand25'"):
        load_motion(tmp_path / "other.jsonl", rig)
    with pytest.raises(PoseError, match="side 'R', the rig is side 'L'"):
        load_motion(good, load_rig("hand31", side="L"))
    with pytest.raises(PoseError, match=r"189 mm hand but the rig is 175 mm.*--hand-length 189"):
        load_motion(good, load_rig("hand31", hand_length_mm=175))
    with pytest.raises(HandHullError, match="end in .csv, .npy, .npz"):
        write_keypoints(tmp_path / "kp.txt", [1], np.zeros((1, 21, 3)))


def test_command_line(tmp_path, rig, capsys):
    poses = sample_motion(rig, 4)
    short = load_rig("hand31", hand_length_mm=175)
    write_poses(tmp_path / "poses.jsonl", short, poses)
    # the hand length defaults to the poses' own
    assert main(["export", "keypoints", str(tmp_path / "poses.jsonl"), "--out", str(tmp_path / "k.csv")]) == 0
    assert "21 keypoints x 4 frames (1-4)" in capsys.readouterr().out
    _, k = read_keypoints_csv(tmp_path / "k.csv")
    np.testing.assert_allclose(k, motion_keypoints(short, poses), atol=2e-6)
    for bad, message in (
        (["--out", str(tmp_path / "k.txt")], "end in .csv"),
        (["--out", str(tmp_path / "k2.npy"), "--hand-length", "189"], "175 mm hand but the rig is 189"),
        (["--out", str(tmp_path / "k3.npy"), "--side", "L"], "the rig is side 'L'"),
    ):
        assert main(["export", "keypoints", str(tmp_path / "poses.jsonl"), *bad]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["k.csv", "poses.jsonl"]  # nothing half-written
    assert main(["export", "keypoints", str(tmp_path / "nope.jsonl"), "--out", str(tmp_path / "k.npy")]) == 2
    assert "not found" in capsys.readouterr().err
