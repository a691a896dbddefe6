"""Fisheye cameras in the camera file formats: a small fisheye file per format written the way its
tool writes it, with a projected pixel worked out by hand from the equidistant model; COLMAP's
OPENCV_FISHEYE formula (as its ``OpenCVFisheyeCameraModel`` computes it) against ``cv2.fisheye``
and the engine; writing a fisheye to each format (what the tools read back); a mixed rig (pinhole
and fisheye) through every format that holds both; EasyMocap, which has no fisheye flag, refused.

The hand-worked point: camera at the origin looking down +z (R = I, t = 0), world point
(100, 0, 100) mm: normalised (1, 0), r = 1, theta = atan 1 = pi/4 = 0.7853981634, theta^2 =
0.6168502751, theta^4 = 0.3805042619 (theta^2 squared), theta^6 = 0.2347141586, theta^8 =
0.1447834933.
"""

import math

import cv2
import numpy as np
import pytest

from engine.cameras.camera import make_camera, make_layout
from engine.cameras.formats import read_cameras, write_cameras
from engine.errors import CameraFormatError

THETA = math.pi / 4
POINT = [[100.0, 0.0, 100.0]]
# k = (0.1, 0, 0, 0): theta_d = pi/4 (1 + 0.1 * 0.6168502751) = 0.7853981634 * 1.0616850275
# = 0.8338454706; fx = 400, cx = 319.5: u = 400 * 0.8338454706 + 319.5 = 653.0381882; v = cy.
U_K1 = 653.0381882
# k = (0.1, 0.01, 0.001, 0.0001): 1 + 0.0616850275 + 0.0038050426 + 0.0002347142 + 0.0000144783
# = 1.0657392626; theta_d = 0.7853981634 * 1.0657392626 = 0.8370296595; fx = 400, cx = 319.5
# (COLMAP's 320): u = 400 * 0.8370296595 + 319.5 = 654.3118638.
U_ALL4 = 654.3118638

ANIPOSE_FISHEYE = """\
[cam_0]
name = "wide"
size = [ 640, 480,]
matrix = [ [ 400.0, 0.0, 319.5,], [ 0.0, 410.0, 239.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.1, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 0.0, 0.0, 0.0,]
fisheye = true

[cam_1]
name = "narrow"
size = [ 640, 480,]
matrix = [ [ 500.0, 0.0, 320.0,], [ 0.0, 500.0, 240.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.02, 0.0, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 10.0, 0.0, 0.0,]
fisheye = false

[metadata]
adjusted = false
"""

# What OpenCV's calibration sample writes with Calibrate_UseFisheyeModel: fisheye_model 1 and a
# 4x1 distortion_coefficients (cv2.fisheye's k1..k4); R, T added as for a rig.
OPENCV_FISHEYE = """%YAML:1.0
---
calibration_time: "Tue Dec 15 21:30:00 2026"
image_width: 640
image_height: 480
flags: 14
fisheye_model: 1
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 400., 0., 319.5, 0., 400., 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 4
   cols: 1
   dt: d
   data: [ 0.1, 0.01, 1.0000000000000000e-03, 1.0000000000000000e-04 ]
avg_reprojection_error: 0.3
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: [ 0., 0., 0. ]
"""

# COLMAP: image 1 an OPENCV_FISHEYE camera (principal point 320, 240 in COLMAP's corner convention:
# 319.5, 239.5 here), image 2 a RADIAL_FISHEYE (f, cx, cy, k1, k2), image 3 a pinhole OPENCV.
COLMAP_CAMERAS = """\
# Camera list with one line of data per camera:
1 OPENCV_FISHEYE 640 480 400 400 320 240 0.1 0.01 0.001 0.0001
2 RADIAL_FISHEYE 640 480 400 320 240 0.1 0
3 OPENCV 640 480 500 500 320 240 -0.1 0.01 0 0
"""
COLMAP_IMAGES = """\
1 1 0 0 0 0 0 0 1 fish.jpg

2 1 0 0 0 0 0 0 2 radial.jpg

3 1 0 0 0 0 0 0 3 plain.jpg

"""


def test_anipose_fisheye_file(tmp_path):
    (tmp_path / "calibration.toml").write_text(ANIPOSE_FISHEYE)
    wide, narrow = read_cameras(tmp_path / "calibration.toml")
    assert wide.is_fisheye and np.array_equal(wide.fisheye_dist, [0.1, 0, 0, 0])
    assert np.array_equal(wide.dist, np.zeros(5))
    assert np.allclose(wide.project(POINT), [[U_K1, 239.5]], atol=1e-6)
    # fisheye = false is a pinhole with OpenCV's five terms
    assert not narrow.is_fisheye and narrow.fisheye_dist is None
    assert np.array_equal(narrow.dist, [0.02, 0, 0, 0, 0])


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
def test_opencv_fisheye_file(suffix, tmp_path):
    path = tmp_path / f"wide{suffix}"
    if suffix == ".yml":
        path.write_text(OPENCV_FISHEYE)
    else:  # the same camera through OpenCV's own writer, in XML
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 640)
        fs.write("image_height", 480)
        fs.write("fisheye_model", 1)
        fs.write("camera_matrix", np.array([[400.0, 0, 319.5], [0, 400, 239.5], [0, 0, 1]]))
        fs.write("distortion_coefficients", np.array([[0.1], [0.01], [0.001], [0.0001]]))
        fs.write("R", np.eye(3))
        fs.write("T", np.zeros((3, 1)))
        fs.release()
    (cam,) = read_cameras(path)
    assert cam.name == "wide" and cam.is_fisheye
    assert np.array_equal(cam.fisheye_dist, [0.1, 0.01, 0.001, 0.0001])
    assert np.allclose(cam.project(POINT), [[U_ALL4, 239.5]], atol=1e-6)


def test_colmap_fisheye_models(tmp_path):
    (tmp_path / "cameras.txt").write_text(COLMAP_CAMERAS)
    (tmp_path / "images.txt").write_text(COLMAP_IMAGES)
    fish, radial, plain = read_cameras(tmp_path)
    assert fish.is_fisheye and np.array_equal(fish.fisheye_dist, [0.1, 0.01, 0.001, 0.0001])
    assert np.array_equal(fish.K, [[400, 0, 319.5], [0, 400, 239.5], [0, 0, 1]])
    assert np.allclose(fish.project(POINT), [[U_ALL4, 239.5]], atol=1e-6)
    # RADIAL_FISHEYE (f, cx, cy, k1, k2) is OPENCV_FISHEYE with fx = fy and k3 = k4 = 0
    assert radial.is_fisheye and np.array_equal(radial.fisheye_dist, [0.1, 0, 0, 0])
    assert np.allclose(radial.project(POINT), [[U_K1, 239.5]], atol=1e-6)
    assert not plain.is_fisheye and np.array_equal(plain.dist, [-0.1, 0.01, 0, 0, 0])


def colmap_opencv_fisheye(params, xyz):
    """COLMAP's OpenCVFisheyeCameraModel::CamToImg (src/colmap/camera/models.h), re-derived here:
    pixels in COLMAP's corner convention of camera-frame points (n, 3)."""
    fx, fy, cx, cy, k1, k2, k3, k4 = params
    out = []
    for x, y, z in xyz:
        u, v = x / z, y / z
        r = math.hypot(u, v)
        th = math.atan(r)
        thd = th * (1 + k1 * th**2 + k2 * th**4 + k3 * th**6 + k4 * th**8)
        du, dv = u * thd / r - u, v * thd / r - v
        out.append((fx * (u + du) + cx, fy * (v + dv) + cy))
    return np.array(out)


def test_colmap_opencv_fisheye_is_cv2_fisheye():
    """COLMAP's OPENCV_FISHEYE and OpenCV's fisheye model are the same equidistant projection: on
    points up to 80 deg off the axis, COLMAP's formula (less its 0.5 px origin shift), cv2.fisheye
    and the engine agree to 1e-9 px."""
    rng = np.random.default_rng(5)
    params = [380.0, 395.0, 330.25, 250.75, 0.08, -0.03, 0.01, -0.002]
    ang = np.radians(rng.uniform(0, 80, 20))
    phi = rng.uniform(0, 2 * np.pi, 20)
    dist = rng.uniform(50, 900, 20)
    xyz = dist[:, None] * np.column_stack([np.sin(ang) * np.cos(phi), np.sin(ang) * np.sin(phi), np.cos(ang)])
    colmap = colmap_opencv_fisheye(params, xyz) - 0.5
    K = np.array([[params[0], 0, params[2] - 0.5], [0, params[1], params[3] - 0.5], [0, 0, 1]])
    D = np.array(params[4:])
    ocv, _ = cv2.fisheye.projectPoints(xyz.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    cam = make_camera("f", 640, 480, K, np.eye(3), np.zeros(3), lens="fisheye", fisheye_dist=D)
    assert np.abs(colmap - ocv.reshape(-1, 2)).max() < 1e-9
    assert np.abs(colmap - cam.project(xyz)).max() < 1e-9


def mixed_rig(count=4):
    """A ring of cameras, every second one a fisheye with four distinct lens terms."""
    rng = np.random.default_rng(21)
    cams = []
    for k, c in enumerate(make_layout("ring", count, 400.0, 800, 600)):
        K = c.K.copy()
        K[0, 0] += rng.normal(0, 10)
        K[1, 1] += rng.normal(0, 10)
        if k % 2:
            kb = rng.normal(size=4) * [0.05, 0.02, 0.005, 0.001]
            cams.append(make_camera(c.name, 800, 600, K, c.R, c.t, lens="fisheye", fisheye_dist=kb))
        else:
            d = rng.normal(size=5) * [0.1, 0.05, 0.002, 0.002, 0.02]
            cams.append(make_camera(c.name, 800, 600, K, c.R, c.t, d))
    return cams


TARGETS = {"handhull": "cameras.json", "anipose": "calibration.toml", "opencv": "cv", "colmap": "colmap"}


@pytest.mark.parametrize("fmt", TARGETS)
def test_a_mixed_rig_round_trips(fmt, tmp_path):
    cams = mixed_rig()
    path = tmp_path / TARGETS[fmt]
    write_cameras(path, cams, fmt)
    back = read_cameras(path, fmt)
    assert [c.name for c in back] == [c.name for c in cams]
    pts = np.random.default_rng(2).uniform(-60, 60, (50, 3)) + [0, 95, 0]
    for a, b in zip(cams, back):
        assert (a.lens, a.width, a.height) == (b.lens, b.width, b.height)
        for f in ("K", "R", "t", "dist"):
            assert np.abs(getattr(a, f) - getattr(b, f)).max() < 1e-9, (fmt, a.name, f)
        if a.is_fisheye:
            assert np.abs(a.fisheye_dist - b.fisheye_dist).max() < 1e-15
        else:
            assert b.fisheye_dist is None
        assert np.abs(a.project(pts) - b.project(pts)).max() < 1e-6


def test_written_fisheye_files_are_what_the_tools_read(tmp_path):
    cams = mixed_rig(2)
    fish = cams[1]
    # anipose: aniposelib's FisheyeCamera is chosen by 'fisheye' true; four distortions
    write_cameras(tmp_path / "calibration.toml", cams)
    text = (tmp_path / "calibration.toml").read_text()
    tables = text.split("[cam_")[1:]
    assert "fisheye" not in tables[0] and "fisheye = true" in tables[1]
    assert tables[1].split("distortions = [")[1].split("]")[0].count(",") == 3
    # OpenCV: cv2.FileStorage reads fisheye_model 1 and a 4x1 matrix that cv2.fisheye projects with
    write_cameras(tmp_path / "cv", cams, "opencv")
    fs = cv2.FileStorage(str(tmp_path / "cv" / f"{fish.name}.yml"), cv2.FILE_STORAGE_READ)
    assert fs.getNode("fisheye_model").real() == 1
    D, K = fs.getNode("distortion_coefficients").mat(), fs.getNode("camera_matrix").mat()
    R, T = fs.getNode("R").mat(), fs.getNode("T").mat()
    fs.release()
    assert D.shape == (4, 1)
    pts = np.random.default_rng(3).uniform(-60, 60, (20, 3)) + [0, 95, 0]
    uv, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), cv2.Rodrigues(R)[0], T, K, D)
    assert np.abs(uv.reshape(-1, 2) - fish.project(pts)).max() < 1e-6
    pinhole = (tmp_path / "cv" / f"{cams[0].name}.yml").read_text()
    assert "fisheye_model" not in pinhole  # pinhole files are as before
    # COLMAP: one OPENCV_FISHEYE line, principal point + 0.5, k1..k4 in order
    write_cameras(tmp_path / "colmap", cams, "colmap")
    lines = [
        ln.split() for ln in (tmp_path / "colmap" / "cameras.txt").read_text().splitlines() if ln[0] != "#"
    ]
    assert [ln[1] for ln in lines] == ["FULL_OPENCV", "OPENCV_FISHEYE"]
    params = [float(v) for v in lines[1][4:]]
    assert params[2:4] == [fish.K[0, 2] + 0.5, fish.K[1, 2] + 0.5]
    assert params[4:] == list(fish.fisheye_dist)
    # and COLMAP's formula on the written parameters gives the engine's pixels (+ 0.5)
    xyz = fish.to_camera(pts)
    assert np.abs(colmap_opencv_fisheye(params, xyz) - 0.5 - fish.project(pts)).max() < 1e-6


def test_easymocap_refuses_a_fisheye_and_writes_nothing(tmp_path):
    cams = mixed_rig()
    with pytest.raises(CameraFormatError) as e:
        write_cameras(tmp_path / "em", cams, "easymocap")
    msg = str(e.value)
    assert msg.startswith(f"EasyMocap: camera {cams[1].name!r} has a fisheye lens")
    assert "no fisheye flag" in msg and "anipose, opencv, colmap or handhull" in msg
    assert "\n" not in msg and not (tmp_path / "em").exists()
    # the pinhole cameras alone are written as before
    write_cameras(tmp_path / "em", cams[::2], "easymocap")
    back = read_cameras(tmp_path / "em")
    assert [c.name for c in back] == [c.name for c in cams[::2]] and not any(c.is_fisheye for c in back)


def test_convert_carries_fisheyes_and_refuses_easymocap(tmp_path, capsys):
    from engine.cli import main

    cams = mixed_rig()
    write_cameras(tmp_path / "calibration.toml", cams)
    chain = ("calibration.toml", "colmap/cameras.txt", "cv", "end.json")
    for src, dst in zip(chain, chain[1:]):
        extra = ("--to", "opencv") if dst == "cv" else ()
        assert main(["cameras", "convert", str(tmp_path / src), str(tmp_path / dst), *extra]) == 0
    back = read_cameras(tmp_path / "end.json")
    assert [c.lens for c in back] == ["pinhole", "fisheye"] * 2
    assert all(np.abs(a.fisheye_dist - b.fisheye_dist).max() < 1e-15 for a, b in zip(cams[1::2], back[1::2]))
    capsys.readouterr()
    assert main(["cameras", "convert", str(tmp_path / "end.json"), str(tmp_path / "em" / "intri.yml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "has a fisheye lens" in err and not (tmp_path / "em").exists()
