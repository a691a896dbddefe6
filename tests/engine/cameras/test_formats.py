"""Camera file formats (engine/cameras/formats): every format's round trip on a distorted 8-camera
rig, rotations against cv2.Rodrigues, the format guessed from the name, units, atomic writes and
refusals of bad calls. Hand-written files per format: test_formats_files.py; bad files:
test_formats_refusals.py; the command line: test_formats_cli.py."""

import os

import cv2
import numpy as np
import pytest

from engine.cameras.camera import make_camera, make_layout
from engine.cameras.formats import FOLDER_FORMATS, FORMATS, LABELS, guess_format, read_cameras, write_cameras
from engine.cameras.formats.common import (
    quaternion_from_rotation,
    rotation_from_quaternion,
    rotation_from_vector,
    vector_from_rotation,
)
from engine.errors import CameraFormatError, HandHullError, OutputError

#: Where each format writes the rig (a file, or a folder).
TARGETS = {
    "handhull": "cameras.json",
    "anipose": "calibration.toml",
    "easymocap": "easymocap",
    "opencv": "opencv",
    "colmap": "colmap",
}


def distorted_rig(count=8):
    """A sphere layout with per-camera focal lengths, principal points and all five lens terms
    (camera 1 with k3 = 0: COLMAP's OPENCV model; the others FULL_OPENCV)."""
    rng = np.random.default_rng(13)
    cams = []
    for k, c in enumerate(make_layout("sphere", count, 500.0, 1280, 720)):
        K = c.K.copy()
        K[0, 0] += rng.normal(0, 20)
        K[1, 1] += rng.normal(0, 20)
        K[:2, 2] += rng.normal(0, 5, size=2)
        d = rng.normal(size=5) * [0.1, 0.05, 0.002, 0.002, 0.02]
        if k == 0:
            d[4] = 0.0
        cams.append(make_camera(f"cam{k + 1:02d}", c.width, c.height, K, c.R, c.t, d))
    return cams


def assert_same(a, b, tol=1e-9):
    assert [c.name for c in a] == [c.name for c in b]
    for x, y in zip(a, b):
        assert (x.width, x.height) == (y.width, y.height)
        for f in ("K", "R", "t", "dist"):
            assert np.abs(getattr(x, f) - getattr(y, f)).max() <= tol, (x.name, f)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_of_every_format(fmt, tmp_path):
    cams = distorted_rig()
    path = tmp_path / TARGETS[fmt]
    write_cameras(path, cams, fmt)
    assert_same(read_cameras(path, fmt), cams)
    assert_same(read_cameras(path), cams)  # and the format guessed from what was written
    assert guess_format(path) == fmt


@pytest.mark.parametrize("fmt", ("anipose", "easymocap", "opencv", "colmap"))
@pytest.mark.parametrize("units", ("mm", "cm", "m"))
def test_round_trip_in_each_unit_and_the_unit_scales_the_file(fmt, units, tmp_path):
    cams = distorted_rig(3)
    path = tmp_path / TARGETS[fmt]
    write_cameras(path, cams, fmt, units=units)
    assert_same(read_cameras(path, fmt, units=units), cams)
    # read in another unit: the translations scale, nothing else
    other = "mm" if units == "m" else "m"
    ratio = {"mm": 1, "cm": 10, "m": 1000}
    back = read_cameras(path, fmt, units=other)
    for a, b in zip(cams, back):
        assert np.allclose(b.t, a.t * ratio[other] / ratio[units], rtol=1e-12)
        assert np.array_equal(a.K, b.K) or np.abs(a.K - b.K).max() < 1e-9


def test_easymocap_defaults_to_metres(tmp_path):
    cams = distorted_rig(2)
    write_cameras(tmp_path / "e", cams, "easymocap")
    text = (tmp_path / "e" / "extri.yml").read_text()
    t = cams[0].t / 1000.0
    # the first camera's T_ in metres, as EasyMocap writes it
    fs = cv2.FileStorage(str(tmp_path / "e" / "extri.yml"), cv2.FILE_STORAGE_READ)
    assert np.allclose(fs.getNode("T_cam01").mat().ravel(), t, rtol=1e-15, atol=0)
    assert "T_cam01: !!opencv-matrix" in text


def test_files_written_are_what_the_tools_read(tmp_path):
    """Each file's own reader: TOML for anipose, cv2.FileStorage for EasyMocap and OpenCV, and
    COLMAP's two-lines-per-image layout with the 0.5 px shift."""
    import tomllib

    cams = distorted_rig(2)
    write_cameras(tmp_path / "calibration.toml", cams)
    data = tomllib.loads((tmp_path / "calibration.toml").read_text())
    assert list(data) == ["cam_0", "cam_1"] and data["cam_1"]["name"] == "cam02"
    rvec = np.array(data["cam_1"]["rotation"])
    assert np.abs(cv2.Rodrigues(rvec)[0] - cams[1].R).max() < 1e-12
    assert data["cam_1"]["size"] == [1280, 720]

    write_cameras(tmp_path / "em", cams, "easymocap")
    intri = cv2.FileStorage(str(tmp_path / "em" / "intri.yml"), cv2.FILE_STORAGE_READ)
    names = intri.getNode("names")
    assert [names.at(i).string() for i in range(names.size())] == ["cam01", "cam02"]
    assert intri.getNode("H_cam02").real() == 720 and intri.getNode("W_cam02").real() == 1280
    assert intri.getNode("dist_cam02").mat().shape == (1, 5)
    extri = cv2.FileStorage(str(tmp_path / "em" / "extri.yml"), cv2.FILE_STORAGE_READ)
    assert np.abs(cv2.Rodrigues(extri.getNode("R_cam02").mat())[0] - cams[1].R).max() < 1e-12
    assert np.abs(extri.getNode("Rot_cam02").mat() - cams[1].R).max() == 0

    write_cameras(tmp_path / "cv", cams, "opencv")
    assert sorted(os.listdir(tmp_path / "cv")) == ["cam01.yml", "cam02.yml"]
    fs = cv2.FileStorage(str(tmp_path / "cv" / "cam02.yml"), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("camera_matrix").mat(), cams[1].K)
    assert fs.getNode("image_width").real() == 1280

    write_cameras(tmp_path / "col", cams, "colmap")
    assert sorted(os.listdir(tmp_path / "col")) == ["cameras.txt", "images.txt", "points3D.txt"]
    rows = [r for r in (tmp_path / "col" / "cameras.txt").read_text().splitlines() if not r.startswith("#")]
    first = rows[0].split()
    assert first[:4] == ["1", "OPENCV", "1280", "720"] and len(first) == 12
    assert float(first[6]) == pytest.approx(cams[0].K[0, 2] + 0.5, abs=1e-12)
    assert rows[1].split()[1] == "FULL_OPENCV" and len(rows[1].split()) == 16
    lines = (tmp_path / "col" / "images.txt").read_text().splitlines()
    body = [r for r in lines if not r.startswith("#")]
    assert body[0].split()[8:] == ["1", "cam01.png"] and body[1] == ""  # two lines per image


def test_rotation_conversions_agree_with_opencv():
    rng = np.random.default_rng(5)
    vecs = [rng.normal(size=3) for _ in range(200)]
    vecs += [np.array([np.pi, 0, 0]), np.array([0, 0, np.pi - 1e-9]), np.zeros(3), np.array([1e-12, 0, 0])]
    vecs += [np.pi * v / np.linalg.norm(v) for v in rng.normal(size=(20, 3))]  # exactly half turns
    for w in vecs:
        R = cv2.Rodrigues(w)[0]
        assert np.abs(rotation_from_vector(w) - R).max() < 1e-12
        back = vector_from_rotation(R)
        assert np.abs(cv2.Rodrigues(back)[0] - R).max() < 1e-9
        assert np.linalg.norm(back) <= np.pi + 1e-12
        q = quaternion_from_rotation(R)
        assert q[0] >= 0 and abs(np.linalg.norm(q) - 1) < 1e-12
        assert np.abs(rotation_from_quaternion(q) - R).max() < 1e-12


def test_quaternion_order_is_w_first():
    # 90 deg about z: (w, x, y, z) = (cos 45, 0, 0, sin 45)
    s = np.sqrt(0.5)
    assert np.allclose(rotation_from_quaternion([s, 0, 0, s]), [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert np.allclose(quaternion_from_rotation(np.diag([1.0, -1, -1])), [0, 1, 0, 0])


@pytest.mark.parametrize(
    "name, fmt",
    [
        ("cameras.json", "handhull"),
        ("a/calibration.toml", "anipose"),
        ("rig/intri.yml", "easymocap"),
        ("rig/extri.yml", "easymocap"),
        ("model/cameras.txt", "colmap"),
        ("model/images.txt", "colmap"),
        ("cam01.yml", "opencv"),
        ("cam01.YAML", "opencv"),
        ("cam01.xml", "opencv"),
    ],
)
def test_the_format_is_guessed_from_the_name(name, fmt, tmp_path):
    assert guess_format(tmp_path / name) == fmt


def test_folders_are_guessed_from_their_files(tmp_path):
    assert set(LABELS) == set(FORMATS) and set(FOLDER_FORMATS) < set(FORMATS)
    cams = distorted_rig(2)
    for fmt in ("easymocap", "opencv", "colmap"):
        write_cameras(tmp_path / fmt, cams, fmt)
        assert guess_format(tmp_path / fmt) == fmt and (tmp_path / fmt).is_dir()
    # a member file names its folder, for reading and for writing
    assert_same(read_cameras(tmp_path / "easymocap" / "extri.yml"), cams)
    write_cameras(tmp_path / "new" / "images.txt", cams)
    assert_same(read_cameras(tmp_path / "new"), cams)
    (tmp_path / "bin").mkdir()
    (tmp_path / "bin" / "cameras.bin").write_bytes(b"\0")
    with pytest.raises(CameraFormatError, match="binary COLMAP model.*model_converter"):
        guess_format(tmp_path / "bin")
    (tmp_path / "empty").mkdir()
    for path in (tmp_path / "empty", tmp_path / "not_yet", tmp_path / "cams.csv"):
        with pytest.raises(
            CameraFormatError, match="cannot tell the camera format.*easymocap, opencv, colmap"
        ):
            guess_format(path)


def test_an_opencv_file_holds_one_camera(tmp_path):
    cams = distorted_rig(2)
    write_cameras(tmp_path / "cam02.xml", cams[1:])
    assert "<opencv_storage>" in (tmp_path / "cam02.xml").read_text()
    assert_same(read_cameras(tmp_path / "cam02.xml"), cams[1:])
    with pytest.raises(CameraFormatError, match="one OpenCV file holds one camera, not 2; write to a folder"):
        write_cameras(tmp_path / "both.yml", cams)
    with pytest.raises(CameraFormatError, match="name the file cam01.yml"):
        write_cameras(tmp_path / "front.yml", cams[:1])


def test_opencv_folders_keep_natural_order(tmp_path):
    base = distorted_rig(1)[0]
    names = ["cam2", "cam10", "cam1"]
    cams = [make_camera(n, base.width, base.height, base.K, base.R, base.t, base.dist) for n in names]
    write_cameras(tmp_path / "cv", cams, "opencv")
    assert [c.name for c in read_cameras(tmp_path / "cv", "opencv")] == ["cam1", "cam2", "cam10"]


def test_an_opencv_folder_with_other_cameras_is_not_written_into(tmp_path):
    cams = distorted_rig(3)
    write_cameras(tmp_path / "cv", cams, "opencv")
    with pytest.raises(CameraFormatError, match="already holds cam03.yml.*read back as cameras"):
        write_cameras(tmp_path / "cv", cams[:2], "opencv")
    write_cameras(tmp_path / "cv", cams, "opencv")  # the same cameras again: rewritten in place
    assert_same(read_cameras(tmp_path / "cv"), cams)


def test_a_folder_format_is_written_whole_or_not_at_all(tmp_path):
    cams = distorted_rig(2)
    folder = tmp_path / "col"
    (folder / "images.txt").mkdir(parents=True)  # in the way of the second file
    with pytest.raises(OutputError):
        write_cameras(folder, cams, "colmap")
    assert sorted(os.listdir(folder)) == ["images.txt"]  # no cameras.txt, no temporary left
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError, match="afile is a file"):
        write_cameras(tmp_path / "afile" / "em", cams, "easymocap")
    assert sorted(os.listdir(tmp_path)) == ["afile", "col"]
    # a refused camera leaves nothing either
    bad = [*cams, make_camera("a.b", 64, 48, np.diag([50.0, 50, 1]), np.eye(3), [0, 0, 100.0])]
    with pytest.raises(CameraFormatError, match="'a.b' has a '.'"):
        write_cameras(tmp_path / "em2", bad, "easymocap")
    assert not (tmp_path / "em2").exists()


def test_bad_calls_are_refused(tmp_path):
    cams = distorted_rig(2)
    with pytest.raises(CameraFormatError, match="unknown camera format 'fbx'; use one of handhull, anipose"):
        read_cameras(tmp_path / "c.json", "fbx")
    with pytest.raises(CameraFormatError, match="unknown camera format"):
        write_cameras(tmp_path / "c.json", cams, "fbx")
    with pytest.raises(CameraFormatError, match="anipose camera file .*missing.toml does not exist"):
        read_cameras(tmp_path / "missing.toml")
    with pytest.raises(CameraFormatError, match="colmap camera folder .*nowhere does not exist"):
        read_cameras(tmp_path / "nowhere", "colmap")
    with pytest.raises(CameraFormatError, match="unknown unit 'inch'; use one of mm, cm, m"):
        write_cameras(tmp_path / "c.toml", cams, units="inch")
    with pytest.raises(CameraFormatError, match="cameras.json is always in mm"):
        write_cameras(tmp_path / "c.json", cams, units="m")
    for bad in ([], None, [cams[0], "cam"]):
        with pytest.raises(CameraFormatError, match="needs a non-empty list of cameras"):
            write_cameras(tmp_path / "c.toml", bad)
    with pytest.raises(CameraFormatError, match="two cameras are named 'cam01'"):
        write_cameras(tmp_path / "c.toml", [cams[0], cams[0]])
    assert sorted(os.listdir(tmp_path)) == []
    assert issubclass(CameraFormatError, HandHullError)
