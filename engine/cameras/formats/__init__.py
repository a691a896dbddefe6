"""Camera files of the tools capture rigs already use, read into and written from the engine's
:class:`~engine.cameras.camera.Camera` (OpenCV convention, world -> camera R, t in mm, pixel
centres at integer coordinates). One module per format:

=============  ==============================================  ================  ===========
name           files                                           rotation          translation
=============  ==============================================  ================  ===========
``handhull``   ``cameras.json``                                3x3 matrix        mm
``anipose``    ``calibration.toml`` (anipose, FreeMoCap)       Rodrigues vector  mm
``easymocap``  folder with ``intri.yml`` + ``extri.yml``       Rodrigues + 3x3   m
``opencv``     ``<camera>.yml``/``.xml`` each, folder or file  3x3 (or vector)   mm
``colmap``     folder with ``cameras.txt`` + ``images.txt``    quaternion wxyz   mm
=============  ==============================================  ================  ===========

``units`` ("mm", "cm" or "m") overrides the translation unit of the table. COLMAP's principal
point is ours + 0.5 px (its origin is the corner of the top-left pixel). Fisheye cameras (OpenCV's
fisheye model) are read and written by every format but EasyMocap, which has no flag for one.
Every failure is a :class:`~engine.errors.CameraFormatError` (or, for cameras.json, a
CameraError) naming the file and the fix; every write is atomic, a folder format's files all or
none (:mod:`engine.io.atomic`).
"""

from __future__ import annotations

from pathlib import Path

from ...errors import CameraFormatError
from . import anipose, colmap, easymocap, handhull, opencv
from .common import check_cameras, unit_scale
from .storage import SUFFIXES

#: The formats, by name (what ``--from``/``--to`` take).
FORMATS = ("handhull", "anipose", "easymocap", "opencv", "colmap")
#: A one-line label per format (for menus and messages).
LABELS = {
    "handhull": "HandHull cameras.json",
    "anipose": "anipose / FreeMoCap calibration.toml",
    "easymocap": "EasyMocap intri.yml + extri.yml (folder)",
    "opencv": "OpenCV FileStorage .yml/.xml per camera (folder, or one file)",
    "colmap": "COLMAP text model cameras.txt + images.txt (folder)",
}
#: Formats always held in a folder (``opencv`` is a folder, or one file for one camera).
FOLDER_FORMATS = ("easymocap", "colmap")
_MODULES = {
    "handhull": handhull,
    "anipose": anipose,
    "easymocap": easymocap,
    "opencv": opencv,
    "colmap": colmap,
}
#: Formats held in a folder: the member files that name the folder.
_FOLDER_FILES = {
    "easymocap": ("intri.yml", "extri.yml"),
    "colmap": ("cameras.txt", "images.txt", "points3d.txt"),
}


def _say(path) -> str:
    return (
        f"cannot tell the camera format of {path}; name it (fmt=..., or --from/--to on the command line): "
        + ", ".join(FORMATS)
    )


def guess_format(path) -> str:
    """The format of ``path`` from its name and, for a folder that exists, its files.

    ``*.json`` -> handhull; ``*.toml`` -> anipose; ``intri.yml``/``extri.yml`` or a folder holding
    them -> easymocap; ``cameras.txt``/``images.txt`` or a folder holding them -> colmap; another
    ``*.yml``/``*.yaml``/``*.xml`` or a folder of them -> opencv. A folder that does not exist yet
    cannot be told: name the format.
    """
    p = Path(path)
    name = p.name.lower()
    for fmt, files in _FOLDER_FILES.items():
        if name in files:
            return fmt
    if p.is_dir():
        children = {c.name.lower() for c in p.iterdir()}
        for fmt, files in _FOLDER_FILES.items():
            if children & set(files[:2]):
                return fmt
        if "cameras.bin" in children or "images.bin" in children:
            raise CameraFormatError(
                f"{p} holds a binary COLMAP model; convert it to text first "
                "(colmap model_converter --input_path IN --output_path OUT --output_type TXT)"
            )
        if opencv.camera_files(p):
            return "opencv"
        raise CameraFormatError(_say(f"folder {p}"))
    suffix = p.suffix.lower()
    if suffix == ".json":
        return "handhull"
    if suffix == ".toml":
        return "anipose"
    if suffix in SUFFIXES:
        return "opencv"
    raise CameraFormatError(_say(p))


def _resolve(path, fmt):
    """(format name, path to hand the module): a folder format's member file names its folder."""
    if fmt is None:
        fmt = guess_format(path)
    elif fmt not in FORMATS:
        raise CameraFormatError(f"unknown camera format {fmt!r}; use one of {', '.join(FORMATS)}")
    p = Path(path)
    if fmt in _FOLDER_FILES and p.name.lower() in _FOLDER_FILES[fmt]:
        p = p.parent
    return fmt, p


def read_cameras(path, fmt=None, *, units=None, size=None) -> list:
    """Cameras from ``path`` in format ``fmt`` (None: :func:`guess_format`).

    Parameters
    ----------
    units : "mm", "cm", "m" or None
        Unit of the file's translations (None: the format's default, see the module's table).
    size : (width, height) px or None
        Image size for cameras whose file gives none (EasyMocap's calibration writes none).

    Returns
    -------
    list of Camera, in the file's order.
    """
    fmt, p = _resolve(path, fmt)
    if not p.exists():
        raise CameraFormatError(
            f"{fmt} camera {'folder' if fmt in _FOLDER_FILES else 'file'} {p} does not exist"
        )
    mod = _MODULES[fmt]
    unit_scale(units, mod.DEFAULT_UNITS, fmt)
    return mod.read(p, mod.DEFAULT_UNITS if units is None else units, size)


def write_cameras(path, cameras, fmt=None, *, units=None) -> None:
    """Write ``cameras`` to ``path`` in format ``fmt`` (None: :func:`guess_format`), atomically;
    ``units`` as in :func:`read_cameras`."""
    fmt, p = _resolve(path, fmt)
    mod = _MODULES[fmt]
    unit_scale(units, mod.DEFAULT_UNITS, fmt)
    cameras = check_cameras(cameras, fmt)
    mod.write(p, cameras, mod.DEFAULT_UNITS if units is None else units)
