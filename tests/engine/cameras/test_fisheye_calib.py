"""Fisheye calibration (engine/cameras/calib/fisheye.py, ``calib run --fisheye``) on a simulated rig.

Four fisheye cameras (640 x 480, f = 300 px: 76 deg off the axis at the image corners, each its
own k1..k4) on a sphere at 450 mm. Each sees 14 close board views spread up to 50 deg off its
axis (the lens's periphery), and every pair shares 3 views in the middle. The detections are the
board's corners projected through the true lens with 0.15 px noise; the command-line test renders
images (each pixel's ray traced to the board) and detects the board in them.

Tolerances, from the errors measured on this rig (seed 2): focal 0.005-0.065 %, principal point
0.13-0.48 px, radial error ``f |theta_d' - theta_d|`` up to 60 deg 0.12-0.42 px, camera centres
0.31-0.87 mm and rotations 0.09-0.11 deg relative to cam01 (the world here), about what the
principal point's uncertainty allows (0.5 px at f = 300 px is 0.1 deg).
"""

import math

import cv2
import numpy as np
import pytest

from engine.bench.calib_rig import facing
from engine.cameras import calib
from engine.cameras.calib import CalibrationError, Detection
from engine.cameras.calib.fisheye import calibrate_fisheye
from engine.cameras.camera import load_cameras, make_camera, make_layout
from engine.cameras.fisheye import fisheye_rays, theta_d
from engine.cli import main

BOARD = calib.make_board((7, 5), 30.0)
SIZE = (640, 480)
KB = [
    (0.02, -0.01, 0.004, -0.001),
    (-0.01, 0.02, -0.006, 0.001),
    (0.05, -0.03, 0.01, -0.002),
    (0.0, 0.0, 0.0, 0.0),
]


def fisheye_rig(n=4, seed=2):
    rng = np.random.default_rng(seed)
    base = make_layout("sphere", n, 450, *SIZE, focal_px=300, target=(0, 0, 0))
    cams = [
        make_camera(c.name, *SIZE, c.K, c.R, c.t, lens="fisheye", fisheye_dist=k) for c, k in zip(base, KB)
    ]
    poses = []
    for c in cams:
        for _ in range(14):
            th, ph = math.radians(rng.uniform(0, 50)), rng.uniform(0, 2 * math.pi)
            d = math.cos(th) * c.R[2] + math.sin(th) * (math.cos(ph) * c.R[0] + math.sin(ph) * c.R[1])
            poses.append(
                (
                    facing(-d + rng.normal(0, 0.4, 3), rng.uniform(0, 6.3)),
                    c.center + d * rng.uniform(180, 280),
                )
            )
    for i in range(n):
        for j in range(i + 1, n):
            for _ in range(3):
                nrm = -cams[i].R[2] - cams[j].R[2] + rng.normal(0, 0.1, 3)
                poses.append((facing(nrm, rng.uniform(0, 6.3)), rng.normal(0, 20, 3)))
    return cams, poses, rng


def projected_detections(cams, poses, rng, noise=0.15):
    obj = BOARD.object_points()
    dets = {c.name: {} for c in cams}
    for k, (R, t) in enumerate(poses):
        X = obj @ R.T + t
        for c in cams:
            if R[:, 2] @ (c.center - t) <= 0:
                continue  # the board's back
            uv = c.project(X) + rng.normal(0, noise, (len(obj), 2))
            ok = np.isfinite(uv).all(1) & (uv[:, 0] > 2) & (uv[:, 0] < SIZE[0] - 3)
            ok &= (uv[:, 1] > 2) & (uv[:, 1] < SIZE[1] - 3)
            if ok.sum() >= 6:
                dets[c.name][f"{k:06d}"] = Detection(np.flatnonzero(ok), uv[ok])
    return dets


def errors(true, est):
    """Per camera: focal %, principal point px, radial px up to 60 deg, centre mm, rotation deg,
    the extrinsics relative to the first camera (the world of the estimate)."""
    ref = true[0]
    out = []
    for c, e in zip(true, est):
        assert e.lens == "fisheye" and e.name == c.name
        th = np.linspace(0, math.radians(60), 61)
        Rrel = c.R @ ref.R.T
        crel = ref.R @ c.center + ref.t
        cosang = (np.trace(e.R.T @ Rrel) - 1) / 2
        out.append(
            (
                100 * max(abs(e.K[0, 0] / c.K[0, 0] - 1), abs(e.K[1, 1] / c.K[1, 1] - 1)),
                float(np.abs(e.K[:2, 2] - c.K[:2, 2]).max()),
                float(c.K[0, 0] * np.abs(theta_d(th, e.fisheye_dist) - theta_d(th, c.fisheye_dist)).max()),
                float(np.linalg.norm(e.center - crel)),
                math.degrees(math.acos(min(1.0, cosang))),
            )
        )
    return np.array(out)


@pytest.fixture(scope="module")
def rig_and_result():
    cams, poses, rng = fisheye_rig()
    dets = projected_detections(cams, poses, rng)
    res = calibrate_fisheye(dets, {c.name: SIZE for c in cams}, BOARD, world="camera:cam01")
    return cams, dets, res


def test_fisheye_round_trip_recovers_the_rig(rig_and_result):
    cams, _, res = rig_and_result
    err = errors(cams, res.cameras)
    assert err[:, 0].max() < 0.12  # focal, %
    assert err[:, 2].max() < 0.6  # radial, px
    assert err[:, 1].max() < 0.7  # principal point, px
    assert err[:, 3].max() < 1.5  # centres, mm
    assert err[:, 4].max() < 0.2  # rotations, deg
    assert 0.15 < res.rms_px < 0.3  # the 0.15 px noise: sqrt(2) x 0.15 = 0.21 px
    assert [r.views for r in res.reports] == [len(v) for v in rig_and_result[1].values()]


def test_joint_refinement_of_the_intrinsics_beats_each_camera_alone(rig_and_result):
    cams, dets, res = rig_and_result
    alone = calibrate_fisheye(
        dets, {c.name: SIZE for c in cams}, BOARD, world="camera:cam01", refine_intrinsics=False
    )
    joint, single = errors(cams, res.cameras), errors(cams, alone.cameras)
    assert joint[:, 3].mean() < single[:, 3].mean()  # camera centres
    assert joint[:, 4].mean() < single[:, 4].mean()  # rotations
    assert res.rms_px <= alone.rms_px


def test_bad_fisheye_input_refused(rig_and_result):
    cams, dets, _ = rig_and_result
    sizes = {c.name: SIZE for c in cams}
    few = {c: dict(list(v.items())[:2]) for c, v in dets.items()}
    with pytest.raises(CalibrationError, match="only 2 usable views"):
        calibrate_fisheye(few, sizes, BOARD)
    with pytest.raises(CalibrationError, match="world camera 'nobody' is not one of cam01, cam02"):
        calibrate_fisheye(dets, sizes, BOARD, world="camera:nobody")
    with pytest.raises(CalibrationError, match="world must be 'board' or 'camera:<name>'"):
        calibrate_fisheye(dets, sizes, BOARD, world="table")
    with pytest.raises(CalibrationError, match="min_views must be an integer >= 1"):
        calibrate_fisheye(dets, sizes, BOARD, min_views=0)
    bad = {c: dict(v) for c, v in dets.items()}
    k = next(iter(bad["cam01"]))
    bad["cam01"][k] = Detection(bad["cam01"][k].ids, bad["cam01"][k].corners * np.nan)
    with pytest.raises(CalibrationError, match="finite"):
        calibrate_fisheye(bad, sizes, BOARD)
    # cam02 without the views cam01 sees: nothing ties it to the world
    alone = {
        "cam01": dets["cam01"],
        "cam02": {v: d for v, d in dets["cam02"].items() if v not in dets["cam01"]},
    }
    with pytest.raises(CalibrationError, match="never sees the board in a view shared"):
        calibrate_fisheye(alone, sizes, BOARD, world="camera:cam01")


def render(cam, R, t, tex, px_per_mm, margin, rays, rng):
    """The board seen by a fisheye camera: each pixel's ray traced to the board plane."""
    Rc, tc = cam.R @ R, cam.R @ t + cam.t
    s = (Rc[:, 2] @ tc) / (rays @ Rc[:, 2])
    Xb = (rays * s[..., None] - tc) @ Rc
    w, h = BOARD.size_mm
    ok = (s > 0) & np.isfinite(s)
    tu = np.where(ok, (Xb[..., 0] + w / 2 + margin) * px_per_mm - 0.5, -1e4).astype(np.float32)
    tv = np.where(ok, (h / 2 - Xb[..., 1] + margin) * px_per_mm - 0.5, -1e4).astype(np.float32)
    img = cv2.remap(tex, tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    return np.clip(img + rng.normal(0, 1.0, img.shape), 0, 255).astype(np.uint8)


def test_cli_calib_run_fisheye_from_images(tmp_path, capsys):
    cams, poses, rng = fisheye_rig(n=3, seed=4)
    tex = cv2.GaussianBlur(calib.board_image(BOARD, 8.0, 10.0), (0, 0), 3.0)
    calib.write_board(tmp_path / "board.png", BOARD)
    u, v = np.meshgrid(np.arange(SIZE[0], dtype=float), np.arange(SIZE[1], dtype=float))
    for c in cams:
        rays = fisheye_rays(u, v, c.K, c.fisheye_dist, math.radians(89))
        folder = tmp_path / "views" / c.name
        folder.mkdir(parents=True)
        for k, (R, t) in enumerate(poses):
            if R[:, 2] @ (c.center - t) > 0:
                cv2.imwrite(str(folder / f"{k:06d}.png"), render(c, R, t, tex, 8.0, 10.0, rays, rng))
    out = tmp_path / "cameras.json"
    args = [
        "calib",
        "run",
        "--fisheye",
        "--images",
        str(tmp_path / "views"),
        "--board",
        str(tmp_path / "board.json"),
    ]
    assert main([*args, "--out", str(out), "--world", "camera:cam01"]) == 0
    text = capsys.readouterr().out
    est = load_cameras(out)
    err = errors(cams, est)
    assert "joint RMS" in text and "3 cameras" in text
    # measured: focal <= 0.05 %, principal point <= 0.67 px, radial <= 0.09 px, centres <= 1.6 mm,
    # rotations <= 0.15 deg (3 cameras, 21 views each, joint RMS 0.09 px)
    assert err[:, 0].max() < 0.2 and err[:, 1].max() < 1.2 and err[:, 2].max() < 0.3
    assert err[:, 3].max() < 3.0 and err[:, 4].max() < 0.3
    assert main([*args, "--out", str(tmp_path / "x.json"), "--k3"]) == 2
    assert "drop --k3" in capsys.readouterr().err
