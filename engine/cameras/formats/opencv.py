"""One OpenCV FileStorage file (YAML or XML) per camera: a folder of them, or a single file.

The names are those of OpenCV's calibration sample (``samples/cpp/tutorial_code/calib3d/
camera_calibration``): ``image_width``, ``image_height``, ``camera_matrix`` (3x3, OpenCV pixel
centres as here), ``distortion_coefficients`` (k1, k2, p1, p2[, k3]); the pose as
``cv::stereoCalibrate`` names it: ``R`` (3x3, or a 3-vector read as Rodrigues) and ``T``
(3-vector), world -> camera, mm by default. Read also: ``image_size`` = [width, height],
``cameraMatrix``/``K``, ``dist_coeffs``/``distCoeffs``/``D``, ``rvec``, ``tvec``/``t``. A file
saying ``fisheye_model: 1`` (the sample's flag, 0 for a pinhole) is a fisheye camera: its
distortion coefficients are then ``cv2.fisheye``'s k1, k2, k3, k4 (4x1, as the sample writes
them); a fisheye camera is written so, a pinhole without the flag. The camera's name is the
file's name without its suffix; a folder's files (``.yml``, ``.yaml``, ``.xml``) are read in
natural order of their names (``cam2`` before ``cam10``). Written: ``<name>.yml`` per camera in
a folder, or one camera in a file named ``.yml``/``.yaml``/``.xml``.
"""

from __future__ import annotations

import re
from pathlib import Path

from ...errors import CameraFormatError
from .common import (
    UNITS_MM,
    build,
    check_unique,
    fisheye_dist,
    image_size,
    numbers,
    opencv_dist,
    rotation_from_vector,
    rotation_matrix,
)
from .storage import SUFFIXES, Storage, dumps

DEFAULT_UNITS = "mm"
K_KEYS = ("camera_matrix", "cameraMatrix", "K")
DIST_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")
R_KEYS = ("R", "rvec")
T_KEYS = ("T", "tvec", "t")


def camera_files(folder) -> list:
    """The FileStorage files of ``folder``, in natural order of their names."""

    def key(p):
        return [int(s) if s.isdigit() else s.lower() for s in re.split(r"(\d+)", p.name)]

    files = [p for p in Path(folder).iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES]
    return sorted((p for p in files if not p.name.startswith(".")), key=key)


def read_one(path, units: str, size=None):
    store = Storage(path)
    where = store.where
    fisheye = store.number("fisheye_model") if store.has("fisheye_model") else 0.0
    if fisheye not in (0.0, 1.0):
        raise CameraFormatError(
            f"{where}: fisheye_model must be 0 (pinhole) or 1 (OpenCV's fisheye model), got {fisheye:g}"
        )
    kkey, dkey = store.first(K_KEYS), store.first(DIST_KEYS)
    rkey, tkey = store.first(R_KEYS), store.first(T_KEYS)
    for key, keys, what in ((kkey, K_KEYS, "intrinsics"), (dkey, DIST_KEYS, "distortion")):
        if key is None:
            raise CameraFormatError(f"{where}: no {what} ({' or '.join(keys)})")
    if rkey is None or tkey is None:
        raise CameraFormatError(
            f"{where}: no camera pose ({' or '.join(R_KEYS)} and {' or '.join(T_KEYS)}, world -> camera); "
            "a rig needs each camera's pose: add R (3x3 or a rotation vector) and T"
        )
    if store.has("image_width") and store.has("image_height"):
        w, h = image_size(store.number("image_width"), store.number("image_height"), where)
    elif store.has("image_size"):
        wh = numbers(store.array("image_size"), (2,), where, "image_size")
        w, h = image_size(wh[0], wh[1], where)
    elif size is not None:
        w, h = size
    else:
        raise CameraFormatError(
            f"{where}: no image size (image_width, image_height); "
            "give the image size (size=(W, H); --image-size WxH)"
        )
    K = numbers(store.array(kkey), (3, 3), where, kkey)
    if fisheye:
        dist, kb = None, fisheye_dist(store.array(dkey), where, f"{dkey} (fisheye_model: 1)")
    else:
        dist, kb = opencv_dist(store.array(dkey), where, dkey), None
    r = store.array(rkey)
    if r.size == 3:
        R = rotation_from_vector(numbers(r, (3,), where, rkey))
    else:
        R = rotation_matrix(r, where, rkey)
    t = numbers(store.array(tkey), (3,), where, tkey) * UNITS_MM[units]
    return build(Path(path).stem, w, h, K, R, t, dist, where, kb)


def read(path, units: str, size=None) -> list:
    path = Path(path)
    if path.is_dir():
        files = camera_files(path)
        if not files:
            raise CameraFormatError(f"OpenCV camera folder {path} holds no .yml, .yaml or .xml files")
        return check_unique([read_one(f, units, size) for f in files], str(path))
    return [read_one(path, units, size)]


def text(camera, units: str, suffix: str) -> str:
    size = [("image_width", int(camera.width)), ("image_height", int(camera.height))]
    if camera.is_fisheye:
        lens = [("fisheye_model", 1), ("camera_matrix", camera.K)]
        lens.append(("distortion_coefficients", camera.fisheye_dist.reshape(4, 1)))
    else:
        lens = [("camera_matrix", camera.K), ("distortion_coefficients", camera.dist.reshape(5, 1))]
    pose = [("R", camera.R), ("T", (camera.t / UNITS_MM[units]).reshape(3, 1))]
    return dumps(size + lens + pose, suffix)


def write(path, cameras, units: str) -> None:
    from ...io.atomic import atomic_files

    path = Path(path)
    if path.suffix.lower() in SUFFIXES and not path.is_dir():
        if len(cameras) != 1:
            raise CameraFormatError(
                f"{path}: one OpenCV file holds one camera, not {len(cameras)}; write to a folder instead"
            )
        if path.stem != cameras[0].name:
            raise CameraFormatError(
                f"{path}: the camera's name comes from the file's, so name the file "
                f"{cameras[0].name}{path.suffix}"
            )
        targets = {path: text(cameras[0], units, path.suffix)}
    else:
        if path.is_dir():
            ours = {f"{c.name}.yml" for c in cameras}
            stale = [p.name for p in camera_files(path) if p.name not in ours]
            if stale:
                raise CameraFormatError(
                    f"OpenCV camera folder {path} already holds {', '.join(stale[:3])}, which would be read "
                    "back as cameras too; remove them or write to an empty folder"
                )
        targets = {path / f"{c.name}.yml": text(c, units, ".yml") for c in cameras}
    with atomic_files(*targets) as tmps:
        for tmp, content in zip(tmps, targets.values()):
            Path(tmp).write_text(content, encoding="utf-8")
