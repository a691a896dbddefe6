"""The tracker's forearm mode: ``SequenceJob(..., forearm="on"|"off"|"auto")`` makes its rig the
given rig with or without its forearm by engine.capture.border's rule, decided once on the first
frame's masks (read once), with the start pose moved onto that rig by name."""

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.errors import HandHullError
from engine.model.rig import load_rig
from engine.synth.raster import simulate
from engine.synth.subjects import random_subject, subject_masks
from engine.tracking.sequence import SequenceJob


@pytest.fixture(scope="module")
def scene():
    """8 cameras 160 x 120; a subject with its forearm out of the pictures, and the rig's hand."""
    cams = make_layout("sphere", 8, 500.0, 160, 120)
    hand = load_rig()
    q = hand.zero_pose()
    q[hand.dof_index("global.ty")] = 20.0
    q[hand.dof_index("index.mp.flex")] = 30.0
    arm = subject_masks(random_subject(4, forearm=True), q, cams, (20.0, 5.0))
    return cams, q, arm, simulate(hand, q, cams)


def _job(scene, masks, rig, **kw):
    cams = scene[0]
    calls = []

    def read(frame):
        calls.append(frame)
        return masks

    kw.setdefault("solver_options", {"max_iter": 3})
    return SequenceJob(rig, cams, read, [1, 2], level=6, **kw), calls


@pytest.mark.parametrize(
    "which, mode, on", [(2, "auto", True), (3, "auto", False), (3, "on", True), (2, "off", False)]
)
def test_the_mode_picks_the_rig_on_the_first_frame(scene, which, mode, on):
    hand = load_rig()
    q = scene[1]
    job, calls = _job(scene, scene[which], hand, forearm=mode, init=q)
    assert job.rig.has_forearm is on and job.rig.n_dofs == (33 if on else 31)
    assert calls == ([1] if mode == "auto" else [])  # the rule read the first frame only
    np.testing.assert_array_equal(job.init[:31], q)
    assert not job.init[31:].any()  # the start's wrist: 0
    while job.step():
        pass
    assert calls == [1, 2]  # the first frame's masks are not read twice
    res = job.result()
    assert [r.frame for r in res.records] == [1, 2]
    assert all(r.pose.shape == (job.rig.n_dofs,) for r in res.records)


def test_off_drops_the_start_wrist_and_none_keeps_the_rig(scene):
    arm = load_rig(forearm=True)
    q = np.concatenate([scene[1], [25.0, -10.0]])
    job, _ = _job(scene, scene[2], arm, forearm="off", init=q)
    assert not job.rig.has_forearm and job.init.tolist() == scene[1].tolist()
    job, _ = _job(scene, scene[2], arm, forearm="on", init=q)
    assert job.rig is arm and job.init.tolist() == q.tolist()
    job, calls = _job(scene, scene[3], arm, init=q)  # no mode: the rig as given, nothing read
    assert job.rig is arm and calls == [] and job.surface.n_vertices > 4820


@pytest.mark.parametrize("mode", ["AUTO", "yes", True, ""])
def test_a_bad_mode_is_refused(scene, mode):
    with pytest.raises(HandHullError, match="forearm must be one of on, off, auto or None"):
        _job(scene, scene[2], load_rig(), forearm=mode)


def test_poses_rig_reads_the_wrist_of_a_file_that_has_it(tmp_path):
    import json

    from engine.tracking.records import load_poses, poses_rig

    hand, arm = load_rig(side="L"), load_rig(side="L", forearm=True)
    path = tmp_path / "poses.jsonl"
    lines = [{"frame": 1, "rig": "hand31", "side": "L", "dofs": {"index.mp.flex": 20.0}}]
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert poses_rig(path, hand) is hand and poses_rig(path, arm) is arm
    lines.append({"frame": 2, "rig": "hand31", "side": "L", "dofs": {"wrist.flex": 30.0}})
    path.write_text("".join(json.dumps(x) + "\n" for x in lines) + "\n")
    full = poses_rig(path, hand)
    assert full.has_forearm and full.side == "L"
    frames, poses, _ = load_poses(path, full)
    assert frames.tolist() == [1, 2] and poses[1, full.dof_index("wrist.flex")] == 30.0
    assert poses_rig(tmp_path / "missing.jsonl", hand) is hand  # load_poses refuses it
    path.write_text("not json\n")
    assert poses_rig(path, hand) is hand
