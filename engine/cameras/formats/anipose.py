"""anipose / FreeMoCap ``calibration.toml`` (aniposelib's ``CameraGroup.dump`` and ``load``).

One table per camera (``[cam_0]``, ``[cam_1]``, ...; aniposelib writes ``cam_<index>``) holding
``name``, ``size = [width, height]`` px, ``matrix`` (3x3 K, OpenCV pixel centres as here),
``distortions`` (OpenCV's k1, k2, p1, p2, k3), ``rotation`` (Rodrigues vector, world -> camera)
and ``translation`` (world -> camera, in the unit of the board's square length: mm by default,
as anipose's and FreeMoCap's boards are given in mm). A ``[metadata]`` table is ignored. Tables
are read in file order (aniposelib sorts the table names, which is the same for up to ten
cameras); the engine's cameras come out under their ``name``. A camera with ``fisheye = true``
(aniposelib's ``FisheyeCamera``, projected by ``cv2.fisheye``) is a fisheye lens: its
``distortions`` are then OpenCV's fisheye k1, k2, k3, k4 (exactly four); it is written so too
(``fisheye`` after ``translation``, where aniposelib's ``get_dict`` puts it). Reading uses the
standard library's ``tomllib``; the writer is our own (a TOML subset aniposelib's ``toml.load``
reads).
"""

from __future__ import annotations

import json
import tomllib

from ...errors import CameraFormatError
from .common import (
    UNITS_MM,
    build,
    check_unique,
    fisheye_dist,
    image_size,
    num,
    numbers,
    opencv_dist,
    read_text,
    rotation_from_vector,
    vector_from_rotation,
)

DEFAULT_UNITS = "mm"
FIELDS = ("name", "size", "matrix", "distortions", "rotation", "translation")


def read(path, units: str, size=None) -> list:
    scale = UNITS_MM[units]
    text = read_text(path, "anipose calibration file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CameraFormatError(f"{path} is not valid TOML: {e}") from None
    cams = []
    for key, table in data.items():
        if key == "metadata":
            continue
        where = f"{path} [{key}]"
        if not isinstance(table, dict):
            raise CameraFormatError(f"{where}: expected a camera table ([{key}] with {', '.join(FIELDS)})")
        fisheye = table.get("fisheye", False)
        if not isinstance(fisheye, bool):
            raise CameraFormatError(f"{where}: fisheye must be true or false, got {fisheye!r}")
        missing = [f for f in FIELDS if f not in table]
        if missing:
            raise CameraFormatError(
                f"{where}: camera lacks {', '.join(missing)} (aniposelib writes {', '.join(FIELDS)})"
            )
        name = table["name"]
        if isinstance(name, bool) or not isinstance(name, (str, int)):
            raise CameraFormatError(f"{where}: name must be a string, got {name!r}")
        sz = table["size"]
        if not isinstance(sz, list) or len(sz) != 2:
            raise CameraFormatError(f"{where}: size must be [width, height] in px, got {sz!r}")
        w, h = image_size(sz[0], sz[1], where)
        K = numbers(table["matrix"], (3, 3), where, "matrix")
        if fisheye:
            dist, kb = None, fisheye_dist(table["distortions"], where, "distortions (fisheye k1..k4)")
        else:
            dist, kb = opencv_dist(table["distortions"], where, "distortions"), None
        R = rotation_from_vector(numbers(table["rotation"], (3,), where, "rotation (a Rodrigues vector)"))
        t = numbers(table["translation"], (3,), where, "translation") * scale
        cams.append(build(str(name), w, h, K, R, t, dist, where, kb))
    return check_unique(cams, str(path))


def _array(values) -> str:
    return "[" + ", ".join(num(v) for v in values) + "]"


def dumps(cameras, units: str) -> str:
    scale = UNITS_MM[units]
    lines = [
        "# Camera calibration in anipose's format (aniposelib CameraGroup), written by HandHull.",
        f"# rotation: Rodrigues vector, world -> camera; translation: world -> camera in {units}.",
    ]
    for k, c in enumerate(cameras):
        lines += [
            "",
            f"[cam_{k}]",
            f"name = {json.dumps(c.name)}",
            f"size = [{c.width}, {c.height}]",
            "matrix = [" + ", ".join(_array(row) for row in c.K) + "]",
            f"distortions = {_array(c.fisheye_dist if c.is_fisheye else c.dist)}",
            f"rotation = {_array(vector_from_rotation(c.R))}",
            f"translation = {_array(c.t / scale)}",
        ]
        if c.is_fisheye:
            lines.append("fisheye = true")
    return "\n".join(lines) + "\n"


def write(path, cameras, units: str) -> None:
    from ...io.atomic import write_text

    write_text(path, dumps(cameras, units))
