"""The engine's own ``cameras.json`` (:mod:`engine.cameras.camera`): always mm, read and written
by :func:`~engine.cameras.camera.load_cameras` and :func:`~engine.cameras.camera.save_cameras`."""

from __future__ import annotations

from ...errors import CameraFormatError
from ..camera import load_cameras, save_cameras

DEFAULT_UNITS = "mm"


def _mm(units: str) -> None:
    if units != "mm":
        raise CameraFormatError(f"cameras.json is always in mm, not {units}; leave the units out")


def read(path, units: str, size=None) -> list:
    _mm(units)
    return load_cameras(path)


def write(path, cameras, units: str) -> None:
    _mm(units)
    save_cameras(path, cameras)
