"""Bad camera files of each format are refused with one CameraFormatError saying what is wrong
and how to fix it: missing files and fields, models the engine cannot represent, mismatched
intri/extri, NaN, broken syntax. The valid files mutated here are those of test_formats_files.py."""

import pytest

from engine.cameras.formats import read_cameras
from engine.errors import CameraFormatError
from tests.engine.cameras.test_formats_files import (
    ANIPOSE,
    COLMAP_CAMERAS,
    COLMAP_IMAGES,
    EXTRI,
    INTRI,
    OPENCV_XML,
    OPENCV_YML,
)


def _refused(path, match, **kw):
    with pytest.raises(CameraFormatError, match=match) as e:
        read_cameras(path, **kw)
    assert "\n" not in str(e.value)
    return str(e.value)


ANIPOSE_CASES = {
    "not_toml": (ANIPOSE.replace("[cam_1]", "[cam_1"), r"is not valid TOML"),
    "no_translation": (
        ANIPOSE.replace("translation = [ 10.0, 20.0, 30.0,]\n", ""),
        r"\[cam_1\]: camera lacks translation",
    ),
    # a fisheye camera's distortions are cv2.fisheye's four k1..k4: B's five pinhole terms are not
    "fisheye_five_terms": (
        ANIPOSE.replace('name = "B"', 'name = "B"\nfisheye = true'),
        r"\[cam_1\]: distortions \(fisheye k1..k4\) has 5 terms; a fisheye camera .* has 4: k1, k2, k3, k4",
    ),
    "fisheye_not_bool": (
        ANIPOSE.replace('name = "B"', 'name = "B"\nfisheye = "yes"'),
        r"\[cam_1\]: fisheye must be true or false, got 'yes'",
    ),
    "nan": (ANIPOSE.replace("1000.0, 359.5", "nan, 359.5"), r"\[cam_0\]: matrix contains NaN or infinity"),
    "rational": (
        ANIPOSE.replace("0.0, 0.0, 0.0,]\nrotation", "0.0, 0.0, 0.0, 0.2, 0.0, 0.0,]\nrotation"),
        r"distortions uses OpenCV's rational.*CALIB_RATIONAL_MODEL",
    ),
    "seven_terms": (
        ANIPOSE.replace("0.0, 0.0, 0.0,]\nrotation", "0.0, 0.0, 0.0, 0.0, 0.0,]\nrotation"),
        r"has 7 terms",
    ),
    "rotation_3x3": (
        ANIPOSE.replace(
            "rotation = [ 1.5707963267948966, 0.0, 0.0,]", "rotation = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]"
        ),
        r"rotation \(a Rodrigues vector\) has 9 values, expected 3",
    ),
    "size": (ANIPOSE.replace("size = [ 640, 480,]", "size = [ 640.5, 480,]"), r"whole number of pixels"),
    "duplicate": (ANIPOSE.replace('name = "B"', 'name = "A"'), r"two cameras are named 'A'"),
    "bad_name": (ANIPOSE.replace('name = "B"', 'name = "cam B"'), r"\[cam_1\]: camera name 'cam B' must be"),
    "no_cameras": ("[metadata]\nadjusted = false\n", r"no cameras in it"),
    "not_a_table": ('title = "rig"\n' + ANIPOSE, r"\[title\]: expected a camera table"),
    "translation_in_um": (
        ANIPOSE.replace("[ 10.0, 20.0, 30.0,]", "[ 1e7, 0, 0,]"),
        r"beyond 1e\+06 mm \(t in mm",
    ),
}


@pytest.mark.parametrize("case", ANIPOSE_CASES)
def test_bad_anipose_files(case, tmp_path):
    text, match = ANIPOSE_CASES[case]
    (tmp_path / "calibration.toml").write_text(text)
    msg = _refused(tmp_path / "calibration.toml", match)
    assert "calibration.toml" in msg


def test_anipose_file_that_is_not_text(tmp_path):
    (tmp_path / "calibration.toml").write_bytes(b"\xff\xfe\x00binary")
    _refused(tmp_path / "calibration.toml", "is not a UTF-8 text file")


EASYMOCAP_CASES = {
    "mismatched": (
        INTRI,
        EXTRI.replace('  - "02"\r\n', "", 1),
        r"intri.yml lists 2 cameras and extri.yml 1; only in intri.yml: 02; both must list the same",
    ),
    "no_K": (INTRI.replace("K_02:", "Kx_02:"), EXTRI, r"intri.yml \(camera '02'\)|camera '02' lacks K_02"),
    "no_dist": (INTRI.replace("dist_01:", "distx_01:"), EXTRI, r"camera '01' lacks dist_01 or D_01"),
    "no_T": (INTRI, EXTRI.replace("T_02:", "Tx_02:"), r"camera '02' lacks T_02"),
    "no_rotation": (
        INTRI,
        EXTRI.replace("R_02:", "Rx_02:").replace("Rot_02:", "Rotx_02:"),
        r"lacks R_02 or Rot_02",
    ),
    "disagree": (
        INTRI,
        EXTRI.replace("data: [0.000000, 3.141593, 0.000000]", "data: [0.000000, 3.041593, 0.000000]"),
        r"R_02 \(rotation vector\) and Rot_02 \(matrix\) disagree by 5.73 deg",
    ),
    "nan": (
        INTRI,
        EXTRI.replace("[0.100000, 0.200000, 3.000000]", "[0.100000, .nan, 3.000000]"),
        r"T_01 contains NaN",
    ),
    "no_names": (INTRI.replace("names:", "cams:"), EXTRI, r"intri.yml: no 'names' list of cameras"),
    "twice": (INTRI.replace('  - "02"', '  - "01"', 1), EXTRI, r"camera '01' is listed twice"),
    "broken": (
        INTRI.replace("rows: 3\r\n  cols: 3", "rows: [3\r\n  cols: 3", 1),
        EXTRI,
        r"is not an OpenCV FileStorage file .* \(line 8: Incorrect indentation\)",
    ),
    "not_rotation": (
        INTRI,
        EXTRI.replace("R_02:", "Rx_02:").replace("data: [-1.000000, 0.000000", "data: [-2.000000, 0.000000"),
        r"Rot_02 is not a rotation matrix",
    ),
}


@pytest.mark.parametrize("case", EASYMOCAP_CASES)
def test_bad_easymocap_folders(case, tmp_path):
    intri, extri, match = EASYMOCAP_CASES[case]
    (tmp_path / "intri.yml").write_bytes(intri.encode())
    (tmp_path / "extri.yml").write_bytes(extri.encode())
    _refused(tmp_path, match, size=(640, 480))


def test_easymocap_needs_both_files_and_a_size(tmp_path):
    (tmp_path / "intri.yml").write_bytes(INTRI.encode())
    _refused(tmp_path, r"has no extri.yml \(it needs intri.yml and extri.yml\)", fmt="easymocap")
    (tmp_path / "extri.yml").write_bytes(EXTRI.encode())
    _refused(
        tmp_path,
        r"camera '02'\): no image size \(H_02, W_02\).*"
        r"give the image size \(size=\(W, H\); --image-size WxH\)",
    )


OPENCV_CASES = {
    "no_pose": (OPENCV_YML.split("R: !!")[0], r"no camera pose \(R or rvec and T or tvec.*add R"),
    # fisheye_model: 1 with the file's five pinhole terms: cv2.fisheye's model has four
    "fisheye_five_terms": (
        OPENCV_YML.replace("fisheye_model: 0", "fisheye_model: 1"),
        r"distortion_coefficients \(fisheye_model: 1\) has 5 terms; a fisheye camera",
    ),
    "fisheye_model_2": (
        OPENCV_YML.replace("fisheye_model: 0", "fisheye_model: 2"),
        r"fisheye_model must be 0 \(pinhole\) or 1 \(OpenCV's fisheye model\), got 2",
    ),
    "no_K": (
        OPENCV_YML.replace("camera_matrix:", "matrix:"),
        r"no intrinsics \(camera_matrix or cameraMatrix or K\)",
    ),
    "no_size": (OPENCV_YML.replace("image_width: 640\n", ""), r"no image size \(image_width, image_height\)"),
    "K_shape": (
        OPENCV_YML.replace(
            "cols: 3\n   dt: d\n   data: [ 500., 0., 319.5, 0., 505., 239.5, 0., 0., 1. ]",
            "cols: 2\n   dt: d\n   data: [ 500., 0., 319.5, 0., 505., 239.5 ]",
        ),
        r"camera_matrix has 6 values, expected 9",
    ),
    "R_4_values": (
        OPENCV_YML.split("R: !!")[0]
        + "R: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n   data: [ 1., 0., 0., 1. ]\n"
        + "T: [ 50, 0, 800 ]\n",
        r"R has 4 values, expected 9",
    ),
    "inf": (OPENCV_YML.replace("[ 50., 0., 800. ]", "[ 50., .inf, 800. ]"), r"T contains NaN or infinity"),
    "text": (OPENCV_YML.replace("image_width: 640", "image_width: wide"), r"image_width must hold numbers"),
    "garbage": (
        "%YAML:1.0\n---\nK: [1, 2\n",
        r"is not an OpenCV FileStorage file .*\(line 3: Missing , between",
    ),
    "skew": (
        OPENCV_YML.replace("[ 500., 0., 319.5", "[ 500., 3., 319.5"),
        r"K must be \[\[fx, 0, cx\].*no skew",
    ),
}


@pytest.mark.parametrize("case", OPENCV_CASES)
def test_bad_opencv_files(case, tmp_path):
    text, match = OPENCV_CASES[case]
    (tmp_path / "left.yml").write_text(text)
    assert "left.yml" in _refused(tmp_path / "left.yml", match)


def test_opencv_xml_refusal_and_empty_folder(tmp_path):
    (tmp_path / "a.xml").write_text(OPENCV_XML.replace("<tvec>50. 0. 800.</tvec>", "<tvec>50. 0.</tvec>"))
    _refused(tmp_path / "a.xml", r"tvec has 2 values, expected 3")
    (tmp_path / "empty").mkdir()
    _refused(tmp_path / "empty", r"holds no .yml, .yaml or .xml files", fmt="opencv")


COLMAP_CASES = {
    # fisheye models other than OpenCV's (and its shorter forms) are not the engine's lens
    "thin_prism_fisheye": (
        COLMAP_CAMERAS.replace("4 OPENCV 641 481 500 501", "4 THIN_PRISM_FISHEYE 641 481 500 501"),
        COLMAP_IMAGES,
        r"cameras.txt:7: camera model THIN_PRISM_FISHEYE is not supported; the engine reads SIMPLE_PINHOLE, "
        r"PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV, OPENCV_FISHEYE, .*\(OPENCV_FISHEYE for a",
    ),
    "fov": (
        COLMAP_CAMERAS.replace(
            "4 OPENCV 641 481 500 501 320.5 240.5 -0.1 0.01 0.001 0.002",
            "4 FOV 641 481 500 501 320.5 240.5 0.9",
        ),
        COLMAP_IMAGES,
        r"cameras.txt:7: camera model FOV is not supported",
    ),
    "fisheye_params": (
        COLMAP_CAMERAS.replace(
            "4 OPENCV 641 481 500 501 320.5 240.5 -0.1 0.01 0.001 0.002",
            "4 OPENCV_FISHEYE 641 481 500 501 320.5 240.5 -0.1 0.01 0.001",
        ),
        COLMAP_IMAGES,
        r"OPENCV_FISHEYE has 8 parameters \(fx, fy, cx, cy, k1, k2, k3, k4\), got 7",
    ),
    "params": (
        COLMAP_CAMERAS.replace(" -0.0218531", ""),
        COLMAP_IMAGES,
        r"SIMPLE_RADIAL has 4 parameters \(f, cx, cy, k1\), got 3",
    ),
    "rational": (
        COLMAP_CAMERAS + "5 FULL_OPENCV 640 480 500 500 320 240 0 0 0 0 0 0.1 0 0\n",
        COLMAP_IMAGES,
        r"FULL_OPENCV with k4, k5, k6 not 0",
    ),
    "unknown_camera": (
        COLMAP_CAMERAS,
        COLMAP_IMAGES.replace("500 1 right.png", "500 9 right.png"),
        r"CAMERA_ID 9 is not in cameras.txt",
    ),
    "quaternion": (
        COLMAP_CAMERAS,
        COLMAP_IMAGES.replace("2 0 1 0 0 0 0 500", "2 0 1 0.5 0 0 0 500"),
        r"quaternion QW QX QY QZ has length 1.11803",
    ),
    "nan": (
        COLMAP_CAMERAS,
        COLMAP_IMAGES.replace("10 20 30 4", "10 nan 30 4"),
        r"images.txt:5: TX TY TZ contains NaN",
    ),
    "no_points_line": (
        COLMAP_CAMERAS,
        COLMAP_IMAGES.replace("right.png\n\n", "right.png\n"),
        r"points line of image 2 is not .* triples; each image needs two lines",
    ),
    "name_with_space": (
        COLMAP_CAMERAS,
        COLMAP_IMAGES.replace("left.jpg", "left view.jpg"),
        r"images.txt:5: expected IMAGE_ID .* \(10 values\), got 11",
    ),
    "twice": (COLMAP_CAMERAS + "4 PINHOLE 10 10 5 5 5 5\n", COLMAP_IMAGES, r"CAMERA_ID 4 is listed twice"),
    "camera_id": (
        COLMAP_CAMERAS.replace("4 OPENCV", "four OPENCV"),
        COLMAP_IMAGES,
        r"CAMERA_ID must be a whole number, got 'four'",
    ),
    "no_images": (COLMAP_CAMERAS, "# nothing\n", r"images.txt: no images in it"),
    "width": (
        COLMAP_CAMERAS.replace("641 481", "641.5 481"),
        COLMAP_IMAGES,
        r"image width must be a whole number",
    ),
    "principal_point": (
        COLMAP_CAMERAS.replace("320.5 240.5", "3200.5 240.5"),
        COLMAP_IMAGES,
        r"principal point \(3200, 240\) px is more than one image size",
    ),
}


@pytest.mark.parametrize("case", COLMAP_CASES)
def test_bad_colmap_models(case, tmp_path):
    cams, images, match = COLMAP_CASES[case]
    (tmp_path / "cameras.txt").write_text(cams)
    (tmp_path / "images.txt").write_text(images)
    _refused(tmp_path, match)


def test_colmap_needs_both_files(tmp_path):
    (tmp_path / "cameras.txt").write_text(COLMAP_CAMERAS)
    _refused(tmp_path, r"has no images.txt \(a text model needs cameras.txt and images.txt\)")
