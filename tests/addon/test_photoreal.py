"""The real-camera path end to end on Cycles renders (tests/helpers/photoreal.py), at full size.

One module-scoped run renders the hand, the plates and the board views (640x480, 5 cameras),
calibrates, cuts the silhouettes and fits; the tests check each stage against the ground truth
and the real-camera operators on the same files.
"""

import json
import subprocess
import sys

import bpy
import cv2
import numpy as np
import pytest

import addon
from addon.ui.ops.realcams import PREVIEW_IMAGE
from engine.cameras.camera import load_cameras
from engine.capture.masks import read_mask
from tests.helpers import ROOT, photoreal

pytestmark = pytest.mark.blender

#: The issue's bounds. At 640x480 (8-sample board renders, corners good to ~0.06 px) we measured
#: at most 0.074 deg in the calibrated world and 0.062 deg for the rig after the best rigid
#: alignment; at 320x240 the principal point's noise (up to 0.85 %) tilted one camera 0.34 deg,
#: which is why the test renders at full size (about 3 minutes of Cycles on 2 cores).
SIZE = (640, 480)
MAX_WORLD_ROT_DEG = 0.2
MAX_RIG_ROT_DEG = 0.2


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("photoreal")
    gen = photoreal.generate(out, size=SIZE)
    report = photoreal.run_end_to_end(out, gen)
    print(photoreal.format_report(report))
    return out, gen, report


def test_runs_as_a_module_from_the_repository_root():
    r = subprocess.run(
        [sys.executable, "-m", "tests.helpers.photoreal", "--help"], cwd=ROOT, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("usage: python -m tests.helpers.photoreal ")
    assert photoreal.__doc__.splitlines()[0].split(":")[0] in " ".join(r.stdout.split())
    assert "python -m tests.helpers.photoreal --out" in photoreal.__doc__


def test_files_written(run):
    out, gen, report = run
    names = [c.name for c in gen["cameras"]]
    assert len(names) == photoreal.CAMERAS
    for sub in ("hand", "plates", "truth", "masks"):
        assert sorted(p.stem for p in (out / sub).glob("*.png")) == names
    img = cv2.imread(str(out / "hand" / f"{names[0]}.png"))
    assert img.shape == (SIZE[1], SIZE[0], 3)
    assert cv2.imread(str(out / "preview.png")) is not None
    assert json.loads((out / "report.json").read_text())["iou"].keys() == set(names)
    assert sum(len(list((out / "board" / n).glob("*.png"))) for n in names) == gen["times"]["board_renders"]


def test_renders_are_noisy_photos_not_masks(run):
    out, gen, _ = run
    name = gen["cameras"][0].name
    hand = cv2.imread(str(out / "hand" / f"{name}.png")).astype(float)
    plate = cv2.imread(str(out / "plates" / f"{name}.png")).astype(float)
    truth = read_mask(out / "truth" / f"{name}.png") > 0
    assert len(np.unique(hand.reshape(-1, 3), axis=0)) > 1000  # textured and noisy
    bg = ~cv2.dilate(truth.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    diff = (hand - plate)[bg]
    assert 1.5 < diff.std() < 12  # plate and image differ by independent noise only
    assert np.abs(hand[truth] - plate[truth]).mean() > 20  # the hand stands out


def test_calibration_matches_virtual_cameras(run):
    _, gen, report = run
    for name, (dc, da, dk) in report["camera_errors"].items():
        assert dk < 0.01, (name, "intrinsics", dk)
        assert dc < 1.0, (name, "centre mm", dc)
        assert da < MAX_WORLD_ROT_DEG, (name, "rotation deg", da)
        rc, ra, _ = report["rig_errors"][name]
        assert rc < 1.0 and ra < MAX_RIG_ROT_DEG, (name, "aligned rig", rc, ra)
    for cam in report["calibration"]["cameras"]:
        assert cam["views"] >= 5 and cam["joint_rms_px"] < 0.3


def test_silhouette_iou(run):
    _, _, report = run
    for name, v in report["iou"].items():
        assert v >= 0.97, (name, v)


#: Bounds of the fits from the rest pose (5 cameras, level 7). Measured on this scene with all
#: five cameras and with each 4-camera subset, at levels 7 and 8 (12 runs): the photoreal path
#: scored finger mean 0.35-1.04 deg, max 1.24-3.67, global rotation 0.20-2.94 deg, translation
#: 0.12-0.71 mm, and at most 0.45 deg (mean), 1.79 deg (rotation), 0.41 mm above the synthetic
#: path; the full set at level 7 scored 0.38, 2.09, 0.20 and 0.12. The rest pose itself is
#: finger mean 14.9, max 35.0, rotation 15.0 deg away (translation 0: the truth's is 0 too, so
#: translation has absolute bounds only). Each bound is 1.4-2.8 times the spread's worst (2.4-20
#: times the full set's).
PHOTOREAL_LIMITS = {"finger_mean_deg": 1.5, "finger_max_deg": 5.0, "global_rot_max_deg": 4.0}
PHOTOREAL_MAX_MM = 2.0
#: How much worse than the synthetic path the photoreal one may be: 1.7-2.4 times the worst
#: measured gap above (the calibration's and the cut's errors).
OVER_SYNTHETIC = {"finger_mean_deg": 1.0, "global_rot_max_deg": 3.0, "translation_max_mm": 1.0}


def test_end_to_end_error_close_to_synthetic(run):
    _, _, report = run
    real, syn, start = report["photoreal"], report["synthetic"], report["start"]
    for path in (real, syn):
        for k, bound in PHOTOREAL_LIMITS.items():
            assert path[k] < bound, (k, path[k], bound)
            assert path[k] <= 0.5 * start[k], (k, path[k], "start", start[k])  # doing nothing: 1
        assert path["translation_max_mm"] < PHOTOREAL_MAX_MM
    for k, margin in OVER_SYNTHETIC.items():
        assert real[k] <= syn[k] + margin, (k, real[k], syn[k])


def test_operators_calibrate_cut_preview(run, tmp_path):
    out, gen, _ = run
    addon.register()
    try:
        s = bpy.context.scene.handhull
        with pytest.raises(RuntimeError, match="Set the board images folder"):
            bpy.ops.handhull.calibrate()
        s.calib_images_dir = str(out / "board")
        s.board_file = str(out / "board.json")
        assert bpy.ops.handhull.calibrate() == {"FINISHED"}
        cams = sorted(o.name for o in bpy.context.scene.objects if o.type == "CAMERA")
        assert cams == [c.name for c in gen["cameras"]]
        assert len(load_cameras(out / "board" / "cameras.json")) == len(cams)
        s.images_dir = str(out / "hand")
        s.plates_dir = str(out / "plates")
        s.masks_dir = str(tmp_path / "masks")
        assert bpy.ops.handhull.cut_silhouettes() == {"FINISHED"}
        assert sorted(p.stem for p in (tmp_path / "masks").glob("*.png")) == cams
        s.preview_camera = bpy.data.objects[cams[2]]
        assert bpy.ops.handhull.preview_silhouette() == {"FINISHED"}
        img = bpy.data.images[PREVIEW_IMAGE]
        assert tuple(img.size) == SIZE and img["handhull_camera"] == cams[2]
        s.plates_dir = str(tmp_path)  # no plates there
        with pytest.raises(RuntimeError, match=f"camera '{cams[2]}' has no clean plate"):
            bpy.ops.handhull.preview_silhouette()
    finally:
        addon.unregister()


#: ``python -m engine run`` on these renders from rest: bounds on the finger DOFs and the 21
#: keypoints against the truth (measured: finger mean 0.35 deg, max 1.2; MPJPE 0.17 mm; the
#: fit from a tracking start above is bounded at 1.5 deg). The tracked frames are the same image
#: three times.
RUN_FINGER_MEAN_DEG, RUN_KEYPOINT_MEAN_MM = 1.0, 1.0


def _write_video(path, frames):
    """A lossless FFV1 video of ``frames`` (BGR), checked to read back bit for bit."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), 30.0, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()
    cap = cv2.VideoCapture(str(path))
    back = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        back.append(f)
    cap.release()
    assert len(back) == len(frames) and all(np.array_equal(a, b) for a, b in zip(back, frames))


def test_engine_run_turns_the_cycles_renders_filmed_as_videos_into_the_animation(run, tmp_path):
    """Issue 16's one command on the photoreal renders: a video per camera of the hand (its render
    three times), a board video per camera (the board views in order; the plate where a camera
    did not see the board), the plates; ``engine run`` calibrates, cuts and tracks from rest, and
    its poses, BVH and keypoints are the hand's."""
    from engine.cli import main
    from engine.export.keypoints import motion_keypoints, read_keypoints_csv
    from engine.model.kinematics import forward
    from engine.tracking.records import load_poses
    from tests.helpers.bvh_reader import joint_positions, read_bvh

    out, gen, _ = run
    names = [c.name for c in gen["cameras"]]
    views = [v for v, *_ in gen["board_poses"]]
    (tmp_path / "plates").mkdir()
    for n in names:
        (tmp_path / "plates" / f"{n}.png").write_bytes((out / "plates" / f"{n}.png").read_bytes())
        plate = cv2.imread(str(out / "plates" / f"{n}.png"))
        _write_video(tmp_path / "videos" / f"{n}.avi", [cv2.imread(str(out / "hand" / f"{n}.png"))] * 3)
        board = [out / "board" / n / f"{v}.png" for v in views]
        frames = [cv2.imread(str(p)) if p.is_file() else plate for p in board]
        _write_video(tmp_path / "board" / n / "board.avi", frames)
    (tmp_path / "board.json").write_bytes((out / "board.json").read_bytes())
    (tmp_path / "config.toml").write_text(
        '[input]\nvideos = "videos"\nplates = "plates"\nboard_videos = "board"\nboard = "board.json"\n'
        f'[output]\nout = "out"\n[calibration]\nworld_view = "{views[0]}"\n'
        "[tracking]\nlevel = 8\nprogress = false\n",
        encoding="utf-8",
    )
    assert main(["run", str(tmp_path / "config.toml")]) == 0
    done = tmp_path / "out"
    rig, q = gen["rig"], gen["q"]
    frames, est, _ = load_poses(done / "poses.jsonl", rig)
    assert frames.tolist() == [0, 1, 2]
    finger = np.abs(est[:, 6:] - q[6:])
    # the calibration's world is the board at the first view (board -> world: R0, t0)
    R0, t0 = gen["board_poses"][0][1], gen["board_poses"][0][2]
    kp = motion_keypoints(rig, est) @ R0.T + t0
    mpjpe = np.linalg.norm(kp - motion_keypoints(rig, q[None]), axis=2)
    print(
        f"engine run on Cycles: finger mean {finger.mean():.2f} deg, max {finger.max():.1f}; "
        f"MPJPE {mpjpe.mean():.2f} mm"
    )
    assert finger.mean() < RUN_FINGER_MEAN_DEG and mpjpe.mean() < RUN_KEYPOINT_MEAN_MM
    bvh = read_bvh((done / "poses.bvh").read_text())
    worst = max(
        float(np.abs(joint_positions(bvh, f)[0] - forward(rig, p)[:, :3, 3]).max()) for f, p in enumerate(est)
    )
    assert worst < 1e-3, worst  # mm
    kframes, kcsv = read_keypoints_csv(done / "keypoints.csv")
    assert list(kframes) == [0, 1, 2] and np.abs(kcsv - motion_keypoints(rig, est)).max() < 1e-3
