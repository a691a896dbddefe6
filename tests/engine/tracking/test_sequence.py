"""Sequences (engine only): the simulated motion, filters, the tracker, poses.jsonl, ``track`` CLI."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from engine import cli
from engine.cameras.camera import make_layout, save_cameras
from engine.capture.frames import parse_frame_range as parse_frames
from engine.capture.masks import load_masks
from engine.errors import HandHullError, PoseError
from engine.model.rig import load_rig
from engine.model.shapes import MOTION_FIST as FIST
from engine.model.shapes import MOTION_OPEN as OPEN
from engine.model.shapes import MOTION_POINTING as POINTING
from engine.synth.motion import motion, render_sequence, simulated_masks
from engine.synth.raster import simulate
from engine.tracking.filters import OneEuro, SavitzkyGolay, filter_poses, make_filter
from engine.tracking.quality import capped_distance
from engine.tracking.records import PosesWriter, load_poses
from engine.tracking.sequence import (
    PREDICTED_ITERS_FEW,
    PREDICTED_MANY_CAMERAS,
    RECOVERY_MIN_ITER,
    SequenceJob,
)
from engine.voxels.carve import carve
from tests.helpers import ROOT

SIZE = (320, 240)


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.fixture(scope="module")
def cams():
    return make_layout("sphere", 6, 500.0, *SIZE)


@pytest.fixture(scope="module")
def short(rig, cams):
    """The first 8 frames of the 120-frame motion and their masks (in memory)."""
    truth = motion(rig, 120)[:8]
    return truth, simulated_masks(rig, truth, cams)


#: A stretch of the 120-frame motion where the fingers close (frames 30-39, 0-based): every finger
#: DOF moves 1.5 deg a frame on average (the fastest 4 deg), the wrist 1 mm and 1 deg.
MOVING = slice(30, 40)


@pytest.fixture(scope="module")
def moving(rig, cams):
    """The truth of the frame before the stretch, the stretch's truth and its masks."""
    q = motion(rig, 120)
    return q[MOVING.start - 1], q[MOVING], simulated_masks(rig, q[MOVING], cams)


# -- the motion -------------------------------------------------------------------------------


def test_motion_phases_limits_and_smoothness(rig):
    q = motion(rig, 120)
    assert q.shape == (120, rig.n_dofs)
    assert np.all(q >= rig.dof_min) and np.all(q <= rig.dof_max)
    glob = rig.dof_link == 0
    assert np.allclose(q[0, ~glob], rig.pose_vector(OPEN)[~glob]) and np.allclose(q[0, glob], 0.0)
    assert np.allclose(q[66, ~glob], rig.pose_vector(FIST)[~glob])
    assert np.allclose(q[-1, ~glob], rig.pose_vector(POINTING)[~glob])
    assert np.abs(np.diff(q, axis=0)).max() < 4.3  # deg or mm per frame (module doc: 4.2)
    assert np.abs(q[:, glob]).max(axis=0)[:3].min() > 5.0  # the wrist does move
    assert np.allclose(motion(rig, 120, global_motion=False)[:, glob], 0.0)
    with pytest.raises(ValueError, match="n_frames"):
        motion(rig, 1)


def test_render_sequence_layout(rig, tmp_path):
    cams = make_layout("ring", 3, 500.0, 160, 120)
    poses = motion(rig, 4)
    assert render_sequence(rig, poses, cams, tmp_path, first_frame=7) == [7, 8, 9, 10]
    assert sorted(p.name for p in (tmp_path / cams[1].name).iterdir())[0] == "000007.png"
    got = load_masks(tmp_path, cams, frame=9)
    want = simulate(rig, poses[2], cams)
    assert all(np.array_equal(g, w) for g, w in zip(got, want))


# -- filters ----------------------------------------------------------------------------------


def test_savgol_keeps_polynomials_and_smooths_noise():
    t = np.arange(40, dtype=float)
    quad = np.column_stack([0.05 * t**2 - t + 3, 2.0 * t])
    assert np.allclose(filter_poses(quad, "savgol", window=7, order=2), quad, atol=1e-9)
    noisy = quad + np.random.default_rng(0).normal(0, 1.0, quad.shape)
    out = filter_poses(noisy, "savgol")
    assert np.std(out - quad) < 0.7 * np.std(noisy - quad)
    f = SavitzkyGolay(window=5, order=2)  # streaming: delayed by 2 frames, then the tail on flush
    got = [f.push(i, noisy[i]) for i in range(6)]
    assert [len(g) for g in got] == [0, 0, 0, 0, 3, 1]
    assert [fr for fr, _ in f.flush()] == [4, 5]
    short = filter_poses(noisy[:3], "savgol", window=7)  # shorter than a window: still every frame
    assert short.shape == (3, 2)


def test_one_euro_removes_jitter_and_follows_motion():
    rng = np.random.default_rng(1)
    still = 30.0 + rng.normal(0.0, 1.5, (90, 1))
    out = filter_poses(still, "one-euro")
    assert np.std(out[10:]) < 0.4 * np.std(still[10:])
    ramp = np.arange(90, dtype=float)[:, None] * 3.0  # 90 deg/s at 30 fps
    lag = np.abs(filter_poses(ramp, "one-euro") - ramp)[20:].max()
    assert lag < 6.0
    assert np.allclose(filter_poses(still, None), still)
    f = OneEuro()
    assert np.allclose(f.push(0, [5.0])[0][1], 5.0)  # no delay, no start-up bias


def test_filter_refusals():
    assert make_filter(None) is None and make_filter("none") is None
    for kind, params, msg in [
        ("median", {}, "unknown filter"),
        ("savgol", {"window": 4}, "odd"),
        ("savgol", {"order": 7}, "order"),
        ("one-euro", {"beta": -1}, "beta"),
        ("one-euro", {"window": 5}, "no parameter"),
        ("one-euro", {"rate": 0}, "rate"),
    ]:
        with pytest.raises(ValueError, match=msg):
            make_filter(kind, **params)


# -- quality ----------------------------------------------------------------------------------


def test_capped_distance_against_brute_force(rig, cams):
    q = rig.pose_vector({"index.mp.flex": 40})
    hull = carve(simulate(rig, q, cams), cams, level=6)
    rng = np.random.default_rng(2)
    pts = hull.centers()[rng.integers(0, hull.n_voxels, 60)] + rng.normal(0, 12.0, (60, 3))
    lo = hull.origin_mm + hull.ijk * hull.voxel_size_mm
    hi = lo + hull.voxel_size_mm
    naive = np.array([np.linalg.norm(np.maximum(0, np.maximum(lo - p, p - hi)), axis=1).min() for p in pts])
    got = capped_distance(hull, pts, cap_mm=10.0)
    assert np.allclose(got, np.minimum(naive, 10.0), atol=1e-9)
    assert (naive > 10).any() and (naive == 0).any() and ((naive > 0) & (naive < 10)).any()


# -- the tracker ------------------------------------------------------------------------------


def test_tracks_the_fingers_while_they_move(rig, cams, moving):
    from engine.model.kinematics import forward_nb
    from engine.model.rotations import angle_between_deg

    before, truth, masks = moving
    n = len(truth)
    job = SequenceJob(rig, cams, lambda f: masks[f - 1], range(1, n + 1), level=7, init=before)
    assert job.progress == 0.0
    progress, done = [], []
    while job.step():  # a step carves a frame or runs one solver iteration
        progress.append(job.progress)
        done.append(job.frames_done)
        assert 0 <= job.progress < 1
        assert len(job.records) == job.frames_done  # a frame's record comes as its fit ends
    res = job.result()
    assert progress == sorted(progress) and progress[-1] > (n - 1) / n  # rises to the end, never falls
    assert sorted(set(done)) == list(range(n)) and done == sorted(done)  # one frame at a time
    assert len(done) > n * 2  # more than a step per frame: a UI can step and cancel within one
    assert job.progress == 1.0 and not res.cancelled
    assert res.frames.tolist() == list(range(1, n + 1)) and res.poses.shape == (n, rig.n_dofs)
    assert not res.lost.any() and (res.outside < 0.025).all() and (res.residual < 0.3).all()
    assert [r.init for r in res.records] == ["init", "previous"] + ["predicted"] * (n - 2)
    q = res.records[3].quality()
    assert set(q) >= {"outside_fraction", "residual_mm", "lost", "recovered", "iterations", "time_ms"}

    finger = rig.dof_link != 0

    def errors(poses):  # per frame: finger mean (deg), wrist position (mm), wrist rotation (deg)
        out = []
        for p, t in zip(poses, truth):
            fp, ft = forward_nb(rig, p)[0], forward_nb(rig, t)[0]
            out.append(
                (
                    np.abs(p - t)[finger].mean(),
                    np.linalg.norm(fp[:3, 3] - ft[:3, 3]),
                    angle_between_deg(fp[:3, :3], ft[:3, :3]),
                )
            )
        return np.array(out)

    err, still = errors(res.poses), errors([before] * n)  # the fit, and a tracker that never moves
    # the do-nothing tracker drifts to 14.8 deg, 9.7 mm and 9.7 deg by the last frame
    assert still[-1, 0] > 10.0 and still[-1, 1] > 5.0 and still[-1, 2] > 5.0
    # measured on the stretches from frames 20, 25, 30, 35 and 40 (10 frames each): finger mean at
    # most 1.8 deg a frame (0.6-0.8 on average), wrist 0.38 mm, rotation 1.8 deg
    assert err[:, 0].max() < 2.0 and err[:, 1].max() < 1.0 and err[:, 2].max() < 3.5, err
    # against the do-nothing tracker (measured on the stretches from 25 and 30: at most 0.11 of its
    # mean finger error, 0.06 of its last frame's, 0.04 of its wrist offset and 0.17 of its turn
    # at the last frame)
    assert err[:, 0].mean() < 0.2 * still[:, 0].mean() and err[-1, 0] < 0.15 * still[-1, 0]
    assert err[-1, 1] < 0.2 * still[-1, 1] and err[-1, 2] < 0.5 * still[-1, 2]


def test_prediction_starts_and_its_recovery(rig, cams, short):
    truth, masks = short
    job = SequenceJob(rig, cams, lambda f: masks[f - 1], range(1, 5), level=6, predict="none")
    while job.step():
        pass
    assert [r.init for r in job.result().records] == ["init"] + ["previous"] * 3
    job = SequenceJob(rig, cams, lambda f: masks[f - 1], range(1, 5), level=6)
    while job.step():
        if job.frames_done == 3 and job._current is not None:
            cur = job._current  # frame 4, started from the prediction of frames 2 and 3
            r2, r3 = (r.raw_pose for r in job.records[1:3])
            assert cur.name == "predicted"
            assert np.array_equal(cur.start, np.clip(2 * r3 - r2, rig.dof_min, rig.dof_max))
            # a prediction that looks lost is fitted again from the previous pose first
            assert job._recovery_starts(cur.start)[0] == ("previous", r3)
            # the short schedule of fewer than PREDICTED_MANY_CAMERAS cameras (these are 6)
            assert len(cams) < PREDICTED_MANY_CAMERAS
            schedule = [(st.factor, st.iters) for st in cur.job.stages]
            assert schedule == sorted(PREDICTED_ITERS_FEW.items(), reverse=True)
    res = job.result()
    assert [r.init for r in res.records] == ["init", "previous", "predicted", "predicted"]
    assert not res.lost.any()
    # a fit that started from the previous pose is not fitted from it again
    assert all(name != "previous" for name, _ in job._recovery_starts(job._previous))


def test_lost_frame_is_flagged_and_recovered(rig, cams, short):
    _, masks = short
    kw = dict(level=7, init=rig.pose_vector(FIST), lost_outside=0.02)
    job = SequenceJob(rig, cams, lambda f: masks[0], [1, 2], recovery="none", **kw)
    while job.step():
        pass
    first = job.result().records[0]
    assert first.lost and not first.recovered and first.outside_fraction > 0.03
    job = SequenceJob(rig, cams, lambda f: masks[0], [1, 2], recovery="last_good", **kw)
    while job.step():
        pass
    first = job.result().records[0]
    assert first.recovered and not first.lost and first.init == "rest" and first.outside_fraction < 0.01


def test_cancel_filter_and_refusals(rig, cams, short, tmp_path):
    truth, masks = short
    got = []
    job = SequenceJob(rig, cams, lambda f: masks[f - 1], range(1, 9), level=6, on_record=got.append)
    while job.frames_done < 2:
        assert job.step()
    assert job.step() and job.frames_done == 2  # frame 3 started, not finished
    job.cancel()
    assert not job.step() and job.finished
    res = job.result()
    assert res.cancelled and res.frames.tolist() == [1, 2] and [r.frame for r in got] == [1, 2]
    assert job.progress == 1.0
    got = []
    job = SequenceJob(
        rig,
        cams,
        lambda f: masks[f - 1],
        range(1, 7),
        level=6,
        filter="savgol",
        filter_params={"window": 5},
        on_record=got.append,
    )
    while job.step():
        pass
    res = job.result()
    assert [r.frame for r in got] == list(range(1, 7))
    assert not np.allclose(res.poses, res.raw_poses)
    assert np.allclose(
        res.poses, np.clip(filter_poses(res.raw_poses, "savgol", window=5), rig.dof_min, rig.dof_max)
    )
    bad = [
        ({"frames": []}, "empty"),
        ({"recovery": "pray"}, "recovery"),
        ({"predict": "kalman"}, "predict"),
        ({"lost_outside": 0}, "lost_outside"),
        ({"filter": "median"}, "unknown filter"),
        ({"masks": tmp_path / "nope"}, "not found"),
        ({"init": np.zeros(3)}, "shape"),
    ]
    for change, msg in bad:
        kw = {"masks": lambda f: masks[0], "frames": [1], **change}
        with pytest.raises(HandHullError, match=msg):
            SequenceJob(rig, cams, kw.pop("masks"), kw.pop("frames"), **kw)
    empty = [np.zeros((SIZE[1], SIZE[0]), np.uint8)] * len(cams)
    job = SequenceJob(rig, cams, lambda f: empty, [1], level=6)
    with pytest.raises(HandHullError, match="frame 1: the voxel model is empty"):
        job.step()


# -- poses.jsonl and the command line ---------------------------------------------------------


def test_poses_jsonl_round_trip_and_refusals(rig, cams, short, tmp_path):
    _, masks = short
    path = tmp_path / "p.jsonl"

    def flushed():  # lines in the hidden temporary beside the target, renamed into place at the end
        tmp = list(tmp_path.glob(".p.jsonl.*"))
        return len(tmp[0].read_text().splitlines()) if tmp else 0

    with PosesWriter(path, rig) as w:
        job = SequenceJob(rig, cams, lambda f: masks[f - 10], [10, 11, 12], level=6, on_record=w.write)
        while job.step():
            assert flushed() == job.frames_done and not path.exists()  # flushed line by line
    frames, poses, quality = load_poses(path, rig)
    assert frames.tolist() == [10, 11, 12]
    assert np.allclose(poses, job.result().poses, atol=1e-6)
    assert quality[0]["lost"] is False and quality[1]["outside_fraction"] >= 0
    path.write_text(path.read_text() + '{"frame": 13, "dofs": {"index.pip.flex": 500}}\n')
    with pytest.raises(PoseError, match=r"p.jsonl:4.*outside its range"):
        load_poses(path, rig)
    path.write_text('{"dofs": {}}\n')
    with pytest.raises(PoseError, match='integer "frame"'):
        load_poses(path, rig)
    assert parse_frames("3-5") == [3, 4, 5] and parse_frames("7") == [7]
    for text in ("5-3", "a-b", "-2"):
        with pytest.raises(HandHullError):
            parse_frames(text)


@pytest.fixture(scope="module")
def sequence_dir(rig, tmp_path_factory):
    d = tmp_path_factory.mktemp("seq")
    cams = make_layout("sphere", 5, 500.0, 240, 180)
    save_cameras(d / "cameras.json", cams)
    render_sequence(rig, motion(rig, 60)[:30], cams, d / "masks")
    return d


def test_track_command_writes_every_frame(sequence_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)  # the bar shows on a terminal only
    out = tmp_path / "poses.jsonl"
    code = cli.main(
        [
            "track",
            "--cameras",
            str(sequence_dir / "cameras.json"),
            "--masks",
            str(sequence_dir / "masks"),
            "--frames",
            "2-6",
            "--level",
            "6",
            "--out",
            str(out),
            "--filter",
            "one-euro",
            "--beta",
            "0.1",
            "--option",
            "max_iter=150",
        ]
    )
    assert code == 0
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert [x["frame"] for x in lines] == [2, 3, 4, 5, 6]
    assert all("outside_fraction" in x["quality"] and x["rig"] == "hand31" for x in lines)
    cap = capsys.readouterr()
    assert "tracked 5 frames" in cap.out and "frame/s" in cap.err  # the tqdm bar, on stderr


@pytest.mark.parametrize(
    "args,msg",
    [
        (["--frames", "9-3"], "empty"),
        (["--frames", "40-41"], "masks missing"),
        (["--frames", "1-2", "--window", "5"], "does not apply"),
        (["--frames", "1-2", "--solver", "magic"], "unknown solver"),
        (["--frames", "1-2", "--option", "max_iter"], "NAME=VALUE"),
    ],
)
def test_track_command_refusals(sequence_dir, tmp_path, capsys, args, msg):
    code = cli.main(
        [
            "track",
            "--cameras",
            str(sequence_dir / "cameras.json"),
            "--masks",
            str(sequence_dir / "masks"),
            "--out",
            str(tmp_path / "p.jsonl"),
            "--no-progress",
            *args,
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


def _deliverable_sigint():
    """In the child before exec: Ctrl-C as a terminal delivers it. A blocked signal mask is
    inherited through exec, and a test before this one (Blender's render threads) can leave SIGINT
    blocked in the test process; the tracker then never sees the interrupt."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="module")
def long_sequence_dir(rig, tmp_path_factory):
    """120 frames: long enough that the tracker (about 20 ms a frame here) is still running when
    the interrupt arrives, even on a loaded machine."""
    d = tmp_path_factory.mktemp("longseq")
    cams = make_layout("sphere", 5, 500.0, 240, 180)
    save_cameras(d / "cameras.json", cams)
    render_sequence(rig, motion(rig, 120), cams, d / "masks")
    return d


def test_ctrl_c_leaves_a_valid_file(long_sequence_dir, tmp_path):
    sequence_dir = long_sequence_dir
    out = tmp_path / "poses.jsonl"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "engine",
            "track",
            "--cameras",
            str(sequence_dir / "cameras.json"),
            "--masks",
            str(sequence_dir / "masks"),
            "--frames",
            "1-120",
            "--level",
            "7",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_deliverable_sigint,
    )

    def frames_flushed():  # the frames go to a hidden temporary beside the target until the end
        tmp = list(out.parent.glob(f".{out.name}.*"))
        return len(tmp[0].read_text().splitlines()) if tmp else 0

    deadline = time.time() + 120
    while time.time() < deadline and frames_flushed() < 3:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = out.read_text().splitlines()
    stop = json.loads(lines[-1])
    n = stop["frames"]
    assert stop["stopped"] == "interrupted" and len(lines) == n + 1
    assert 3 <= n < 120 and err.strip().splitlines()[-1] == f"interrupted: {n} frames written to {out}"
    assert not list(out.parent.glob(f".{out.name}.*"))  # the temporary became the file
    frames, poses, _ = load_poses(out, load_rig())
    assert frames.tolist() == list(range(1, n + 1))


def test_a_frame_lost_in_orientation_is_recovered_by_the_search(rig, cams, short):
    # the start is turned 180 deg: neither it nor the rest fingers at its global pose fit; the
    # LM's global search from the rest pose does
    truth, masks = short
    start = truth[0].copy()
    k = rig.dof_index("global.rz")
    start[k] = start[k] + 180.0 if start[k] < 0 else start[k] - 180.0
    job = SequenceJob(rig, cams, lambda f: masks[0], [1], level=7, init=start, recovery="rest")
    while job.step():
        pass
    rec = job.result().records[0]
    assert rec.recovered and not rec.lost and rec.init == "search"
    err = np.abs(rec.pose - truth[0])[rig.dof_link != 0]
    assert np.median(err) < 3.0


def test_the_search_gets_its_iterations_under_a_low_cap(rig, cams, short):
    # the same turned start with a 10-iteration cap: the tracking fit and the rest-fingers re-fit
    # stop at 10, the global search still gets RECOVERY_MIN_ITER (it converges in about 40 here;
    # cut at 10 it ends about 1 deg off, against 0.1 deg)
    truth, masks = short
    start = truth[0].copy()
    k = rig.dof_index("global.rz")
    start[k] = start[k] + 180.0 if start[k] < 0 else start[k] - 180.0
    job = SequenceJob(
        rig,
        cams,
        lambda f: masks[0],
        [1],
        level=7,
        init=start,
        recovery="rest",
        solver_options={"max_iter": 10},
    )
    while job.step():
        pass
    rec = job.result().records[0]
    assert rec.recovered and not rec.lost and rec.init == "search"
    assert 10 < rec.iterations < RECOVERY_MIN_ITER and rec.fit.iterations == rec.iterations
    assert np.median(np.abs(rec.pose - truth[0])[rig.dof_link != 0]) < 0.5
