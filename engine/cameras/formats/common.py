"""What the camera-file formats share: units, rotation conversions, checked numbers and lens terms
(OpenCV's pinhole k1, k2, p1, p2, k3 and its fisheye k1..k4), building a validated
:class:`~engine.cameras.camera.Camera` with the file named in every error.

Rotations are (3, 3) float64 world -> camera matrices; a rotation vector (Rodrigues, as
``cv2.Rodrigues``) is (3,) rad, its length the angle in [0, pi]; a quaternion is (4,) in Hamilton
order ``(w, x, y, z)``, as COLMAP and Eigen write it. Translations are scaled by ``scale``, the
millimetres in one unit of the file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ...errors import CameraError, CameraFormatError
from ..camera import Camera, make_camera

#: Length units a file's translations may be in, as millimetres per unit.
UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
#: How far a file's rotation matrix may be from orthonormal before it is refused (max |R R^T - I|):
#: 6-decimal files (EasyMocap writes ``%.6f``) are off by about 1e-6; they are re-orthonormalised.
ROTATION_TOL = 1e-4
#: How far a quaternion's length may be from 1 before it is refused (COLMAP writes 17 digits;
#: hand-written ones 6); it is normalised.
QUATERNION_TOL = 1e-3
#: Lens terms the engine represents: OpenCV's k1, k2, p1, p2, k3. Longer OpenCV vectors (8, 12 or
#: 14 terms: rational, thin prism, tilt) are accepted only when the extra terms are all zero.
OPENCV_DIST_SIZES = (0, 4, 5, 8, 12, 14)


def unit_scale(units, default: str, fmt: str) -> float:
    """Millimetres per unit of the file's translations (``units`` None: the format's ``default``)."""
    units = default if units is None else units
    if units not in UNITS_MM:
        raise CameraFormatError(
            f"{fmt} translations: unknown unit {units!r}; use one of {', '.join(UNITS_MM)}"
        )
    return UNITS_MM[units]


def read_text(path, what: str) -> str:
    """The UTF-8 text of ``path`` (a ``what`` file), refused clearly when missing or not text."""
    path = Path(path)
    if not path.is_file():
        raise CameraFormatError(
            f"{what} {path} does not exist" + (" (it is a folder)" if path.is_dir() else "")
        )
    try:
        return path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise CameraFormatError(f"{what} {path} is not a UTF-8 text file") from None


def numbers(value, shape, where: str, field: str) -> np.ndarray:
    """``value`` as float64 of ``shape`` (any layout of the same count is reshaped: OpenCV files
    write vectors as 3x1 or 1x3), finite, else :class:`CameraFormatError` naming ``field``."""
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CameraFormatError(f"{where}: {field} must be numbers, shape {shape}") from None
    if a.size != math.prod(shape):
        raise CameraFormatError(f"{where}: {field} has {a.size} values, expected {math.prod(shape)} {shape}")
    if not np.isfinite(a).all():
        raise CameraFormatError(f"{where}: {field} contains NaN or infinity; recalibrate or fix the file")
    return a.reshape(shape)


def image_size(width, height, where: str):
    """(width, height) as ints from numbers that must be whole (a TOML or YAML file may say 640.0)."""
    out = []
    for key, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise CameraFormatError(f"{where}: image {key} must be a number of pixels, got {v!r}")
        if not (math.isfinite(v) and float(v).is_integer()):
            raise CameraFormatError(f"{where}: image {key} must be a whole number of pixels, got {v!r}")
        out.append(int(v))
    return tuple(out)


def opencv_dist(value, where: str, field: str) -> np.ndarray:
    """OpenCV distortion coefficients -> (5,) k1, k2, p1, p2, k3 (missing trailing terms zero)."""
    try:
        d = np.array(value, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise CameraFormatError(f"{where}: {field} must be a list of numbers") from None
    if d.size not in OPENCV_DIST_SIZES:
        raise CameraFormatError(
            f"{where}: {field} has {d.size} terms; OpenCV's models have 4, 5, 8, 12 or 14 "
            "(k1, k2, p1, p2[, k3, ...])"
        )
    if not np.isfinite(d).all():
        raise CameraFormatError(f"{where}: {field} contains NaN or infinity; recalibrate or fix the file")
    if d.size > 5 and np.any(d[5:] != 0):
        raise CameraFormatError(
            f"{where}: {field} uses OpenCV's rational/thin-prism terms (k4.. nonzero); the engine "
            "models only k1, k2, p1, p2, k3: recalibrate without CALIB_RATIONAL_MODEL"
        )
    return np.concatenate([d[:5], np.zeros(5 - min(d.size, 5))])


def fisheye_dist(value, where: str, field: str) -> np.ndarray:
    """OpenCV fisheye coefficients (``cv2.fisheye``: exactly k1, k2, k3, k4) -> (4,)."""
    try:
        d = np.array(value, dtype=np.float64).ravel()
    except (TypeError, ValueError):
        raise CameraFormatError(f"{where}: {field} must be a list of numbers") from None
    if d.size != 4:
        raise CameraFormatError(
            f"{where}: {field} has {d.size} terms; a fisheye camera (OpenCV's fisheye model) has 4: "
            "k1, k2, k3, k4"
        )
    if not np.isfinite(d).all():
        raise CameraFormatError(f"{where}: {field} contains NaN or infinity; recalibrate or fix the file")
    return d


# -- rotations ---------------------------------------------------------------------------------


def rotation_from_quaternion(q) -> np.ndarray:
    """Unit quaternion (4,) ``(w, x, y, z)`` (Hamilton) -> (3, 3) rotation."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def quaternion_from_rotation(r) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (4,) ``(w, x, y, z)`` with ``w >= 0`` (Shepperd's method:
    the largest of the four squared terms is divided by, so it is accurate at every angle)."""
    r = np.asarray(r, dtype=np.float64)
    tr = np.trace(r)
    diag = (tr, r[0, 0], r[1, 1], r[2, 2])
    k = int(np.argmax(diag))
    if k == 0:
        s = 2 * math.sqrt(1 + tr)
        q = [s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif k == 1:
        s = 2 * math.sqrt(max(1 + r[0, 0] - r[1, 1] - r[2, 2], 0.0))
        q = [(r[2, 1] - r[1, 2]) / s, s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif k == 2:
        s = 2 * math.sqrt(max(1 + r[1, 1] - r[0, 0] - r[2, 2], 0.0))
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2 * math.sqrt(max(1 + r[2, 2] - r[0, 0] - r[1, 1], 0.0))
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_from_vector(w) -> np.ndarray:
    """Rotation vector (3,) rad (Rodrigues, as ``cv2.Rodrigues``) -> (3, 3) rotation."""
    w = np.asarray(w, dtype=np.float64)
    th = float(np.linalg.norm(w))
    if th == 0.0:
        return np.eye(3)
    return rotation_from_quaternion(np.concatenate([[math.cos(th / 2)], math.sin(th / 2) * w / th]))


def vector_from_rotation(r) -> np.ndarray:
    """(3, 3) rotation -> rotation vector (3,) rad, angle in [0, pi] (the inverse of
    :func:`rotation_from_vector`, through the quaternion so that it holds near 0 and pi)."""
    q = quaternion_from_rotation(r)
    s = float(np.linalg.norm(q[1:]))
    if s == 0.0:
        return np.zeros(3)
    return 2 * math.atan2(s, q[0]) * q[1:] / s


def rotation_matrix(value, where: str, field: str) -> np.ndarray:
    """A file's (3, 3) rotation matrix: refused beyond :data:`ROTATION_TOL` of a rotation, else
    projected onto the nearest rotation (SVD)."""
    m = numbers(value, (3, 3), where, field)
    if np.abs(m @ m.T - np.eye(3)).max() > ROTATION_TOL or np.linalg.det(m) < 0:
        raise CameraFormatError(f"{where}: {field} is not a rotation matrix (orthonormal, det +1)")
    u, _, vt = np.linalg.svd(m)
    return u @ vt


def quaternion(value, where: str, field: str) -> np.ndarray:
    """A file's quaternion ``(w, x, y, z)`` -> (3, 3) rotation; refused unless of unit length
    within :data:`QUATERNION_TOL`."""
    q = numbers(value, (4,), where, field)
    if abs(float(np.linalg.norm(q)) - 1.0) > QUATERNION_TOL:
        raise CameraFormatError(
            f"{where}: quaternion {field} has length {np.linalg.norm(q):.6g}, not 1; fix the file"
        )
    return rotation_from_quaternion(q)


# -- cameras -----------------------------------------------------------------------------------


def build(name, width, height, K, R, t, dist, where: str, fisheye=None) -> Camera:
    """:func:`~engine.cameras.camera.make_camera` with ``where`` (the file) put before its message;
    ``fisheye`` (k1..k4, :func:`fisheye_dist`) makes a fisheye camera (``dist`` then None)."""
    lens = "pinhole" if fisheye is None else "fisheye"
    try:
        return make_camera(name, width, height, K, R, t, dist, lens=lens, fisheye_dist=fisheye)
    except CameraError as e:
        raise CameraFormatError(f"{where}: {e}") from None


def check_unique(cameras, where: str) -> list:
    names = [c.name for c in cameras]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CameraFormatError(f"{where}: two cameras are named {dup[0]!r}; names must be unique")
    if not cameras:
        raise CameraFormatError(f"{where}: no cameras in it")
    return cameras


def check_cameras(cameras, fmt: str) -> list:
    """Cameras to write: a non-empty sequence of :class:`Camera` with unique names."""
    cameras = list(cameras) if isinstance(cameras, (list, tuple)) else None
    if not cameras or not all(isinstance(c, Camera) for c in cameras):
        raise CameraFormatError(f"{fmt}: write_cameras needs a non-empty list of cameras")
    return check_unique(cameras, fmt)


def num(x) -> str:
    """A float as text that reads back to the same float (17 significant digits at most)."""
    return repr(float(x))
