"""A small file per format written by hand the way that format's own tool writes it (aniposelib's
``toml.dump``, EasyMocap's ``FileStorage`` writer with CRLF and 6 decimals, OpenCV's calibration
sample, COLMAP's ``doc/format.rst``), with the expected numbers worked out by hand in the comments."""

import numpy as np
import pytest

from engine.cameras.formats import read_cameras

# 120 deg about (1, 1, 1)/sqrt(3) maps x -> y -> z -> x: R's columns are e_y, e_z, e_x. Its rotation
# vector is (2 pi / 3) (1, 1, 1) / sqrt(3) = 1.2091995761561452 (1, 1, 1).
R_120 = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
# 90 deg about z: x -> y, y -> -x.
R_Z90 = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
# 90 deg about x: y -> z, z -> -y.
R_X90 = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])

# aniposelib writes with the toml package: spaces inside brackets and trailing commas.
ANIPOSE = """\
[cam_0]
name = "A"
size = [ 1280, 720,]
matrix = [ [ 1000.0, 0.0, 639.5,], [ 0.0, 1000.0, 359.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.1, 0.05, 0.0, 0.0, 0.0,]
rotation = [ 1.2091995761561452, 1.2091995761561452, 1.2091995761561452,]
translation = [ 100.0, 0.0, 500.0,]

[cam_1]
name = "B"
size = [ 640, 480,]
matrix = [ [ 500.0, 0.0, 320.0,], [ 0.0, 510.0, 240.0,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.02, 0.0, 0.001, -0.001, 0.003,]
rotation = [ 1.5707963267948966, 0.0, 0.0,]
translation = [ 10.0, 20.0, 30.0,]

[metadata]
adjusted = true
error = 0.41
"""


def test_anipose_calibration_toml(tmp_path):
    (tmp_path / "calibration.toml").write_text(ANIPOSE)
    a, b = read_cameras(tmp_path / "calibration.toml")
    assert (a.name, a.width, a.height, b.name, b.width, b.height) == ("A", 1280, 720, "B", 640, 480)
    assert np.abs(a.R - R_120).max() < 1e-15
    # centre = -R^T t = -(R_120^T (100, 0, 500)) = -(0, 500, 100)
    assert np.allclose(a.center, [0.0, -500.0, -100.0], atol=1e-12)
    assert np.array_equal(a.K, [[1000, 0, 639.5], [0, 1000, 359.5], [0, 0, 1]])
    assert np.array_equal(a.dist, [-0.1, 0.05, 0, 0, 0])
    assert np.abs(b.R - R_X90).max() < 1e-15
    # R_X90^T (10, 20, 30) = (10, 30, -20), so centre = (-10, -30, 20)
    assert np.allclose(b.center, [-10.0, -30.0, 20.0], atol=1e-12)
    assert np.array_equal(b.dist, [0.02, 0, 0.001, -0.001, 0.003])
    # the board measured in metres: --units m scales the translation by 1000
    am = read_cameras(tmp_path / "calibration.toml", units="m")[0]
    assert np.allclose(am.center, [0.0, -500000.0, -100000.0], atol=1e-9)


# EasyMocap's own FileStorage writer: '%YAML:1.0' and '---', CRLF, '%.6f', names quoted. Camera "02"
# is turned half round about y (R_ = (0, pi, 0) to 6 decimals), R = diag(-1, 1, -1).
INTRI = (
    '%YAML:1.0\r\n---\r\nnames:\r\n  - "01"\r\n  - "02"\r\n'
    "K_01: !!opencv-matrix\r\n  rows: 3\r\n  cols: 3\r\n  dt: d\r\n"
    "  data: [1000.000000, 0.000000, 640.000000, 0.000000, 1001.000000, 360.000000, 0.000000, 0.000000, "
    "1.000000]\r\n"
    "dist_01: !!opencv-matrix\r\n  rows: 1\r\n  cols: 5\r\n  dt: d\r\n"
    "  data: [-0.100000, 0.050000, 0.000000, 0.000000, 0.000000]\r\n"
    "H_01: 720\r\nW_01: 1280\r\n"
    "K_02: !!opencv-matrix\r\n  rows: 3\r\n  cols: 3\r\n  dt: d\r\n"
    "  data: [800.000000, 0.000000, 320.000000, 0.000000, 800.000000, 240.000000, 0.000000, 0.000000, "
    "1.000000]\r\n"
    "dist_02: !!opencv-matrix\r\n  rows: 1\r\n  cols: 5\r\n  dt: d\r\n"
    "  data: [0.000000, 0.000000, 0.000000, 0.000000, 0.000000]\r\n"
)
EXTRI = (
    '%YAML:1.0\r\n---\r\nnames:\r\n  - "01"\r\n  - "02"\r\n'
    "R_01: !!opencv-matrix\r\n  rows: 3\r\n  cols: 1\r\n  dt: d\r\n  data: [0.000000, 0.000000, 0.000000]\r\n"
    "Rot_01: !!opencv-matrix\r\n  rows: 3\r\n  cols: 3\r\n  dt: d\r\n"
    "  data: [1.000000, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000, 0.000000, 0.000000, 1.000000]\r\n"
    "T_01: !!opencv-matrix\r\n  rows: 3\r\n  cols: 1\r\n  dt: d\r\n  data: [0.100000, 0.200000, 3.000000]\r\n"
    "R_02: !!opencv-matrix\r\n  rows: 3\r\n  cols: 1\r\n  dt: d\r\n  data: [0.000000, 3.141593, 0.000000]\r\n"
    "Rot_02: !!opencv-matrix\r\n  rows: 3\r\n  cols: 3\r\n  dt: d\r\n"
    "  data: [-1.000000, 0.000000, 0.000000, 0.000000, 1.000000, 0.000000, 0.000000, 0.000000, -1.000000]\r\n"
    "T_02: !!opencv-matrix\r\n  rows: 3\r\n  cols: 1\r\n  dt: d\r\n  data: [0.000000, 0.000000, 2.500000]\r\n"
)


def test_easymocap_intri_extri(tmp_path):
    (tmp_path / "intri.yml").write_bytes(INTRI.encode())
    (tmp_path / "extri.yml").write_bytes(EXTRI.encode())
    # camera 02 has no H_/W_ (EasyMocap's calibration writes none): its size is given
    one, two = read_cameras(tmp_path, size=(640, 480))
    assert (one.name, one.width, one.height, two.name, two.width, two.height) == (
        "01",
        1280,
        720,
        "02",
        640,
        480,
    )
    assert np.array_equal(one.K, [[1000, 0, 640], [0, 1001, 360], [0, 0, 1]])
    assert np.array_equal(one.dist, [-0.1, 0.05, 0, 0, 0])
    # metres -> mm: t = (100, 200, 3000), R = I, centre = -t
    assert np.array_equal(one.R, np.eye(3)) and np.allclose(one.t, [100, 200, 3000], atol=1e-12)
    assert np.allclose(one.center, [-100, -200, -3000], atol=1e-12)
    # R = diag(-1, 1, -1) to 6 decimals of pi; centre = -R^T (0, 0, 2500) = (0, 0, 2500)
    assert np.abs(two.R - np.diag([-1.0, 1, -1])).max() < 1e-6
    assert np.allclose(two.center, [0, 0, 2500], atol=1e-2)
    # the same files in mm (a grid given in mm)
    assert np.allclose(read_cameras(tmp_path, size=(640, 480), units="mm")[0].t, [0.1, 0.2, 3.0])


def test_easymocap_rot_only(tmp_path):
    """A file with only the 3x3 Rot_ (and no names in extri.yml: EasyMocap reads intri's)."""
    (tmp_path / "intri.yml").write_bytes(INTRI.encode())
    extri = EXTRI.replace('names:\r\n  - "01"\r\n  - "02"\r\n', "")
    extri = extri.replace("R_01:", "unused_01:").replace("R_02:", "unused_02:")
    (tmp_path / "extri.yml").write_bytes(extri.encode())
    two = read_cameras(tmp_path / "intri.yml", size=(640, 480))[1]
    assert np.array_equal(two.R, np.diag([-1.0, 1, -1]))


# OpenCV's calibration sample (camera_calibration.cpp) writes these names; R and T as stereoCalibrate.
# R = 90 deg about z, T = (50, 0, 800): R^T T = (0, -50, 800), centre (0, 50, -800).
OPENCV_YML = """%YAML:1.0
---
calibration_time: "Tue Dec 15 20:00:00 2026"
nr_of_frames: 25
image_width: 640
image_height: 480
flags: 0
fisheye_model: 0
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 500., 0., 319.5, 0., 505., 239.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.2, 0.1, 1.0000000000000000e-03, -2.0000000000000000e-03, 0. ]
avg_reprojection_error: 0.25
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 0., -1., 0., 1., 0., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ 50., 0., 800. ]
"""
# The same camera in XML, its rotation as a Rodrigues vector (0, 0, pi/2), size as [w, h].
OPENCV_XML = """<?xml version="1.0"?>
<opencv_storage>
<image_size>
  640 480</image_size>
<cameraMatrix type_id="opencv-matrix">
  <rows>3</rows>
  <cols>3</cols>
  <dt>d</dt>
  <data>
    500. 0. 319.5 0. 505. 239.5 0. 0. 1.</data></cameraMatrix>
<distCoeffs type_id="opencv-matrix">
  <rows>1</rows>
  <cols>4</cols>
  <dt>d</dt>
  <data>
    -0.2 0.1 1e-03 -2e-03</data></distCoeffs>
<rvec type_id="opencv-matrix">
  <rows>3</rows>
  <cols>1</cols>
  <dt>d</dt>
  <data>
    0. 0. 1.5707963267948966</data></rvec>
<tvec>50. 0. 800.</tvec>
</opencv_storage>
"""


@pytest.mark.parametrize(
    "name, text", [("left.yml", OPENCV_YML), ("left.xml", OPENCV_XML)], ids=["yml", "xml"]
)
def test_opencv_file(name, text, tmp_path):
    (tmp_path / name).write_text(text)
    (cam,) = read_cameras(tmp_path / name)
    assert (cam.name, cam.width, cam.height) == ("left", 640, 480)
    assert np.array_equal(cam.K, [[500, 0, 319.5], [0, 505, 239.5], [0, 0, 1]])
    assert np.array_equal(cam.dist, [-0.2, 0.1, 0.001, -0.002, 0])
    assert np.abs(cam.R - R_Z90).max() < 1e-15
    assert np.allclose(cam.center, [0, 50, -800], atol=1e-12)
    # the centre of the image's optical axis: a point on it projects to the principal point
    assert np.allclose(cam.project([cam.center + 100 * cam.R[2]])[0], [319.5, 239.5], atol=1e-9)


def test_opencv_folder_and_plain_yaml(tmp_path):
    """A folder of files, one without OpenCV's '%YAML:1.0' line (read as plain YAML)."""
    (tmp_path / "rig").mkdir()
    (tmp_path / "rig" / "left.yml").write_text(OPENCV_YML)
    (tmp_path / "rig" / "right.yaml").write_text(
        OPENCV_YML.split("---\n", 1)[1].replace("50., 0.,", "-50., 0.,")
    )
    (tmp_path / "rig" / "notes.txt").write_text("not a camera")
    left, right = read_cameras(tmp_path / "rig")
    assert (left.name, right.name) == ("left", "right")
    assert np.allclose(right.center, [0, -50, -800], atol=1e-12)


# COLMAP's doc/format.rst: the three cameras of its example, and an OPENCV camera whose principal
# point (320.5, 240.5) is at the centre of a 641 x 481 image in COLMAP's corner convention: ours is
# (320.0, 240.0). Image 1: 90 deg about z, q = (cos 45, 0, 0, sin 45), t = (10, 20, 30):
# R^T t = (20, -10, 30), centre (-20, 10, -30). Image 2: q = (0, 1, 0, 0), half a turn about x,
# R = diag(1, -1, -1), t = (0, 0, 500): centre (0, 0, 500). Image 3: the doc's own example pose.
COLMAP_CAMERAS = """\
# Camera list with one line of data per camera:
#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]
# Number of cameras: 4
1 SIMPLE_PINHOLE 3072 2304 2559.81 1536 1152
2 PINHOLE 3072 2304 2560.56 2560.56 1536 1152
3 SIMPLE_RADIAL 3072 2304 2559.69 1536 1152 -0.0218531
4 OPENCV 641 481 500 501 320.5 240.5 -0.1 0.01 0.001 0.002
"""
COLMAP_IMAGES = """\
# Image list with two lines of data per image:
#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME
#   POINTS2D[] as (X, Y, POINT3D_ID)
# Number of images: 3, mean observations per image: 2
1 0.7071067811865476 0 0 0.7071067811865476 10 20 30 4 left.jpg
2362.39 248.498 58396 1784.7 268.254 59027 1784.7 268.254 -1
2 0 1 0 0 0 0 500 1 right.png

3 0.851773 0.0165051 0.503764 -0.142941 -0.737434 1.02973 3.74354 3 P1180141.JPG
1190.83 663.957 23056 1258.77 640.354 59070
"""


def test_colmap_text_model(tmp_path):
    (tmp_path / "cameras.txt").write_text(COLMAP_CAMERAS)
    (tmp_path / "images.txt").write_text(COLMAP_IMAGES)
    left, right, third = read_cameras(tmp_path)
    assert (left.name, right.name, third.name) == ("left", "right", "P1180141")
    assert (left.width, left.height) == (641, 481)
    assert np.array_equal(left.K, [[500, 0, 320.0], [0, 501, 240.0], [0, 0, 1]])
    assert np.array_equal(left.dist, [-0.1, 0.01, 0.001, 0.002, 0])
    assert np.abs(left.R - R_Z90).max() < 1e-15
    assert np.allclose(left.center, [-20, 10, -30], atol=1e-12)
    assert np.array_equal(right.R, np.diag([1.0, -1, -1]))
    assert np.allclose(right.center, [0, 0, 500])
    # SIMPLE_PINHOLE: f both ways, principal point 0.5 px up-left; the world origin is on the axis
    assert np.array_equal(right.K, [[2559.81, 0, 1535.5], [0, 2559.81, 1151.5], [0, 0, 1]])
    assert np.allclose(right.project([[0.0, 0, 0]]), [[1535.5, 1151.5]])
    # SIMPLE_RADIAL's k is k1; the 6-decimal quaternion is normalised to a rotation
    assert np.array_equal(third.dist, [-0.0218531, 0, 0, 0, 0])
    assert np.abs(third.R @ third.R.T - np.eye(3)).max() < 1e-12
    assert np.allclose(third.t, [-0.737434, 1.02973, 3.74354])


def test_colmap_names_from_folders(tmp_path):
    """Frames of a rig in one folder per camera share their file names: the NAME with '/' as '_'."""
    (tmp_path / "cameras.txt").write_text(COLMAP_CAMERAS)
    images = COLMAP_IMAGES.replace("left.jpg", "rig1/camA/0001.jpg").replace(
        "right.png", "rig1/camB/0001.jpg"
    )
    (tmp_path / "images.txt").write_text(images)
    assert [c.name for c in read_cameras(tmp_path)] == ["rig1_camA_0001", "rig1_camB_0001", "P1180141"]
