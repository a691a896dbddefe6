"""Masks cut from the videos as the tracker asks for them: one frame of every camera in memory at
a time, written to disk only when asked.

:class:`StreamingCutter` is the ``masks(frame) -> list`` callable
:class:`engine.tracking.sequence.SequenceJob` takes: it reads the frame of every camera's video
(:class:`engine.capture.silhouettes.FrameSource`, which reads forward without seeking), cuts it by
the plate, the chroma key or a learned background (:mod:`engine.capture.silhouettes`; the learned
one is fed by :meth:`StreamingCutter.learn` first, streaming too) and returns the masks in camera
order ((h, w) uint8 0/255). A few frames' images may be kept, shrunk, for the contact sheet.
"""

from __future__ import annotations

from pathlib import Path

import cv2

from ..capture.masks import write_mask
from ..capture.silhouettes import cut, learn_background
from ..errors import MaskError, OutputError
from ..io.atomic import atomic_file

#: Width (px) the images kept for the contact sheet are shrunk to, at most.
THUMB_WIDTH = 320


class StreamingCutter:
    """``cutter(frame)`` -> masks of every camera (module doc).

    Parameters
    ----------
    cameras : list of Camera, the order of the masks
    sources : {camera name: FrameSource}
    params : SilhouetteParams
    plates : {camera name: (h, w, 3) uint8 BGR}, the plate method's
    write_dir : path, optional
        Write each mask to ``write_dir/<camera>/<frame:06d>.png`` (atomically) as it is cut.
    keep : iterable of int
        Frames whose images (shrunk to :data:`THUMB_WIDTH`) are kept in :attr:`kept`.
    on_cut : callable, optional
        Called with the frame after each frame is cut (a progress bar).
    """

    def __init__(self, cameras, sources, params, plates=None, write_dir=None, keep=(), on_cut=None):
        self.cameras = list(cameras)
        self.sources = sources
        self.params = params.checked()
        self.plates = dict(plates or {})
        self.write_dir = None if write_dir is None else Path(write_dir)
        self.keep = set(keep)
        self.kept: dict = {}
        self.on_cut = on_cut
        self.learned: dict = {}
        self.hand_fraction = {c.name: [] for c in self.cameras}
        self.cut_frames = 0

    def learn(self, frames, on_frame=None) -> None:
        """The learn method: learn every camera's background over ``frames``, streaming."""
        if self.params.method != "learn":
            return
        for c in self.cameras:
            self.learned[c.name] = learn_background(self.sources[c.name].read, frames, self.params, on_frame)

    def _read(self, cam, frame):
        img = self.sources[cam.name].read(frame)
        if img.shape[:2] != (cam.height, cam.width):
            raise MaskError(
                f"camera {cam.name!r}: its video is {img.shape[1]}x{img.shape[0]} but the camera is "
                f"{cam.width}x{cam.height}"
            )
        return img

    def __call__(self, frame: int) -> list:
        masks, images = [], []
        for cam in self.cameras:
            img = self._read(cam, frame)
            if self.params.method == "learn":
                m = self.learned[cam.name].mask(img)
            else:
                m = cut(img, self.plates.get(cam.name), self.params)
            masks.append(m)
            self.hand_fraction[cam.name].append(float((m > 0).mean()))
            if frame in self.keep:
                images.append(_thumb(img))
        if frame in self.keep:
            self.kept[frame] = images
        if self.write_dir is not None:
            for cam, m in zip(self.cameras, masks):
                _write_mask(self.write_dir / cam.name / f"{frame:06d}.png", m)
        self.cut_frames += 1
        if self.on_cut is not None:
            self.on_cut(frame)
        return masks

    def close(self) -> None:
        for s in self.sources.values():
            s.close()


def _thumb(img):
    h, w = img.shape[:2]
    if w <= THUMB_WIDTH:
        return img.copy()
    return cv2.resize(img, (THUMB_WIDTH, round(h * THUMB_WIDTH / w)), interpolation=cv2.INTER_AREA)


def _write_mask(path, mask) -> None:
    with atomic_file(path) as tmp:
        if not write_mask(tmp, mask):
            raise OutputError(f"cannot write mask {path}")
