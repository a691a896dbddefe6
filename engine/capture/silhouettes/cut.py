"""The cut from images to masks: one image (:func:`cut`), a folder of cameras (:func:`cut_folder`,
written in the ``engine.capture.masks`` layout; :class:`CutJob` is the same as steps a UI runs),
previews and the overlap measure.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from ...errors import MaskError, OutputError
from ...io.atomic import atomic_dir, atomic_file
from ..masks import save_masks
from .background import _check_image, chroma_background, learn_background, plate_difference, refine_edges
from .cleanup import clean_mask
from .media import find_sources, load_plates
from .params import DEFAULTS, SilhouetteParams


def cut(image, plate=None, params: SilhouetteParams = DEFAULTS) -> np.ndarray:
    """Silhouette of one image: ``"plate"`` (needs ``plate``) or ``"chroma"`` -> (h, w) uint8 0/255."""
    params = params.checked()
    if params.method == "plate":
        if plate is None:
            raise MaskError("the plate method needs a clean plate (an image of the empty scene)")
        raw = plate_difference(image, plate, params.blur_px) > params.threshold
        m = clean_mask(raw, params)
        if params.refine_edges:
            m = refine_edges(m, image, plate, params.edge_band_px)
            m = clean_mask(m, replace(params, open_px=0, close_px=0))
        return m
    if params.method == "chroma":
        return clean_mask(~chroma_background(image, params.key, params.key_threshold), params)
    raise MaskError("the learn method works on a sequence: use learn_masks(frames, params)")


def overlay(image, mask, color=(0, 0, 255), opacity: float = 0.45) -> np.ndarray:
    """Preview: the image with the mask tinted and its outline drawn, (h, w, 3) uint8 BGR."""
    image = _check_image(image, "image")
    m = np.asarray(mask) > 0
    if m.shape != image.shape[:2]:
        raise MaskError(f"mask {m.shape} and image {image.shape[:2]} differ in size")
    out = image.astype(np.float32)
    out[m] = (1 - opacity) * out[m] + opacity * np.asarray(color, np.float32)
    out = out.astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (0, 255, 255), 1)
    return out


def iou(a, b) -> float:
    """Intersection over union of two masks (1.0 when both are empty)."""
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def contact_sheet(images, names, columns: int = 4) -> np.ndarray:
    """Labelled grid of BGR images (the preview PNG)."""
    th = max(i.shape[0] for i in images)
    tw = max(i.shape[1] for i in images)
    rows = -(-len(images) // columns)
    cols = min(columns, len(images))
    sheet = np.full((rows * (th + 18), cols * tw, 3), 30, np.uint8)
    for k, (img, name) in enumerate(zip(images, names)):
        y, x = (k // columns) * (th + 18), (k % columns) * tw
        sheet[y + 18 : y + 18 + img.shape[0], x : x + img.shape[1]] = img
        cv2.putText(
            sheet, name, (x + 4, y + 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA
        )
    return sheet


def cut_folder(
    images,
    out,
    plates=None,
    params: SilhouetteParams = DEFAULTS,
    frames=None,
    offsets=None,
    cameras=None,
    preview=None,
) -> dict:
    """Cut every camera's frames to masks on disk (:class:`CutJob` run to the end).

    Parameters
    ----------
    images, out : folders (layouts in the package doc)
    plates : folder of ``<camera>.png`` clean plates (plate method)
    params : SilhouetteParams
    frames : list of int, optional
        Output frames of a sequence/video (default: every frame all cameras have).
    offsets : {camera: int}, optional
    cameras : list of Camera, optional
        Restrict to these cameras and check the image sizes against them.
    preview : path, optional
        Write a contact sheet of mask overlays of the first frame here.

    Returns
    -------
    {"cameras": [...], "frames": [...], "hand_fraction": {camera: mean fraction}}
    """
    job = CutJob(images, out, plates, params, frames, offsets, cameras, preview)
    try:
        while job.step():
            pass
    except BaseException:
        job.cancel()
        raise
    return job.result()


class CutJob:
    """:func:`cut_folder` as an object a UI steps (``step()`` -> False when done, ``progress``
    0..1, ``cancel()``, ``result()``); the arguments are :func:`cut_folder`'s, all checked here,
    before anything is written.

    One step cuts one output frame of every camera (the learned background first learns one
    camera per step). The masks go into a temporary folder beside ``out`` that becomes ``out``
    after the last frame (:func:`engine.io.atomic.atomic_dir`), with the preview; a cancel or a
    failure removes it, so ``out`` holds either every frame or nothing new.
    """

    def __init__(
        self,
        images,
        out,
        plates=None,
        params: SilhouetteParams = DEFAULTS,
        frames=None,
        offsets=None,
        cameras=None,
        preview=None,
    ):
        from ...io.atomic import check_output

        self.params = params.checked()
        self.out = check_output(out, "dir")
        self.preview = None if preview is None else _check_preview(preview)
        sources = find_sources(images, offsets)
        if cameras is not None:
            missing = [c.name for c in cameras if c.name not in sources]
            if missing:
                raise MaskError(f"camera {missing[0]!r} has no images in {images}")
            sources = {c.name: sources[c.name] for c in cameras}
        self.sources, self.names = sources, list(sources)
        try:
            self.single = next(iter(sources.values())).kind == "single"
            self.plates = {}
            if self.params.method == "plate":
                if plates is None:
                    raise MaskError(
                        "the plate method needs --plates DIR (one <camera>.png of the empty scene each)"
                    )
                self.plates = load_plates(plates, self.names)
            self.frames = _output_frames(images, sources, frames, self.single)
        except BaseException:
            self._close_sources()
            raise
        self.sizes = {c.name: (c.height, c.width) for c in cameras} if cameras is not None else {}
        self.fraction = {n: [] for n in self.names}
        self.learned, self.overlays = {}, []
        self.done = 0
        self.finished = self.cancelled = False
        self._ctx = self._tmp = None

    @property
    def total_steps(self) -> int:
        return len(self.frames) + (len(self.names) if self.params.method == "learn" else 0)

    @property
    def steps_done(self) -> int:
        return self.done + len(self.learned)

    @property
    def progress(self) -> float:
        return 1.0 if self.finished else self.steps_done / max(1, self.total_steps)

    def step(self) -> bool:
        """Do one unit of work; False once the job is over (done, cancelled or failed)."""
        if self.finished:
            return False
        if self.cancelled:
            self._abort(None)
            return False
        try:
            if self.params.method == "learn" and len(self.learned) < len(self.names):
                n = self.names[len(self.learned)]
                # streamed: one frame in memory at a time, whatever the video's length
                self.learned[n] = learn_background(self.sources[n].read, self.frames, self.params)
                return True
            if self._ctx is None:
                self._ctx = atomic_dir(self.out)
                self._tmp = self._ctx.__enter__()
            self._cut(self.done)
            self.done += 1
            if self.done == len(self.frames):
                self._commit()
                return False
            return True
        except BaseException as e:
            self._abort(e)
            raise

    def cancel(self) -> None:
        """Stop now: the temporary folder is removed and nothing is left under ``out``."""
        self.cancelled = True
        if not self.finished:
            self._abort(None)

    def result(self) -> dict:
        return {
            "cameras": self.names,
            "frames": self.frames,
            "hand_fraction": {n: float(np.mean(v)) if v else 0.0 for n, v in self.fraction.items()},
        }

    def _cut(self, fi):
        f = self.frames[fi]
        masks = []
        for n in self.names:
            img = self.sources[n].read(f)
            if n in self.sizes and img.shape[:2] != self.sizes[n]:
                raise MaskError(
                    f"camera {n!r}: images are {img.shape[1]}x{img.shape[0]} but the camera "
                    f"is {self.sizes[n][1]}x{self.sizes[n][0]}"
                )
            if self.params.method == "learn":
                m = self.learned[n].mask(img)
            else:
                m = cut(img, self.plates.get(n), self.params)
            masks.append(m)
            self.fraction[n].append(float((m > 0).mean()))
            if fi == 0 and self.preview is not None:
                self.overlays.append(overlay(img, m))
        _save(self._tmp, self.names, masks, None if self.single else f)

    def _commit(self):
        try:
            if self.preview is not None:
                with atomic_file(self.preview) as tmp:
                    if not cv2.imwrite(str(tmp), contact_sheet(self.overlays, self.names)):
                        raise OutputError(f"cannot write preview {self.preview}")
        except BaseException as e:
            self._abort(e)
            raise
        ctx, self._ctx = self._ctx, None
        self.finished = True
        self._close_sources()
        ctx.__exit__(None, None, None)

    def _abort(self, exc):
        self.finished = True
        ctx, self._ctx = self._ctx, None
        self._close_sources()
        if ctx is not None:
            e = exc if exc is not None else KeyboardInterrupt("cancelled")
            ctx.__exit__(type(e), e, e.__traceback__)

    def _close_sources(self):
        for src in self.sources.values():
            src.close()


def _output_frames(images, sources, frames, single) -> list:
    """The output frames, every one checked to exist in every camera before anything is cut."""
    if single:
        if frames is not None and list(frames) != [0]:
            raise MaskError(f"{images} holds single images: --frames applies to sequences and videos")
        return [0]
    have = {n: set(s.frames()) for n, s in sources.items()}
    empty = [n for n, h in have.items() if not h]
    if empty:
        raise MaskError(f"camera {empty[0]!r} has no frames in {images} (after its offset)")
    if frames is None:
        first, last = max(min(h) for h in have.values()), min(max(h) for h in have.values())
        if first > last:
            raise MaskError(f"the cameras in {images} share no frame index (check the frame offsets)")
        frames = list(range(first, last + 1))
    missing = [(n, f) for n in sources for f in frames if f not in have[n]]
    if missing:
        n, f = missing[0]
        raise MaskError(
            f"camera {n!r} has no frame {f} in {images} ({len(missing)} camera frames missing); every "
            "output frame must exist in every camera (give --frames, or fill the gap)"
        )
    return list(frames)


def _check_preview(preview) -> Path:
    from ...io.atomic import check_output

    preview = Path(preview)
    if preview.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise MaskError(f"preview {preview} must be a .png or .jpg file")
    return check_output(preview, "file")


def _save(out, names, masks, frame):
    class _Named:  # save_masks only needs .name
        def __init__(self, name):
            self.name = name

    save_masks(out, [_Named(n) for n in names], masks, frame=frame)
