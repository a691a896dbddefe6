"""ChArUco calibration (engine/cameras/calib) on synthetic board views with exact ground truth.

The views are ray-cast: every pixel (3 x 3 samples) of a virtual camera, lens distortion
included, is traced to the board plane and the board texture sampled there (cv2.remap), so each
image is the board as that camera sees it, with Gaussian sensor noise. Three cameras: without
distortion, with strong barrel distortion, with tangential distortion. The accuracy bounds come
from the errors measured over 8 seeds of this rig, from images and from MJPG video (below).
"""

import json
import math

import cv2
import numpy as np
import pytest

from engine.bench import calib_rig
from engine.bench.calib_rig import facing
from engine.cameras import calib
from engine.cameras.calib import CalibrationError, Detection
from engine.cameras.camera import load_cameras, make_camera, make_layout
from engine.cli import main

#: The printed board's texture: px per mm and margin, the benchmark's (its renderer samples it so).
PX_PER_MM, MARGIN_MM = calib_rig.PX_PER_MM, calib_rig.MARGIN_MM
SIZE = (320, 240)


#: Lens distortion [k1, k2, p1, p2, k3] of the three synthetic cameras: none; strong barrel (a
#: wide-angle lens: -12 % at the image corners, normalised radius 0.68 at f = 293 px); tangential
#: (a decentred lens: 1.2 px at the corners) over mild barrel.
DISTORTIONS = (
    (0.0, 0.0, 0.0, 0.0, 0.0),
    (-0.3, 0.1, 0.0, 0.0, 0.0),
    (-0.05, 0.0, 2e-3, -2e-3, 0.0),
)


def camera_rays(cam, ss=3):
    """(h, w * ss * ss, 3) viewing rays (z = 1) of ``ss`` x ``ss`` samples per pixel, distortion undone."""
    return calib_rig.camera_rays(cam, ss)


def render_board(board, tex, cam, R, t, rng, noise=1.0, rays=None):
    """(h, w) uint8 image of the board (board frame -> world: X = R @ Xb + t mm) seen by ``cam``
    (the benchmark's renderer, :func:`engine.bench.calib_rig.render_board`), without blur, with
    Gaussian noise of ``noise`` grey levels.

    ``rays`` are :func:`camera_rays` of ``cam`` (computed when not given; pass them to render
    many views of one camera).
    """
    rays = camera_rays(cam) if rays is None else rays
    img = calib_rig.render_board(board, tex, cam, R, t, rays) + rng.normal(0, noise, (cam.height, cam.width))
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def view_poses(cams, rng, per_camera=10, per_pair=3):
    """Close tilted views per camera (intrinsics) and views facing between camera pairs."""
    poses = []
    for c in cams:
        back = -c.R[2]
        for k in range(per_camera):
            a = 2 * math.pi * k / per_camera
            n = math.cos(math.radians(40)) * back + math.sin(math.radians(40)) * (
                math.cos(a) * c.R[0] + math.sin(a) * c.R[1]
            )
            poses.append((facing(n, rng.uniform(0, 6.3)), c.center - back * rng.uniform(230, 260)))
    for i in range(len(cams)):
        for j in range(i + 1, len(cams)):
            for _ in range(per_pair):
                n = -cams[i].R[2] - cams[j].R[2] + rng.normal(0, 0.1, 3)
                poses.append((facing(n, rng.uniform(0, 6.3)), rng.normal(0, 10, 3)))
    return poses


@pytest.fixture(scope="module")
def board():
    return calib.make_board((7, 5), 30.0)


@pytest.fixture(scope="module")
def texture(board):
    return cv2.GaussianBlur(calib.board_image(board, PX_PER_MM, MARGIN_MM), (0, 0), 3.0)


def synthetic_rig(board, texture, seed, distortions=DISTORTIONS):
    """Sphere cameras at 330 mm with ``distortions``, the board views and their images.

    Returns (cameras, poses, detections, images): ``images[camera][view]`` every rendered view,
    ``detections[camera][view]`` the views where the board was found.
    """
    rng = np.random.default_rng(seed)
    base = make_layout("sphere", len(distortions), 330, *SIZE, target=(0, 0, 0))
    cams = [make_camera(c.name, c.width, c.height, c.K, c.R, c.t, d) for c, d in zip(base, distortions)]
    poses = view_poses(cams, rng)
    rays = {c.name: camera_rays(c) for c in cams}
    dets = {c.name: {} for c in cams}
    images = {c.name: {} for c in cams}
    for k, (R, t) in enumerate(poses):
        for c in cams:
            img = render_board(board, texture, c, R, t, rng, rays=rays[c.name])
            images[c.name][f"{k:06d}"] = img
            d = calib.detect(img, board)
            if len(d.ids):
                dets[c.name][f"{k:06d}"] = d
    return cams, poses, dets, images


@pytest.fixture(scope="module")
def rig_views(board, texture):
    """Three cameras (distortion: none, strong barrel, tangential), detections, images, truth."""
    return synthetic_rig(board, texture, seed=7)


def rel_errors(true_cams, est_cams):
    out = []
    for c, e in zip(true_cams, est_cams):
        dR = c.R @ e.R.T
        ang = math.degrees(math.acos(float(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
        out.append((float(np.linalg.norm(c.center - e.center)), ang))
    return out


# Calibration accuracy, measured on this synthetic rig over seeds 0-7 (3 cameras: no, strong
# barrel and tangential distortion), from the PNG images and from MJPG videos: 48 fits of each
# quantity. Largest error measured -> bound (about 1.4-2.5 times the largest, 4 standard
# deviations or more above the mean):
#: focal length fx, fy: 0.128 % (sd 0.04 %) -> 0.3 % (the old 1 % was eight times the largest)
FOCAL_PCT = 0.3
#: principal point cx, cy: 0.94 px (sd 0.3: it trades against the camera's rotation) -> 1.5 px
PRINCIPAL_PX = 1.5
#: k1: 0.0113 (sd 0.005) -> 0.02
K1 = 0.02
#: k2: 0.070 (sd 0.03; alone it is poorly fixed, the radial profile below is what counts) -> 0.1
K2 = 0.1
#: p1, p2: 6.3e-4 (sd 3e-4) -> 1e-3: half the tangential camera's 2e-3, so missing it fails
TANGENTIAL = 1e-3
#: the radial displacement f r (k1 r^2 + k2 r^4) against the truth's, px, for r out to half the
#: image height: 0.064 px -> 0.15 px (k2 alone moves it 0.34 px there in the strong camera);
#: out to half the width: 0.48 px -> 0.8 px (1.48 px)
RADIAL_PX = {"half height": 0.15, "half width": 0.8}
#: camera centre in the world camera's frame: 1.07 mm (mean 0.5, sd 0.25) -> 1.5 mm
CENTRE_MM = 1.5
#: camera rotation: 0.21 deg (mean 0.09, sd 0.065) -> 0.35 deg
ROTATION_DEG = 0.35
#: joint RMS reprojection error: 0.058-0.072 px -> 0.1 px; a camera uses 18 views or more and
#: 363 corners or more -> 15 and 300
RMS_PX, MIN_VIEWS, MIN_CORNERS = 0.1, 15, 300


def radial_px(true, est, r_max):
    """Largest difference of the radial displacements (px) of ``est`` and ``true`` for r <= r_max."""
    r = np.linspace(0.0, r_max, 64)
    dk1, dk2 = est.dist[0] - true.dist[0], est.dist[1] - true.dist[1]
    return float(np.abs(true.K[0, 0] * r * (dk1 * r**2 + dk2 * r**4)).max())


def calibration_errors(true, est):
    """{quantity: error} of one calibrated camera against the truth (both in the same world)."""
    (dc, da) = rel_errors([true], [est])[0]
    return {
        "focal %": 100 * max(abs(est.K[0, 0] / true.K[0, 0] - 1), abs(est.K[1, 1] / true.K[1, 1] - 1)),
        "principal px": max(abs(est.K[0, 2] - true.K[0, 2]), abs(est.K[1, 2] - true.K[1, 2])),
        "k1": abs(est.dist[0] - true.dist[0]),
        "k2": abs(est.dist[1] - true.dist[1]),
        "p1, p2": float(np.abs(est.dist[2:4] - true.dist[2:4]).max()),
        "radial px half height": radial_px(true, est, true.height / 2 / true.K[1, 1]),
        "radial px half width": radial_px(true, est, true.width / 2 / true.K[0, 0]),
        "centre mm": dc,
        "rotation deg": da,
    }


def assert_calibrated(true_cams, cameras, rms_px, reports):
    """Every camera of ``cameras`` (world = cam01) within the bounds above of ``true_cams``; the
    joint RMS and every camera's report ((views, corners, joint RMS px) each) within theirs."""
    c0 = true_cams[0]
    truth = calib.change_world(true_cams, c0.R.T, c0.center)  # in cam01's frame, as the result
    assert [c.name for c in cameras] == [c.name for c in truth]
    bounds = {
        "focal %": FOCAL_PCT,
        "principal px": PRINCIPAL_PX,
        "k1": K1,
        "k2": K2,
        "p1, p2": TANGENTIAL,
        "radial px half height": RADIAL_PX["half height"],
        "radial px half width": RADIAL_PX["half width"],
        "centre mm": CENTRE_MM,
        "rotation deg": ROTATION_DEG,
    }
    for true, est in zip(truth, cameras):
        errors = calibration_errors(true, est)
        over = {k: round(v, 5) for k, v in errors.items() if v > bounds[k]}
        assert not over, (true.name, over)
    assert rms_px < RMS_PX
    for views, corners, joint_rms_px in reports:
        assert views >= MIN_VIEWS and corners >= MIN_CORNERS and joint_rms_px < RMS_PX, reports


def write_videos(folder, images, lead=None):
    """One MJPG video per camera of its views in order, ``lead[camera]`` grey frames before them
    (a camera started that many frames early)."""
    lead = lead or {}
    for cam, views in images.items():
        (folder / cam).mkdir(parents=True)
        vw = cv2.VideoWriter(str(folder / cam / "board.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 10, SIZE)
        assert vw.isOpened()
        for _ in range(lead.get(cam, 0)):
            vw.write(np.full((SIZE[1], SIZE[0], 3), 90, np.uint8))
        for view in sorted(views):
            vw.write(cv2.cvtColor(views[view], cv2.COLOR_GRAY2BGR))
        vw.release()


# -- board ------------------------------------------------------------------------------------


def test_board_files_round_trip(tmp_path, board):
    png, side = calib.write_board(tmp_path / "board.png", board, dpi=150)
    assert side == tmp_path / "board.json"
    data = json.loads(side.read_text())
    assert data["squares"] == [7, 5] and data["square_mm"] == 30 and data["dictionary"] == "DICT_4X4_50"
    assert calib.load_board(side) == board == calib.load_board(png)
    img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (data["image"]["height_px"], data["image"]["width_px"])
    det = calib.detect(img, board)
    assert sorted(det.ids.tolist()) == list(range(board.n_corners))  # every corner of the print


def test_board_object_points_frame(board):
    p = board.object_points()
    assert p.shape == (24, 3) and np.allclose(p[:, 2], 0)
    assert np.allclose(p.mean(axis=0), 0)  # origin at the chessboard centre
    assert p[1, 0] - p[0, 0] == pytest.approx(30) and p[0, 1] == pytest.approx(45)  # x right, y up


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"squares": (2, 5)}, "3 to 40"),
        ({"square_mm": -1}, "square size"),
        ({"marker_mm": 40.0}, "marker size"),
        ({"dictionary": "DICT_NOPE"}, "unknown ArUco"),
        ({"squares": (12, 12)}, "needs 72 markers"),
    ],
)
def test_make_board_refuses(kwargs, match):
    with pytest.raises(CalibrationError, match=match):
        calib.make_board(**kwargs)


def test_load_board_refuses_missing(tmp_path):
    with pytest.raises(CalibrationError, match="not found"):
        calib.load_board(tmp_path / "nope.json")


# -- detection --------------------------------------------------------------------------------


def test_detected_corners_are_subpixel_accurate(board, rig_views):
    cams, poses, dets, _ = rig_views
    obj = board.object_points()
    errs = []
    for c in cams:
        for view, d in dets[c.name].items():
            R, t = poses[int(view)]
            errs.append(np.linalg.norm(d.corners - c.project(obj[d.ids] @ R.T + t), axis=1))
    e = np.concatenate(errs)
    assert len(e) > 1000  # 1203-1262 over seeds 0-7
    # measured over seeds 0-7: median 0.048-0.052 px, 90th percentile 0.087-0.109 px
    assert np.median(e) < 0.07 and np.percentile(e, 90) < 0.15


def test_detect_blank_image_finds_nothing(board):
    d = calib.detect(np.full((120, 160), 200, np.uint8), board)
    assert d.ids.shape == (0,) and d.corners.shape == (0, 2)


# -- calibration ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rig_calibration(board, rig_views):
    cams, _, dets, _ = rig_views
    return calib.calibrate(dets, {c.name: SIZE for c in cams}, board, world="camera:cam01")


def test_intrinsics_and_extrinsics_match_truth(rig_views, rig_calibration):
    res = rig_calibration
    reports = [(r.views, r.corners, r.joint_rms_px) for r in res.reports]
    assert_calibrated(rig_views[0], res.cameras, res.rms_px, reports)


@pytest.mark.parametrize("index, kind", [(1, "strong barrel"), (2, "tangential")])
def test_distortion_is_found(rig_views, rig_calibration, index, kind):
    true, est = rig_views[0][index], rig_calibration.cameras[index]
    assert np.allclose(true.dist, DISTORTIONS[index])
    if kind == "strong barrel":  # k1 -0.3, k2 0.1: k1 within a fifteenth, k2 with its sign
        assert est.dist[0] == pytest.approx(-0.3, abs=K1) and est.dist[1] > 0, est.dist
    else:  # p1 2e-3, p2 -2e-3: both found with their signs (a lens model without them fails)
        assert est.dist[2] >= 2e-3 - TANGENTIAL and est.dist[3] <= -2e-3 + TANGENTIAL, est.dist
    assert abs(est.dist[4]) == 0  # k3 stays fixed at 0 by default


def test_calibration_from_video_with_a_frame_offset(tmp_path, board, rig_views, capsys):
    """``calib run`` on one MJPG video per camera; cam02 started 3 frames early (--offset cam02=3)."""
    cams, _, _, images = rig_views
    write_videos(tmp_path / "videos", images, lead={"cam02": 3})
    calib.write_board(tmp_path / "board.png", board)
    args = ["calib", "run", "--images", str(tmp_path / "videos"), "--board", str(tmp_path / "board.json")]
    rc = main(
        args
        + ["--world", "camera:cam01", "--offset", "cam02=3"]
        + ["--out", str(tmp_path / "cameras.json"), "--report", str(tmp_path / "report.json")]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    report = json.loads((tmp_path / "report.json").read_text())
    # every frame read is a view (the 3 lead frames skipped), numbered from the offset on
    assert [r["images"] for r in report["cameras"]] == [len(images[c.name]) for c in cams]
    reports = [(r["views"], r["corners"], r["joint_rms_px"]) for r in report["cameras"]]
    # MJPG at OpenCV's default quality: the same bounds as the PNG views (measured on both)
    assert_calibrated(cams, load_cameras(tmp_path / "cameras.json"), report["rms_px"], reports)
    # without the offset cam02's views are 3 frames late: the board poses disagree (measured:
    # joint RMS 18-24 px over 8 seeds, cam02 56-1673 mm off)
    late, sizes = calib.detect_folder(tmp_path / "videos", board)
    assert sizes == {c.name: SIZE for c in cams}
    assert calib.calibrate(late, sizes, board, world="camera:cam01").rms_px > 5


def test_world_board_default_is_the_view_most_cameras_see(board, rig_views):
    cams, poses, dets, _ = rig_views
    res = calib.calibrate(dets, {c.name: SIZE for c in cams}, board)
    kind, view = res.world.split(":")
    seen = {
        v: sum(v in dets[c.name] and len(dets[c.name][v].ids) >= 6 for c in cams)
        for v in set().union(*dets.values())
    }
    assert kind == "board" and seen[view] == max(seen.values())
    R, t = poses[int(view)]
    est = calib.change_world(res.cameras, R.T, -R.T @ t)  # back to the truth's world
    # measured over seeds 0-7: centres within 0.53 mm, rotations within 0.19 deg
    for dc, da in rel_errors(cams, est):
        assert dc < 1.0 and da < ROTATION_DEG
    assert np.allclose(res.board_poses[view][0], np.eye(3)) and np.allclose(res.board_poses[view][1], 0)


def test_change_world_round_trip(rig_views):
    cams = rig_views[0]
    R = cv2.Rodrigues(np.array([[0.3], [-0.2], [0.5]]))[0]
    t = np.array([10.0, -20.0, 5.0])
    back = calib.change_world(calib.change_world(cams, R, t), R.T, -R.T @ t)
    for a, b in zip(cams, back):
        assert np.allclose(a.R, b.R) and np.allclose(a.t, b.t)
    X = np.array([[1.0, 2.0, 3.0]])
    moved = calib.change_world(cams, R, t)
    assert np.allclose(moved[0].project(X), cams[0].project(X @ R.T + t))


def test_refuses_camera_that_never_sees_the_board(board, rig_views):
    cams, _, dets, _ = rig_views
    bad = {**dets, "cam09": {"000001": Detection(np.arange(3), np.zeros((3, 2)))}}
    sizes = {**{c.name: SIZE for c in cams}, "cam09": SIZE}
    with pytest.raises(CalibrationError, match=r"camera 'cam09'.*not found in any of its 1 views.*at most 3"):
        calib.calibrate(bad, sizes, board)


def test_refuses_too_few_views(board, rig_views):
    cams, _, dets, _ = rig_views
    usable = [(v, d) for v, d in dets["cam02"].items() if len(d.ids) >= calib.DEFAULT_MIN_CORNERS]
    few = {**dets, "cam02": dict(usable[:2])}
    with pytest.raises(CalibrationError, match="camera 'cam02'.*only 2 usable views"):
        calib.calibrate(few, {c.name: SIZE for c in cams}, board)


def test_refuses_unlinked_camera(board, rig_views):
    cams, _, dets, _ = rig_views
    others = set(dets["cam01"]) | set(dets["cam02"])
    alone = {**dets, "cam03": {v: d for v, d in dets["cam03"].items() if v not in others}}
    assert len(alone["cam03"]) >= 5  # enough for its intrinsics, none shared
    with pytest.raises(CalibrationError, match="camera 'cam03' never sees the board in a view shared"):
        calib.calibrate(alone, {c.name: SIZE for c in cams}, board, world="camera:cam01")


def test_refuses_nan_and_bad_world(board, rig_views):
    cams, _, dets, _ = rig_views
    sizes = {c.name: SIZE for c in cams}
    v, d = next(iter(dets["cam01"].items()))
    nan = d.corners.copy()
    nan[0, 0] = np.nan
    with pytest.raises(CalibrationError, match="NaN"):
        calib.calibrate({**dets, "cam01": {**dets["cam01"], v: Detection(d.ids, nan)}}, sizes, board)
    with pytest.raises(CalibrationError, match="world camera 'cam7' is not one of"):
        calib.calibrate(dets, sizes, board, world="camera:cam7")
    with pytest.raises(CalibrationError, match="world view '999999'"):
        calib.calibrate(dets, sizes, board, world_view="999999")


# -- command line -----------------------------------------------------------------------------


def test_cli_board_and_run(tmp_path, board, rig_views, capsys):
    cams, _, dets, images = rig_views
    assert (
        main(
            [
                "calib",
                "board",
                "--squares",
                "7x5",
                "--square-mm",
                "30",
                "--out",
                str(tmp_path / "b" / "board.png"),
            ]
        )
        == 0
    )
    for c in cams:
        for view, img in images[c.name].items():
            (tmp_path / "imgs" / c.name).mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(tmp_path / "imgs" / c.name / f"{view}.png"), img)
    rc = main(
        [
            "calib",
            "run",
            "--images",
            str(tmp_path / "imgs"),
            "--board",
            str(tmp_path / "b" / "board.json"),
            "--out",
            str(tmp_path / "cameras.json"),
            "--world",
            "camera:cam01",
            "--report",
            str(tmp_path / "report.json"),
        ]
    )
    out = capsys.readouterr().out
    assert rc == 0, out
    got = load_cameras(tmp_path / "cameras.json")
    assert [c.name for c in got] == ["cam01", "cam02", "cam03"]
    assert "cam02" in out and "joint RMS" in out
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["world"] == "camera:cam01" and len(rep["cameras"]) == 3
    assert np.allclose(got[0].R, np.eye(3)) and np.allclose(got[0].t, 0)


def test_cli_errors_exit_2(tmp_path, capsys):
    none = str(tmp_path / "none")
    assert main(["calib", "run", "--images", none, "--board", "b.json", "--out", "x.json"]) == 2
    (tmp_path / "imgs" / "cam01").mkdir(parents=True)
    cv2.imwrite(str(tmp_path / "imgs" / "cam01" / "000000.png"), np.full((60, 80, 3), 255, np.uint8))
    calib.write_board(tmp_path / "board.png", calib.make_board())
    assert (
        main(
            [
                "calib",
                "run",
                "--images",
                str(tmp_path / "imgs"),
                "--board",
                str(tmp_path / "board.json"),
                "--out",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "camera 'cam01': the board was not found" in err and err.count("\n") == 2
    assert main(["calib", "board", "--squares", "7by5", "--out", "x.png"]) == 2
    capsys.readouterr()
    images, board_json = str(tmp_path / "imgs"), str(tmp_path / "board.json")
    both = ["--keep-tangential", "--no-tangential"]
    assert main(["calib", "run", "--images", images, "--board", board_json, "--out", "x.json", *both]) == 2
    err = capsys.readouterr().err
    assert "--keep-tangential and --no-tangential contradict each other" in err and err.count("\n") == 1
