"""ChArUco corners in images (px, x = column, y = row, pixel centres on integers) and the
reading of every camera's views: ``DIR/<camera>/`` images (stem = view id) or one video.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ...errors import CalibrationError
from .board import Board

#: Image file suffixes read as views (lower case).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Video file suffixes read with cv2.VideoCapture (lower case).
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm")
#: Largest move of a corner in the sub-pixel refinement before it is distrusted, px.
MAX_REFINE_PX = 1.5


@dataclass(frozen=True)
class Detection:
    """ChArUco corners found in one image.

    Attributes
    ----------
    ids : (n,) int64
        Corner ids (rows of :meth:`Board.object_points`).
    corners : (n, 2) float64, px
        Sub-pixel positions (x = column, y = row).
    """

    ids: np.ndarray
    corners: np.ndarray


_DETECTORS: dict = {}


def detect(image, board: Board, refine: bool = True) -> Detection:
    """ChArUco corners of ``board`` in ``image`` ((h, w) or (h, w, 3) uint8); possibly none.

    ``refine`` re-locates every corner with :func:`cv2.cornerSubPix` (see :func:`_refine_corners`).
    """
    img = np.asarray(image)
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.ndim != 2 or img.size == 0:
        raise CalibrationError(f"expected a 2-D grey or BGR image, got shape {np.shape(image)}")
    det = _DETECTORS.get(board)
    if det is None:
        det = _DETECTORS[board] = cv2.aruco.CharucoDetector(board.cv_board())
    cc, ci, _, _ = det.detectBoard(img)
    if ci is None or len(ci) == 0:
        return Detection(np.zeros(0, np.int64), np.zeros((0, 2)))
    ids = ci.ravel().astype(np.int64)
    corners = cc.reshape(-1, 2).astype(np.float64)
    if refine and len(ids) >= 2:
        ids, corners = _refine_corners(img, ids, corners)
    return Detection(ids, corners)


def _refine_corners(img, ids, corners):
    """Saddle-point refinement (``cv2.cornerSubPix``) in a window sized to the squares.

    The detector's interpolated corners sit about half a pixel off the engine's pixel-centre
    convention and carry ~0.1 px of noise on small images; refining each corner on the image
    itself removes both. Corners that move more than :data:`MAX_REFINE_PX` are dropped.
    """
    d = np.linalg.norm(corners[:, None] - corners[None], axis=2)
    np.fill_diagonal(d, np.inf)
    spacing = float(np.median(d.min(axis=1)))
    half = int(np.clip(spacing / 8.0, 2, 6))
    c = corners.astype(np.float32).reshape(-1, 1, 2).copy()
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    cv2.cornerSubPix(img, c, (half, half), (-1, -1), crit)
    c = c.reshape(-1, 2).astype(np.float64)
    keep = np.linalg.norm(c - corners, axis=1) <= MAX_REFINE_PX
    return ids[keep], c[keep]


def camera_views(folder, every: int = 1, offset: int = 0):
    """Yield ``(view_id, image)`` of one camera's folder (images or one video: see the package doc).

    Returns the image size too, through the images themselves.
    """
    folder = Path(folder)
    files = sorted(p for p in folder.iterdir() if p.is_file())
    images = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES]
    videos = [p for p in files if p.suffix.lower() in VIDEO_SUFFIXES]
    if images:
        for p in images[::every]:
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise CalibrationError(f"{p} is not a readable image")
            yield p.stem, img
        return
    if len(videos) != 1:
        raise CalibrationError(
            f"{folder}: expected images ({', '.join(IMAGE_SUFFIXES)}) or one video "
            f"({', '.join(VIDEO_SUFFIXES)}), found {len(videos)} videos and no images"
        )
    cap = cv2.VideoCapture(str(videos[0]))
    if not cap.isOpened():
        raise CalibrationError(f"cannot open video {videos[0]} (codec not supported by this OpenCV?)")
    try:
        k = 0
        while True:
            ok, img = cap.read()
            if not ok:
                break
            if k >= offset and (k - offset) % every == 0:
                yield f"{k - offset:06d}", img
            k += 1
    finally:
        cap.release()


def detect_folder(folder, board: Board, every: int = 1, offsets=None) -> tuple:
    """Detect the board in every camera's views under ``folder`` (``folder/<camera>/...``).

    Returns
    -------
    detections : {camera: {view_id: Detection}}
        Every view read, with however many corners were found (maybe none).
    sizes : {camera: (width, height)}
    """
    job = FolderDetection(folder, board, every, offsets)
    while job.step():
        pass
    return job.result()


def _view_count(cam: Path, every: int, offset: int) -> int:
    """How many views :func:`camera_views` will yield for ``cam`` (a video's frame count as the
    container states it; 0 when it cannot tell)."""
    files = sorted(p for p in cam.iterdir() if p.is_file())
    images = [p for p in files if p.suffix.lower() in IMAGE_SUFFIXES]
    if images:
        return len(images[::every])
    videos = [p for p in files if p.suffix.lower() in VIDEO_SUFFIXES]
    if len(videos) != 1:
        return 0
    cap = cv2.VideoCapture(str(videos[0]))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()
    return max(0, -(-(n - offset) // every))


class FolderDetection:
    """:func:`detect_folder` as steps a UI runs: one view of one camera per :meth:`step` (False
    once every view is read), ``progress`` 0..1 (by the views counted up front), ``result()`` ->
    (detections, sizes). The folder and its arguments are checked when it is made."""

    def __init__(self, folder, board: Board, every: int = 1, offsets=None):
        folder = Path(folder)
        if not folder.is_dir():
            raise CalibrationError(f"calibration images folder {folder} not found")
        cams = sorted(p for p in folder.iterdir() if p.is_dir())
        if not cams:
            raise CalibrationError(
                f"{folder} holds no camera folders: put each camera's board images in {folder}/<camera name>/"
            )
        offsets = dict(offsets or {})
        unknown = sorted(set(offsets) - {p.name for p in cams})
        if unknown:
            raise CalibrationError(f"frame offset given for unknown camera {unknown[0]!r}")
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise CalibrationError(f"every must be a positive integer, got {every!r}")
        self.board, self.every, self.offsets, self.cams = board, every, offsets, cams
        self.total = sum(_view_count(c, every, int(offsets.get(c.name, 0))) for c in cams)
        self.detections, self.sizes = {}, {}
        self.done = 0
        self.finished = False
        self._cam = 0
        self._views = None

    @property
    def progress(self) -> float:
        return 1.0 if self.finished else min(self.done / max(1, self.total), 0.999)

    def step(self) -> bool:
        if self.finished:
            return False
        cam = self.cams[self._cam]
        if self._views is None:
            self._views = camera_views(cam, self.every, int(self.offsets.get(cam.name, 0)))
            self.detections[cam.name] = {}
        item = next(self._views, None)
        if item is None:
            self._views = None
            if not self.detections[cam.name]:
                raise CalibrationError(f"camera {cam.name!r}: no images or video in {cam}")
            self._cam += 1
            self.finished = self._cam == len(self.cams)
            return not self.finished
        view, img = item
        size = (img.shape[1], img.shape[0])
        if self.sizes.setdefault(cam.name, size) != size:
            raise CalibrationError(
                f"camera {cam.name!r}: view {view} is {size[0]}x{size[1]} but earlier "
                f"views are {self.sizes[cam.name][0]}x{self.sizes[cam.name][1]}"
            )
        self.detections[cam.name][view] = detect(img, self.board)
        self.done += 1
        return True

    def close(self) -> None:
        """Stop reading (closes an open video)."""
        if self._views is not None:
            self._views.close()
            self._views = None
        self.finished = True

    def result(self) -> tuple:
        if not self.finished:
            raise CalibrationError("the detection has not finished")
        return self.detections, self.sizes
