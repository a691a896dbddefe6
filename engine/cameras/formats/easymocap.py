"""EasyMocap's ``intri.yml`` + ``extri.yml`` in one folder (OpenCV FileStorage YAML, as
``easymocap/mytools/camera_utils.py`` reads and writes them).

``intri.yml``: ``names`` (the cameras, in order), and per camera ``K_<name>`` (3x3, OpenCV pixel
centres as here), ``dist_<name>`` (1x5 k1, k2, p1, p2, k3; ``D_<name>`` is read too) and
``H_<name>``, ``W_<name>`` (image size, px; EasyMocap's calibration leaves them out, so a size
may be given for cameras without one). ``extri.yml``: ``names`` and per camera ``R_<name>``
(Rodrigues vector, world -> camera; EasyMocap reads this one), ``Rot_<name>`` (the same as a
3x3 matrix; used when ``R_`` is absent, checked against it when both are there) and
``T_<name>`` (3x1 world -> camera translation, metres by default: EasyMocap's chessboard grid is
in metres). Both files must list the same cameras. EasyMocap has no fisheye flag in these files
(its ``dist_`` is always ``cv2.projectPoints``'s pinhole k1, k2, p1, p2, k3; ``UndistortFisheye``
in ``camera_utils.py`` is a helper a script must call itself), so a fisheye camera is not
written here: the refusal names the formats that can hold it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import CameraFormatError
from .common import (
    UNITS_MM,
    build,
    check_unique,
    image_size,
    numbers,
    opencv_dist,
    rotation_from_vector,
    rotation_matrix,
    vector_from_rotation,
)
from .storage import Storage, dumps

DEFAULT_UNITS = "m"
FILES = ("intri.yml", "extri.yml")
#: Largest angle (rad) between a camera's R_ and Rot_ before the file is refused as inconsistent:
#: EasyMocap writes 6 decimals, about 1e-6 rad apart.
AGREE_RAD = 1e-4


def _names(store: Storage) -> list:
    if not store.has("names"):
        raise CameraFormatError(f"{store.where}: no 'names' list of cameras")
    names = store.strings("names")
    if not names:
        raise CameraFormatError(f"{store.where}: the 'names' list is empty")
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CameraFormatError(f"{store.where}: camera {dup[0]!r} is listed twice in 'names'")
    return names


def _need(store: Storage, keys, name: str) -> str:
    key = store.first(keys)
    if key is None:
        raise CameraFormatError(f"{store.where}: camera {name!r} lacks {' or '.join(keys)}")
    return key


def read(folder, units: str, size=None) -> list:
    folder = Path(folder)
    for f in FILES:
        if not (folder / f).is_file():
            raise CameraFormatError(
                f"EasyMocap folder {folder} has no {f} (it needs intri.yml and extri.yml)"
            )
    intri, extri = Storage(folder / FILES[0]), Storage(folder / FILES[1])
    names = _names(intri)
    enames = _names(extri) if extri.has("names") else names  # EasyMocap itself reads intri's only
    if sorted(names) != sorted(enames):
        only_i = [n for n in names if n not in enames]
        only_e = [n for n in enames if n not in names]
        raise CameraFormatError(
            f"EasyMocap folder {folder}: intri.yml lists {len(names)} cameras and extri.yml {len(enames)}"
            + (f"; only in intri.yml: {', '.join(only_i)}" if only_i else "")
            + (f"; only in extri.yml: {', '.join(only_e)}" if only_e else "")
            + "; both must list the same cameras"
        )
    scale = UNITS_MM[units]
    cams = []
    for name in names:
        wi, we = f"{intri.where} (camera {name!r})", f"{extri.where} (camera {name!r})"
        K = numbers(intri.array(_need(intri, [f"K_{name}"], name)), (3, 3), wi, f"K_{name}")
        dkey = _need(intri, [f"dist_{name}", f"D_{name}"], name)
        dist = opencv_dist(intri.array(dkey), wi, dkey)
        if intri.has(f"H_{name}") and intri.has(f"W_{name}"):
            w, h = image_size(intri.number(f"W_{name}"), intri.number(f"H_{name}"), wi)
        elif size is not None:
            w, h = size
        else:
            raise CameraFormatError(
                f"{wi}: no image size (H_{name}, W_{name}); EasyMocap's calibration leaves it out: "
                "give the image size (size=(W, H); --image-size WxH)"
            )
        rkey = _need(extri, [f"R_{name}", f"Rot_{name}"], name)
        if rkey.startswith("R_"):
            R = rotation_from_vector(numbers(extri.array(rkey), (3,), we, rkey))
            if extri.has(f"Rot_{name}"):
                rot = rotation_matrix(extri.array(f"Rot_{name}"), we, f"Rot_{name}")
                cos = np.clip((np.trace(R.T @ rot) - 1) / 2, -1.0, 1.0)
                if np.arccos(cos) > AGREE_RAD:
                    raise CameraFormatError(
                        f"{we}: R_{name} (rotation vector) and Rot_{name} (matrix) disagree by "
                        f"{np.degrees(np.arccos(cos)):.3g} deg; keep the right one"
                    )
        else:
            R = rotation_matrix(extri.array(rkey), we, rkey)
        tkey = _need(extri, [f"T_{name}"], name)
        t = numbers(extri.array(tkey), (3,), we, tkey) * scale
        cams.append(build(name, w, h, K, R, t, dist, wi))
    return check_unique(cams, str(folder))


def texts(cameras, units: str):
    """(intri.yml, extri.yml) texts."""
    fisheye = [c.name for c in cameras if c.is_fisheye]
    if fisheye:
        raise CameraFormatError(
            f"EasyMocap: camera {fisheye[0]!r} has a fisheye lens, which EasyMocap's intri.yml cannot "
            "hold (it has no fisheye flag; its dist_ is read as a pinhole's k1, k2, p1, p2, k3); write "
            "the rig as anipose, opencv, colmap or handhull instead"
        )
    bad = [c.name for c in cameras if "." in c.name]
    if bad:
        raise CameraFormatError(
            f"EasyMocap: camera name {bad[0]!r} has a '.', which EasyMocap cuts off and OpenCV "
            "FileStorage refuses in a key; rename the camera"
        )
    scale = UNITS_MM[units]
    names = [c.name for c in cameras]
    intri, extri = [("names", names)], [("names", names)]
    for c in cameras:
        intri += [
            (f"K_{c.name}", c.K),
            (f"dist_{c.name}", c.dist.reshape(1, 5)),
            (f"H_{c.name}", int(c.height)),
            (f"W_{c.name}", int(c.width)),
        ]
        extri += [
            (f"R_{c.name}", vector_from_rotation(c.R).reshape(3, 1)),
            (f"Rot_{c.name}", c.R),
            (f"T_{c.name}", (c.t / scale).reshape(3, 1)),
        ]
    return dumps(intri, ".yml"), dumps(extri, ".yml")


def write(folder, cameras, units: str) -> None:
    from ...io.atomic import atomic_files

    folder = Path(folder)
    content = texts(cameras, units)
    with atomic_files(*(folder / f for f in FILES)) as tmps:
        for tmp, text in zip(tmps, content):
            Path(tmp).write_text(text, encoding="utf-8")
