"""``python -m engine run`` end to end on filmed footage (engine/synth/footage.py): one MJPG video
per camera of the shaded, textured hand moving (the test motion), a board video per camera, clean
plates; the run calibrates, cuts, tracks and reports, and is compared with the ground truth.

The footage is the engine's shaded renderer, not Cycles: the Cycles photoreal scene
(tests/addon/test_photoreal.py) takes about 7 minutes for one frame of 5 cameras with its board
views; these 12 frames of 4 cameras and the ~30 board frames take about 5 s.
"""

import hashlib
import json

import cv2
import numpy as np
import pytest

from engine.cameras.camera import DEFAULT_TARGET_MM, load_cameras, make_layout
from engine.capture.silhouettes import media
from engine.cli import main
from engine.export.keypoints import motion_keypoints, read_keypoints_csv
from engine.model.kinematics import forward
from engine.model.rig import load_rig
from engine.synth.footage import SUFFIX, write_footage
from engine.synth.motion import motion
from engine.tracking.records import load_poses
from tests.helpers.bvh_reader import joint_positions, read_bvh

#: 12 frames of the 120-frame test motion, where the hand starts to close (up to 4 deg a frame).
FRAMES = slice(14, 26)
SIZE, COUNT, LEVEL = (320, 240), 4, 7
#: Bounds against the truth, in the cameras' world (the calibration's world is the board at view
#: 0, which lies at the target: a translation of DEFAULT_TARGET_MM away). Measured: see the test.
FINGER_MEAN_DEG, FINGER_P90_DEG, GLOBAL_ROT_DEG, TRANSLATION_MM = 3.0, 8.0, 3.0, 3.0
KEYPOINT_MEAN_MM = 3.0


CONFIG = """\
[input]
videos = "videos"
plates = "plates"
board_videos = "board"
board = "board.json"

[output]
out = "out"

[calibration]
world_view = "000000"  # the board's first view lies at the target

[tracking]
level = {level}
progress = false
"""


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    root = tmp_path_factory.mktemp("footage")
    rig = load_rig()
    cams = make_layout("sphere", COUNT, 330.0, *SIZE)
    poses = motion(rig, 120)[FRAMES]
    write_footage(root, rig, poses, cams, seed=3)
    (root / "config.toml").write_text(CONFIG.format(level=LEVEL), encoding="utf-8")
    return root, rig, cams, poses


@pytest.fixture(scope="module")
def done(footage):
    root = footage[0]
    assert main(["run", str(root / "config.toml")]) == 0
    return root / "out"


def test_the_run_writes_every_output_and_its_record(footage, done):
    root = footage[0]
    names = sorted(p.stem for p in (root / "videos").glob(f"*{SUFFIX}"))
    assert len(names) == COUNT
    outputs = ("cameras.json", "calibration.json", "poses.jsonl", "poses.bvh", "keypoints.csv", "quality.png")
    for f in outputs + ("quality.csv", "sheet.png"):
        assert (done / f).is_file(), f
    assert not (done / "masks").exists()  # masks flow to the tracker, written only when asked
    rec = json.loads((done / "run.json").read_text())
    from engine import __version__

    assert rec["handhull"] == __version__ and rec["status"] == "done" and rec["stopped"] is None
    for kind, folder in (("videos", root / "videos"), ("plates", root / "plates")):
        for n in names:
            entry = rec["inputs"][kind][n]
            assert entry["path"].startswith(str(folder / n))
            data = open(entry["path"], "rb").read()
            assert entry["sha256"] == hashlib.sha256(data).hexdigest() and entry["bytes"] == len(data)
    assert rec["inputs"]["board"]["sha256"] == hashlib.sha256((root / "board.json").read_bytes()).hexdigest()
    assert set(rec["inputs"]["board_videos"]) == set(names) and "config" in rec["inputs"]
    assert rec["options"]["level"] == LEVEL and rec["options"]["method"] == "plate"
    assert rec["stages"]["tracking"]["frames_done"] == 12 and rec["stages"]["calibration"]["status"] == "done"
    rows = (done / "quality.csv").read_text().splitlines()
    frames, _, quality = load_poses(done / "poses.jsonl", load_rig())
    assert [int(r.split(",")[0]) for r in rows[1:]] == frames.tolist() == list(range(12))
    assert [float(r.split(",")[1]) for r in rows[1:]] == [q["outside_fraction"] for q in quality]
    sheet = cv2.imread(str(done / "sheet.png"))
    assert sheet.shape[1] == COUNT * SIZE[0] and sheet.shape[0] == 4 * (SIZE[1] + 18)  # 4 frames x 4 cams


def test_calibration_from_the_board_videos(footage, done):
    _, _, true, _ = footage
    est = load_cameras(done / "cameras.json")
    target = np.asarray(DEFAULT_TARGET_MM)
    for c, e in zip(true, est):
        assert c.name == e.name
        ang = np.degrees(np.arccos(np.clip((np.trace(c.R @ e.R.T) - 1) / 2, -1, 1)))
        d = np.linalg.norm(c.center - (e.center + target))
        print(f"{c.name}: centre {d:.2f} mm, rotation {ang:.3f} deg")
        assert d < 1.5 and ang < 0.6, (c.name, d, ang)


def test_the_animation_matches_the_truth(footage, done):
    _, rig, _, truth = footage
    frames, est, quality = load_poses(done / "poses.jsonl", rig)
    assert len(est) == len(truth)
    truth = truth.copy()
    truth[:, :3] -= np.asarray(DEFAULT_TARGET_MM)  # into the calibration's world (rig base = identity)
    err = np.abs(est - truth)
    finger = err[:, 6:]
    print(
        f"finger mean {finger.mean():.2f} deg, p90 {np.percentile(finger, 90):.2f}, max {finger.max():.2f}; "
        f"global rotation max {err[:, 3:6].max():.2f} deg; translation max {err[:, :3].max():.2f} mm"
    )
    assert finger.mean() < FINGER_MEAN_DEG and np.percentile(finger, 90) < FINGER_P90_DEG
    assert err[:, 3:6].max() < GLOBAL_ROT_DEG and err[:, :3].max() < TRANSLATION_MM
    start = np.abs(truth[:, 6:])  # doing nothing (the rest pose) is far worse
    assert finger.mean() < 0.5 * start.mean()


def test_the_bvh_and_the_keypoints_are_the_poses(footage, done):
    _, rig, _, truth = footage
    frames, est, _ = load_poses(done / "poses.jsonl", rig)
    bvh = read_bvh((done / "poses.bvh").read_text())  # an independent reader (tests/helpers)
    assert bvh["names"] == list(rig.bone_names) and len(bvh["motion"]) == len(est)
    worst = 0.0
    for f, q in enumerate(est):
        heads, _ = joint_positions(bvh, f)
        worst = max(worst, float(np.abs(heads - forward(rig, q)[:, :3, 3]).max()))
    assert worst < 1e-3, worst  # mm; poses.jsonl rounds the angles, the BVH does not
    kframes, kp = read_keypoints_csv(done / "keypoints.csv")
    assert list(kframes) == frames.tolist() and kp.shape == (len(est), 21, 3)
    assert np.abs(kp - motion_keypoints(rig, est)).max() < 1e-3
    moved = truth.copy()
    moved[:, :3] -= np.asarray(DEFAULT_TARGET_MM)
    mpjpe = np.linalg.norm(kp - motion_keypoints(rig, moved), axis=2)
    print(f"keypoints against the truth: mean {mpjpe.mean():.2f} mm, max {mpjpe.max():.2f} mm")
    assert mpjpe.mean() < KEYPOINT_MEAN_MM


def test_ctrl_c_keeps_the_frames_done_and_says_where_it_stopped(footage, done, tmp_path, monkeypatch, capsys):
    root = footage[0]
    read = media.FrameSource.read

    def interrupted(self, frame=0):
        if frame == 5:
            raise KeyboardInterrupt
        return read(self, frame)

    monkeypatch.setattr(media.FrameSource, "read", interrupted)
    out = tmp_path / "cut"
    cfg, cams = str(root / "config.toml"), str(done / "cameras.json")  # the cameras given: no calibration
    code = main(["run", cfg, "--cameras", cams, "--out", str(out), "--write-masks", "--frames", "0-9"])
    assert code == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "interrupted in tracking: 5 frames done" in err[0]
    lines = (out / "poses.jsonl").read_text().splitlines()
    assert [json.loads(s)["frame"] for s in lines[:-1]] == [0, 1, 2, 3, 4]
    assert json.loads(lines[-1]) == {"stopped": "interrupted", "frames": 5, "reason": "Ctrl-C"}
    rec = json.loads((out / "run.json").read_text())
    assert rec["status"] == "interrupted" and rec["finished"] is not None
    assert rec["stopped"] == {
        "stage": "tracking",
        "reason": "Ctrl-C",
        "frames_done": 5,
        "last_frame": 4,
        "next_frame": 5,
    }
    assert rec["stages"]["calibration"]["status"] == "given"
    masks = sorted(p.name for p in (out / "masks" / "cam01").iterdir())
    assert masks == [f"{f:06d}.png" for f in range(5)]  # the frames cut, no half-written one
    assert len((out / "quality.csv").read_text().splitlines()) == 6
    assert len(read_bvh((out / "poses.bvh").read_text())["motion"]) == 5  # the frames done, exported
