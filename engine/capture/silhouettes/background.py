"""Background models: which pixels differ from the empty scene (a clean plate, a chroma backdrop,
or a background learned from a video), and the sub-pixel edge decision against the plate.

Images are (h, w, 3) uint8 BGR; masks (h, w), 0 / 255 or bool, row 0 at the top.
"""

from __future__ import annotations

import cv2
import numpy as np

from ...errors import MaskError
from .cleanup import _disk, clean_mask
from .params import LEARN_DEFAULTS, SilhouetteParams

#: MOG2: the most frequent colours of a pixel making up this share of the time are background.
#: Below OpenCV's 0.9 so that a hand covering a pixel a third of the time is not learned as
#: background (the backdrop must still be visible more often than not).
BACKGROUND_RATIO = 0.6


def _check_image(img, what):
    a = np.asarray(img)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8 or a.size == 0:
        raise MaskError(f"{what}: expected an (h, w, 3) uint8 BGR image, got {a.dtype} {a.shape}")
    return a


def _lab(img, blur_px):
    f = img.astype(np.float32) / 255.0
    if blur_px > 0:
        f = cv2.GaussianBlur(f, (0, 0), blur_px)
    return cv2.cvtColor(f, cv2.COLOR_BGR2Lab)


def plate_difference(image, plate, blur_px: float = 1.0) -> np.ndarray:
    """Lab Delta E between image and plate, (h, w) float32 (both (h, w, 3) uint8 BGR)."""
    image = _check_image(image, "image")
    plate = _check_image(plate, "clean plate")
    if image.shape != plate.shape:
        raise MaskError(
            f"image is {image.shape[1]}x{image.shape[0]} but its clean plate is "
            f"{plate.shape[1]}x{plate.shape[0]}: shoot the plate with the same camera and size"
        )
    d = _lab(image, blur_px) - _lab(plate, blur_px)
    return np.sqrt(np.sum(d * d, axis=2))


def chroma_background(image, key: str = "green", key_threshold: float = 30.0) -> np.ndarray:
    """(h, w) bool: pixels of a green or blue backdrop."""
    image = _check_image(image, "image").astype(np.int16)
    b, g, r = image[..., 0], image[..., 1], image[..., 2]
    if key == "green":
        return (g - np.maximum(r, b)) > key_threshold
    return (b - np.maximum(r, g)) > key_threshold


class LearnedBackground:
    """One camera's background learned from its own frames, streamed: the memory is the
    subtractor's model (a few Gaussians per pixel), never the frames.

    Feed every frame (in time order) to :meth:`learn`, ``params.learn_passes`` times over, then
    label each with :meth:`mask` (the model is frozen there: ``learningRate=0``), in any order.
    :func:`learn_background` does the passes from a frame reader.

    Parameters
    ----------
    params : SilhouetteParams (``learner``, ``learn_passes``, ``var_threshold``, clean-up)
    n_frames : int
        Frames in one pass: the subtractor's history is ``n_frames * learn_passes``.
    """

    def __init__(self, params: SilhouetteParams = LEARN_DEFAULTS, n_frames: int = 1):
        self.params = params.checked()
        if int(n_frames) < 1:
            raise MaskError("no frames to learn the background from")
        history = int(n_frames) * max(1, self.params.learn_passes)
        if self.params.learner == "mog2":
            sub = cv2.createBackgroundSubtractorMOG2(
                history=history, varThreshold=self.params.var_threshold, detectShadows=True
            )
            sub.setBackgroundRatio(BACKGROUND_RATIO)
        else:
            sub = cv2.createBackgroundSubtractorKNN(
                history=history, dist2Threshold=25 * self.params.var_threshold, detectShadows=True
            )
        self._sub = sub
        self.learned = 0  # frames fed to learn()

    def learn(self, frame) -> None:
        """Update the model with one (h, w, 3) uint8 BGR frame."""
        self._sub.apply(_check_image(frame, f"frame {self.learned}"))
        self.learned += 1

    def mask(self, frame) -> np.ndarray:
        """(h, w) uint8 0/255: the hand in one frame against the learned model (left unchanged)."""
        if not self.learned:
            raise MaskError("the background has learned no frame yet: call learn() first")
        fg = self._sub.apply(_check_image(frame, "frame"), learningRate=0) == 255  # shadows: 127
        return clean_mask(fg, self.params)


def learn_background(read, frames, params: SilhouetteParams = LEARN_DEFAULTS, on_frame=None):
    """A :class:`LearnedBackground` fed ``params.learn_passes`` passes of ``read(f)`` for ``f`` in
    ``frames`` (one frame in memory at a time); ``on_frame()`` is called after each frame read."""
    frames = list(frames)
    bg = LearnedBackground(params, len(frames))
    for _ in range(max(1, bg.params.learn_passes)):
        for f in frames:
            bg.learn(read(f))
            if on_frame is not None:
                on_frame()
    return bg


def learn_masks(frames, params: SilhouetteParams = LEARN_DEFAULTS) -> list:
    """Masks of a video's frames held in a list, with a background learned from them
    (:class:`LearnedBackground`; for a video on disk use :func:`learn_background`, which streams).

    Parameters
    ----------
    frames : list of (h, w, 3) uint8 BGR, one camera, in time order
    params : SilhouetteParams (``learner``, ``learn_passes``, ``var_threshold``, clean-up)

    Returns
    -------
    list of (h, w) uint8 0/255
    """
    frames = list(frames)
    if not frames:
        raise MaskError("no frames to learn the background from")
    bg = learn_background(frames.__getitem__, range(len(frames)), params)
    return [bg.mask(f) for f in frames]


def _linear(img):
    f = img.astype(np.float32) / 255.0
    return np.where(f <= 0.04045, f / 12.92, ((f + 0.055) / 1.055) ** 2.4)


def refine_edges(
    mask, image, plate, band_px: int = 2, inner_px: int = 1, sigma_px: float = 1.0, min_contrast: float = 0.02
) -> np.ndarray:
    """Sub-pixel edge decision near the outline (the package doc) -> (h, w) uint8 0/255.

    Parameters
    ----------
    mask : (h, w) uint8, the cleaned mask
    image, plate : (h, w, 3) uint8 BGR
    band_px : int
        Pixels within this distance of the outline are revisited.
    inner_px, sigma_px : int, float
        The hand colour ``F`` is the Gaussian (``sigma_px``) average of mask pixels at least
        ``inner_px`` inside the outline: close by, because skin darkens towards the outline
        (grazing light), and a far average would call the darker edge pixels background.
    min_contrast : float
        Linear-RGB distance between hand and plate colour below which a pixel keeps its label.
    """
    m = np.asarray(mask) > 0
    if not m.any() or band_px <= 0:
        return np.where(m, 255, 0).astype(np.uint8)
    k = _disk(band_px)
    mu = m.astype(np.uint8)
    band = (cv2.dilate(mu, k) > 0) & ~(cv2.erode(mu, k) > 0)
    inner = cv2.erode(mu, _disk(inner_px)).astype(np.float32) if inner_px else mu.astype(np.float32)
    I, B = _linear(image), _linear(plate)
    wsum = cv2.GaussianBlur(inner, (0, 0), sigma_px)
    F = cv2.GaussianBlur(I * inner[..., None], (0, 0), sigma_px) / np.maximum(wsum, 1e-6)[..., None]
    d = F - B
    den = np.sum(d * d, axis=2)
    alpha = np.sum((I - B) * d, axis=2) / np.maximum(den, 1e-12)
    ok = band & (wsum > 1e-2) & (den > min_contrast**2)
    out = m.copy()
    out[ok] = alpha[ok] >= 0.5
    return np.where(out, 255, 0).astype(np.uint8)
