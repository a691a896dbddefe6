"""Frame offsets from the board seen moving (engine/cameras/offsets.py), on simulated sequences.

A board is waved about in front of three cameras (a smooth random path: sums of sines, so it
speeds up and slows down); each camera records the same 90 moments shifted by its true offset,
and its detections are the board's corners projected through its lens with 0.2 px noise (no
rendering: the estimate starts from detections). Offsets are checked exactly.
"""

import json
import math

import numpy as np
import pytest

from engine.cameras import calib
from engine.cameras.calib import CalibrationError, Detection
from engine.cameras.camera import load_cameras, look_at, make_camera
from engine.cameras.offsets import (
    apply_offsets,
    board_poses,
    estimate_offsets,
    load_offsets,
    normalised,
    save_offsets,
    shift_cost,
)
from engine.cli import main

BOARD = calib.make_board((7, 5), 30.0)
SIZE = (640, 480)


def rot(a):
    a = np.asarray(a, float)
    th = np.linalg.norm(a)
    if th < 1e-12:
        return np.eye(3)
    k = a / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * Kx + (1 - math.cos(th)) * Kx @ Kx


def board_path(n, rng, still=False):
    """(R, t) board -> world for ``n`` moments: a smooth wave (or the board held still)."""
    tt = np.arange(n) / 30.0
    out = []
    f = rng.uniform(0.3, 1.2, (6, 3))
    ph = rng.uniform(0, 6.3, (6, 3))
    for s in tt:
        if still:
            s = 0.0
        pos = (np.sin(2 * np.pi * f[:3, 0] * s + ph[:3, 0]) * [60, 40, 40]) + [0, 0, 0]
        ang = np.sin(2 * np.pi * f[3:, 0] * s + ph[3:, 0]) * 0.35
        out.append((rot(ang), pos))
    return out


def rig(fisheye=False):
    """Three cameras 600 mm in front of the board (its face +z), 35 deg apart."""
    K = [[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]]
    cams = []
    for k, a in enumerate(np.radians([-35.0, 0.0, 35.0])):
        R, t = look_at((600 * math.sin(a), 0.0, 600 * math.cos(a)), (0, 0, 0), up=(0, 1, 0))
        name = f"cam{k + 1:02d}"
        if fisheye:
            cams.append(
                make_camera(name, *SIZE, K, R, t, lens="fisheye", fisheye_dist=(0.02, -0.01, 0.003, 0))
            )
        else:
            cams.append(make_camera(name, *SIZE, K, R, t, (-0.1 * k, 0.02, 0, 0, 0)))
    return cams


def sequence(cams, truth, n=90, still=False, seed=0, hide=None):
    """Detections {camera: {frame: Detection}}: camera c's frame j shows moment j - truth[c]."""
    rng = np.random.default_rng(seed)
    path = board_path(n + 20, rng, still)
    obj = BOARD.object_points()
    dets = {}
    for c in cams:
        views = {}
        for j in range(n):
            m = j - truth[c.name] + 10  # moments 0..n+20, every camera well inside
            R, t = path[m]
            Xw = obj @ R.T + t
            uv = c.project(Xw) + rng.normal(0, 0.2, (len(obj), 2))
            facing = (R[:, 2] @ (c.center - t)) > 0
            ok = np.isfinite(uv).all(1) & (uv[:, 0] > 0) & (uv[:, 0] < SIZE[0] - 1) & (uv[:, 1] > 0)
            ok &= uv[:, 1] < SIZE[1] - 1
            if hide is not None and hide(c.name, j):
                ok[:] = False
            if facing and ok.sum() >= 6:
                ids = np.flatnonzero(ok)
                views[f"{j:06d}"] = Detection(ids, uv[ok])
        dets[c.name] = views
    return dets


TRUTH = {"cam01": 0, "cam02": 3, "cam03": -2}


@pytest.mark.parametrize("fisheye", [False, True])
def test_offsets_recovered_on_a_shifted_sequence(fisheye):
    cams = rig(fisheye)
    dets = sequence(cams, TRUTH)
    poses = board_poses(dets, {c.name: SIZE for c in cams}, BOARD, lens="fisheye" if fisheye else "pinhole")
    assert set(poses) == set(TRUTH) and all(len(p) > 60 for p in poses.values())
    offsets, costs = estimate_offsets(poses, BOARD, reference="cam01", max_shift=10)
    assert offsets == TRUTH
    for c in ("cam02", "cam03"):
        best, runner, n, partner = costs[c]
        assert best < 2.0 and runner > 4 * best and n >= 60 and partner == "cam01"  # mm: clearly apart
    # any reference gives the same matching of frames
    other, _ = estimate_offsets(poses, BOARD, reference="cam02", max_shift=10)
    assert {c: v - other["cam01"] for c, v in other.items()} == TRUTH


def test_cost_is_least_at_the_true_shift():
    cams = rig()
    poses = board_poses(sequence(cams, TRUTH), {c.name: SIZE for c in cams}, BOARD)
    corners = np.array([[-105, -75, 0], [105, -75, 0], [105, 75, 0], [-105, 75, 0]], float)
    costs = {s: shift_cost(poses["cam01"], poses["cam02"], s, corners)[0] for s in range(-5, 9)}
    assert min(costs, key=costs.get) == 3
    assert all(costs[s] > costs[3] for s in costs if s != 3)


def test_refused_when_the_board_never_moves():
    cams = rig()
    poses = board_poses(sequence(cams, TRUTH, still=True), {c.name: SIZE for c in cams}, BOARD)
    with pytest.raises(CalibrationError, match="never see the board moving"):
        estimate_offsets(poses, BOARD, reference="cam01", max_shift=10)


def test_a_camera_never_with_the_reference_is_placed_through_another():
    cams = rig()
    # cam02 sees the board only in its first 40 frames, the reference only in its last 40
    hide = lambda name, j: (name == "cam02" and j >= 40) or (name == "cam01" and j < 50)  # noqa: E731
    poses = board_poses(sequence(cams, TRUTH, hide=hide), {c.name: SIZE for c in cams}, BOARD)
    offsets, costs = estimate_offsets(poses, BOARD, reference="cam01", max_shift=5)
    assert offsets == TRUTH and costs["cam02"][3] == "cam03"


def test_refused_when_a_camera_never_sees_the_board_with_another():
    cams = rig()
    # cam02 sees the board only in its first 40 frames, the others only in their last 40
    hide = lambda name, j: (name == "cam02") == (j >= 40) or (name != "cam02" and j < 50)  # noqa: E731
    poses = board_poses(sequence(cams, TRUTH, hide=hide), {c.name: SIZE for c in cams}, BOARD)
    with pytest.raises(CalibrationError, match="'cam02' never sees the board at the same time as any of"):
        estimate_offsets(poses, BOARD, reference="cam01", max_shift=5)


def test_bad_arguments_refused():
    with pytest.raises(CalibrationError, match="at least two cameras"):
        estimate_offsets({"a": {}}, BOARD)
    with pytest.raises(CalibrationError, match="reference camera"):
        estimate_offsets({"a": {}, "b": {}}, BOARD, reference="c")
    with pytest.raises(CalibrationError, match="max_shift"):
        estimate_offsets({"a": {}, "b": {}}, BOARD, max_shift=0)
    with pytest.raises(CalibrationError, match="not a frame number"):
        board_poses({"a": {"left": Detection(np.arange(8), np.zeros((8, 2)))}}, {"a": SIZE}, BOARD)


def test_offsets_file_and_apply(tmp_path):
    save_offsets(tmp_path / "o.json", TRUTH, "cam01")
    data = json.loads((tmp_path / "o.json").read_text())
    assert data == {"units": "frames", "reference": "cam01", "offsets": {"cam01": 2, "cam02": 5, "cam03": 0}}
    assert load_offsets(tmp_path / "o.json") == normalised(TRUTH)
    (tmp_path / "bad.json").write_text(json.dumps({"offsets": {"cam01": 1.5}}))
    with pytest.raises(CalibrationError, match="integer"):
        load_offsets(tmp_path / "bad.json")
    d = Detection(np.arange(6), np.zeros((6, 2)))
    out = apply_offsets({"a": {"000002": d, "000004": d, "000001": d, "000005": d}}, {"a": 2}, every=2)
    assert sorted(out["a"]) == ["000000", "000002"]


def test_cli_calib_offsets(tmp_path, capsys):
    """``calib offsets`` on videos whose cameras started 3 and -2 frames apart."""
    import cv2

    from engine.cameras.calib import board_image

    cams = rig()
    rng = np.random.default_rng(5)
    path = board_path(60, rng)
    tex = cv2.GaussianBlur(board_image(BOARD, 4.0, 10.0), (0, 0), 1.0)
    w_mm, h_mm = BOARD.size_mm
    # board texture pixel (x, y) <-> board frame (x / 4 - 10 - w/2, h/2 - (y / 4 - 10))
    A = np.array([[0.25, 0, -10 - w_mm / 2], [0, -0.25, h_mm / 2 + 10], [0, 0, 1]])
    (tmp_path / "board").mkdir()
    calib.write_board(tmp_path / "board" / "board.png", BOARD)
    for c in cams:
        folder = tmp_path / "views" / c.name
        folder.mkdir(parents=True)
        vw = cv2.VideoWriter(str(folder / "take.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 30, SIZE)
        for j in range(40):
            R, t = path[j - TRUTH[c.name] + 10]
            Rc, tc = c.R @ R, c.R @ t + c.t
            H = c.K @ np.column_stack([Rc[:, 0], Rc[:, 1], tc]) @ A  # texture -> pinhole image
            img = cv2.warpPerspective(tex, H, SIZE, flags=cv2.INTER_LINEAR, borderValue=128)
            vw.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
        vw.release()
    out = tmp_path / "offsets.json"
    rc = main(
        [
            "calib",
            "offsets",
            "--images",
            str(tmp_path / "views"),
            "--board",
            str(tmp_path / "board" / "board.json"),
            "--reference",
            "cam01",
            "--max-shift",
            "6",
            "--out",
            str(out),
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0, text
    assert load_offsets(out) == normalised(TRUTH)
    assert "cam02" in text and "+3" in text and "-2" in text
    # calib run --estimate-offsets: the offsets saved beside cameras.json and used for the solve
    cams_out = tmp_path / "cal" / "cameras.json"
    cams_out.parent.mkdir()
    base = [
        "calib",
        "run",
        "--images",
        str(tmp_path / "views"),
        "--board",
        str(tmp_path / "board" / "board.json"),
    ]
    rep = [tmp_path / "synced.json", tmp_path / "unsynced.json"]
    assert main([*base, "--estimate-offsets", "--out", str(cams_out), "--report", str(rep[0])]) == 0
    capsys.readouterr()
    assert load_offsets(cams_out.parent / "offsets.json") == normalised(TRUTH)
    assert len(load_cameras(cams_out)) == 3
    assert main([*base, "--out", str(tmp_path / "c2.json"), "--report", str(rep[1])]) == 0
    capsys.readouterr()
    synced, unsynced = (json.loads(p.read_text())["rms_px"] for p in rep)
    assert synced < 0.5 and unsynced > 4 * synced  # frames matched: one rigid rig fits every view
    assert main([*base, "--estimate-offsets", "--offset", "cam02=1", "--out", str(tmp_path / "x.json")]) == 2
    assert "drop --offset" in capsys.readouterr().err


def test_given_offsets_merge_file_and_options(tmp_path):
    from argparse import Namespace

    from engine.cli.calib import given_offsets

    save_offsets(tmp_path / "o.json", TRUTH, "cam01")
    args = Namespace(offsets=str(tmp_path / "o.json"), offset=[("cam03", 7)])
    assert given_offsets(args) == {"cam01": 2, "cam02": 5, "cam03": 7}
    assert given_offsets(Namespace(offsets=None, offset=[])) == {}
