"""A COLMAP text model: ``cameras.txt`` + ``images.txt`` in one folder (COLMAP's ``doc/format.rst``).

``cameras.txt``: ``CAMERA_ID MODEL WIDTH HEIGHT PARAMS...`` a line. ``images.txt``: two lines per
image, ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` (the world -> camera rotation as a
Hamilton quaternion, w first, and translation) and the image's 2-D points (ignored; may be
empty). ``#`` starts a comment. Each image is one engine camera, named after its NAME without
an image suffix and folders (``cam01.png`` -> ``cam01``; when two images would share a name, the
whole NAME with ``/`` as ``_``), in the file's order.

COLMAP puts the image origin at the corner of the top-left pixel (its centre is (0.5, 0.5));
the engine at its centre: cx, cy here = COLMAP's - 0.5. COLMAP's models read: SIMPLE_PINHOLE,
PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, and FULL_OPENCV with k4 = k5 = k6 = 0 (pinhole lenses);
OPENCV_FISHEYE (fx, fy, cx, cy, k1, k2, k3, k4) and its shorter forms SIMPLE_RADIAL_FISHEYE
(f, cx, cy, k), RADIAL_FISHEYE (f, cx, cy, k1, k2) and newer COLMAP's SIMPLE_FISHEYE
(f, cx, cy) and FISHEYE (fx, fy, cx, cy) without distortion terms, fisheye lenses: COLMAP's
``OpenCVFisheyeCameraModel`` maps the normalised point at ``r`` to ``theta_d / r`` times it with
``theta = atan r`` and ``theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8)``, the equidistant
model of ``cv2.fisheye`` and :mod:`engine.cameras.fisheye_lens`. The others (FOV,
THIN_PRISM_FISHEYE and beyond) are refused. Written: OPENCV (FULL_OPENCV when k3 is not 0) or,
for a fisheye, OPENCV_FISHEYE, one camera per image, and an empty ``points3D.txt`` so that COLMAP
can import the folder. A reconstruction's scale is arbitrary; its unit is taken to be mm unless
told.
"""

from __future__ import annotations

from pathlib import Path, PurePosixPath

from ...errors import CameraFormatError
from .common import (
    UNITS_MM,
    build,
    check_unique,
    image_size,
    num,
    numbers,
    quaternion,
    quaternion_from_rotation,
    read_text,
)

DEFAULT_UNITS = "mm"
FILES = ("cameras.txt", "images.txt", "points3D.txt")
#: Model -> its parameters in COLMAP's order (``src/colmap/sensor/models.h``).
MODELS = {
    "SIMPLE_PINHOLE": ("f", "cx", "cy"),
    "PINHOLE": ("fx", "fy", "cx", "cy"),
    "SIMPLE_RADIAL": ("f", "cx", "cy", "k1"),
    "RADIAL": ("f", "cx", "cy", "k1", "k2"),
    "OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"),
    "FULL_OPENCV": ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"),
    "OPENCV_FISHEYE": ("fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"),
    "SIMPLE_RADIAL_FISHEYE": ("f", "cx", "cy", "k1"),
    "RADIAL_FISHEYE": ("f", "cx", "cy", "k1", "k2"),
    "SIMPLE_FISHEYE": ("f", "cx", "cy"),
    "FISHEYE": ("fx", "fy", "cx", "cy"),
}
#: The models of a fisheye lens (OpenCV's fisheye model; the missing of k1..k4 are zero).
FISHEYE_MODELS = ("OPENCV_FISHEYE", "SIMPLE_RADIAL_FISHEYE", "RADIAL_FISHEYE", "SIMPLE_FISHEYE", "FISHEYE")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".exr", ".webp")


def _lines(path):
    """(line number, text) of the lines of ``path`` that are not comments, blank lines kept."""
    for k, line in enumerate(read_text(path, "COLMAP file").splitlines(), 1):
        line = line.strip()
        if not line.startswith("#"):
            yield k, line


def _id(text, where, what) -> int:
    try:
        return int(text)
    except ValueError:
        raise CameraFormatError(f"{where}: {what} must be a whole number, got {text!r}") from None


def _camera(tokens, where):
    if len(tokens) < 4:
        raise CameraFormatError(f"{where}: expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS...")
    model = tokens[1]
    if model not in MODELS:
        raise CameraFormatError(
            f"{where}: camera model {model} is not supported; the engine reads {', '.join(MODELS)} "
            "(FULL_OPENCV with k4 = k5 = k6 = 0): undistort the images or calibrate with OPENCV "
            "(OPENCV_FISHEYE for a fisheye lens)"
        )
    try:
        wh = float(tokens[2]), float(tokens[3])
    except ValueError:
        raise CameraFormatError(f"{where}: WIDTH and HEIGHT must be numbers") from None
    w, h = image_size(*wh, where)
    names = MODELS[model]
    if len(tokens) - 4 != len(names):
        raise CameraFormatError(
            f"{where}: {model} has {len(names)} parameters ({', '.join(names)}), got {len(tokens) - 4}"
        )
    try:
        values = [float(v) for v in tokens[4:]]
    except ValueError:
        raise CameraFormatError(f"{where}: the parameters must be numbers") from None
    p = dict(zip(names, numbers(values, (len(names),), where, "PARAMS")))
    fx, fy = p.get("fx", p.get("f")), p.get("fy", p.get("f"))
    K = [[fx, 0.0, p["cx"] - 0.5], [0.0, fy, p["cy"] - 0.5], [0.0, 0.0, 1.0]]
    if model in FISHEYE_MODELS:
        return w, h, K, None, [p.get(k, 0.0) for k in ("k1", "k2", "k3", "k4")]
    if any(p.get(k, 0.0) != 0.0 for k in ("k4", "k5", "k6")):
        raise CameraFormatError(
            f"{where}: FULL_OPENCV with k4, k5, k6 not 0 (the rational model) is not supported"
        )
    return w, h, K, [p.get(k, 0.0) for k in ("k1", "k2", "p1", "p2", "k3")], None


def _camera_names(image_names):
    """Engine names for COLMAP image NAMEs: without folders and an image suffix, or, when two would
    be the same, the whole NAME with ``/`` as ``_``."""

    def strip(n):
        return n[: -len(PurePosixPath(n).suffix)] if PurePosixPath(n).suffix.lower() in IMAGE_SUFFIXES else n

    short = [PurePosixPath(strip(n.replace("\\", "/"))).name for n in image_names]
    if len(set(short)) == len(short):
        return short
    return [strip(n.replace("\\", "/")).replace("/", "_") for n in image_names]


def read(folder, units: str, size=None) -> list:
    folder = Path(folder)
    for f in FILES[:2]:
        if not (folder / f).is_file():
            raise CameraFormatError(
                f"COLMAP folder {folder} has no {f} (a text model needs cameras.txt and images.txt)"
            )
    cams_path, images_path = folder / FILES[0], folder / FILES[1]
    intrinsics = {}
    for k, line in _lines(cams_path):
        if line:
            tokens = line.split()
            where = f"{cams_path}:{k}"
            cid = _id(tokens[0], where, "CAMERA_ID")
            if cid in intrinsics:
                raise CameraFormatError(f"{where}: CAMERA_ID {cid} is listed twice")
            intrinsics[cid] = _camera(tokens, where)
    images = []
    lines = _lines(images_path)
    for k, line in lines:
        if not line:
            continue
        where = f"{images_path}:{k}"
        tokens = line.split()
        if len(tokens) != 10:
            raise CameraFormatError(
                f"{where}: expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME (10 values), "
                f"got {len(tokens)}"
            )
        try:
            values = [float(v) for v in tokens[1:8]]
        except ValueError:
            raise CameraFormatError(f"{where}: QW QX QY QZ TX TY TZ must be numbers") from None
        R = quaternion(values[:4], where, "QW QX QY QZ")
        t = numbers(values[4:], (3,), where, "TX TY TZ") * UNITS_MM[units]
        cid = _id(tokens[8], where, "CAMERA_ID")
        if cid not in intrinsics:
            raise CameraFormatError(f"{where}: CAMERA_ID {cid} is not in cameras.txt")
        points = next(lines, (k + 1, ""))  # the second line of an image: its 2-D points
        if len(points[1].split()) % 3:
            raise CameraFormatError(
                f"{images_path}:{points[0]}: the points line of image {tokens[0]} is not (X, Y, POINT3D_ID) "
                "triples; each image needs two lines (the second empty when it has no points)"
            )
        images.append((tokens[9], R, t, intrinsics[cid], where))
    if not images:
        raise CameraFormatError(f"{images_path}: no images in it")
    names = _camera_names([im[0] for im in images])
    cams = [
        build(n, w, h, K, R, t, dist, where, kb)
        for n, (_, R, t, (w, h, K, dist, kb), where) in zip(names, images)
    ]
    return check_unique(cams, str(folder))


def texts(cameras, units: str):
    """(cameras.txt, images.txt, points3D.txt) texts."""
    scale = UNITS_MM[units]
    cams = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(cameras)}",
    ]
    images = [
        "# Image list with two lines of data per image:",
        "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
        "#   POINTS2D[] as (X, Y, POINT3D_ID)",
        f"# Number of images: {len(cameras)}, mean observations per image: 0",
    ]
    for k, c in enumerate(cameras, 1):
        params = [c.K[0, 0], c.K[1, 1], c.K[0, 2] + 0.5, c.K[1, 2] + 0.5]
        if c.is_fisheye:
            model, params = "OPENCV_FISHEYE", [*params, *c.fisheye_dist]
        elif c.dist[4] == 0.0:
            model, params = "OPENCV", [*params, *c.dist[:4]]
        else:
            model, params = "FULL_OPENCV", [*params, *c.dist, 0.0, 0.0, 0.0]
        cams.append(f"{k} {model} {c.width} {c.height} " + " ".join(num(v) for v in params))
        pose = [*quaternion_from_rotation(c.R), *(c.t / scale)]
        images += [f"{k} " + " ".join(num(v) for v in pose) + f" {k} {c.name}.png", ""]
    points = ["# 3D point list with one line of data per point:", "#   (none: cameras only)"]
    return tuple("\n".join(x) + "\n" for x in (cams, images, points))


def write(folder, cameras, units: str) -> None:
    from ...io.atomic import atomic_files

    folder = Path(folder)
    binary = [f for f in ("cameras.bin", "images.bin") if (folder / f).exists()]
    if binary:
        raise CameraFormatError(
            f"COLMAP folder {folder} holds a binary model ({binary[0]}), which COLMAP reads before a "
            "text one; write to another folder"
        )
    content = texts(cameras, units)
    with atomic_files(*(folder / f for f in FILES)) as tmps:
        for tmp, text in zip(tmps, content):
            Path(tmp).write_text(text, encoding="utf-8")
