"""``engine.export.motion``: the rig a poses file names (``file_rig``, behind Blender's import
without a rig) and the hand length it was estimated with."""

import json

import numpy as np
import pytest

from engine.errors import PoseError
from engine.export.motion import file_hand_length, file_rig, load_motion
from engine.model.rig import load_rig
from tests.helpers.motion_files import sample_motion, write_poses


def test_file_rig_is_the_rig_the_poses_were_made_with(tmp_path):
    rig = load_rig("hand31", side="L", hand_length_mm=172.0)
    poses = sample_motion(rig, 3)
    path = tmp_path / "p.jsonl"
    write_poses(path, rig, poses)
    path.write_text('{"stopped": "error", "frames": 0, "reason": "x"}\n\n' + path.read_text())
    got = file_rig(path)
    assert (got.name, got.side, got.hand_length_mm, got.has_forearm) == ("hand31", "L", 172.0, False)
    np.testing.assert_allclose(got.rest, rig.rest, atol=1e-12)
    np.testing.assert_allclose(load_motion(path, got).poses, poses, atol=1e-6)
    assert file_hand_length(path) == 172.0 and file_hand_length(tmp_path / "none.jsonl") is None


def test_file_rig_turns_the_forearm_on_and_reads_pose_files(tmp_path):
    arm = load_rig("hand31", forearm=True)
    q = np.zeros((2, arm.n_dofs))
    q[1, arm.dof_index("wrist.dev")] = 8.0
    write_poses(tmp_path / "a.jsonl", arm, q)
    assert file_rig(tmp_path / "a.jsonl").has_forearm
    (tmp_path / "p.json").write_text(json.dumps({"dofs": {"index.mp.flex": 20}}))
    got = file_rig(tmp_path / "p.json")
    assert (got.name, got.side, got.hand_length_mm) == ("hand31", "R", 189.0)


@pytest.mark.parametrize(
    "text,match",
    [
        ("", "holds no frames"),
        ('{"frame": 1, "rig": "../../etc/x", "dofs": {}}', "not the name of a rig file"),
        ('{"frame": 1, "rig": "nosuch", "dofs": {}}', "nosuch.toml not found"),
        ('{"frame": 1, "side": "X", "dofs": {}}', "side 'X' is not R or L"),
        ("{oops", "not valid JSON"),
    ],
)
def test_file_rig_refuses(tmp_path, text, match):
    (tmp_path / "p.jsonl").write_text(text)
    with pytest.raises(Exception, match=match) as e:
        file_rig(tmp_path / "p.jsonl")
    assert isinstance(e.value, ValueError)  # a HandHullError: one line on the CLI, a report in Blender
    with pytest.raises(PoseError, match="not found"):
        file_rig(tmp_path / "missing.jsonl")
