"""The learned-background cutter streams (engine/capture/silhouettes/background.py): its masks are
those of the whole-video-in-memory algorithm, and its memory does not grow with the video."""

import tracemalloc

import cv2
import numpy as np
import pytest

from engine.capture import silhouettes as sil
from engine.capture.masks import read_mask
from engine.errors import MaskError

H, W = 120, 160


def _frames(n, seed=0):
    """A textured backdrop with a skin-coloured block sweeping across it, plus sensor noise."""
    rng = np.random.default_rng(seed)
    bg = cv2.resize(rng.uniform(40, 160, (6, 8, 3)), (W, H), interpolation=cv2.INTER_CUBIC)
    out = []
    for k in range(n):
        img = bg.copy()
        x = int(10 + (W - 50) * k / max(n - 1, 1))
        img[30:90, x : x + 30] = (110, 140, 205)
        out.append(np.clip(np.round(img + rng.normal(0, 2, img.shape)), 0, 255).astype(np.uint8))
    return out


def _reference_masks(frames, params):
    """The slow, obvious twin: every frame in a list, MOG2 fed each pass, then labelled frozen."""
    sub = cv2.createBackgroundSubtractorMOG2(
        history=len(frames) * params.learn_passes, varThreshold=params.var_threshold, detectShadows=True
    )
    sub.setBackgroundRatio(sil.BACKGROUND_RATIO)
    for _ in range(params.learn_passes):
        for f in frames:
            sub.apply(f)
    return [sil.clean_mask(sub.apply(f, learningRate=0) == 255, params) for f in frames]


def _video(path, frames):
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    assert vw.isOpened()
    for f in frames:
        vw.write(f)
    vw.release()


def test_streamed_masks_equal_the_in_memory_algorithm():
    frames = _frames(24)
    params = sil.SilhouetteParams(method="learn")
    reads = []

    def read(f):
        reads.append(f)
        return frames[f]

    bg = sil.learn_background(read, range(len(frames)), params)
    assert reads == list(range(24)) * params.learn_passes  # one pass after the other, in order
    ref = _reference_masks(frames, params)
    got = [bg.mask(f) for f in frames]
    assert all(np.array_equal(a, b) for a, b in zip(got, ref))
    assert sum((m > 0).sum() > 1000 for m in got) >= 20  # the block is found, not an empty mask
    assert [np.array_equal(a, b) for a, b in zip(sil.learn_masks(frames, params), ref)] == [True] * 24


def test_learned_background_refuses_bad_use():
    with pytest.raises(MaskError, match="no frames to learn"):
        sil.LearnedBackground(sil.SilhouetteParams(method="learn"), 0)
    bg = sil.LearnedBackground(sil.SilhouetteParams(method="learn"), 3)
    with pytest.raises(MaskError, match="learned no frame yet"):
        bg.mask(_frames(1)[0])
    with pytest.raises(MaskError, match=r"expected an \(h, w, 3\) uint8 BGR image"):
        bg.learn(np.zeros((4, 4), np.uint8))


def _peak_bytes(tmp_path, n):
    d = tmp_path / f"n{n}"
    (d / "vid").mkdir(parents=True)
    _video(d / "vid" / "camA.avi", _frames(n))
    tracemalloc.start()
    try:
        rep = sil.cut_folder(d / "vid", d / "masks", params=sil.SilhouetteParams(method="learn"))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rep["frames"] == list(range(n))
    assert (read_mask(d / "masks" / "camA" / f"{n // 2:06d}.png") > 0).sum() > 1000
    return peak


def test_peak_memory_does_not_grow_with_the_video(tmp_path):
    # One frame is 57.6 kB. Measured on a similar video: the cutter that held every frame peaked at
    # 1.10 MB (10 frames) and 3.41 MB (40), 3.1 times; streamed 0.45 and 0.52 MB (at 320x240,
    # 1.32 -> 1.61 MB from 10 to 160 frames, against 4.0 -> 50 MB before).
    small, large = _peak_bytes(tmp_path, 10), _peak_bytes(tmp_path, 40)
    assert large < 1.3 * small, (small, large)
    assert large - small < 10 * H * W * 3, (small, large)  # under 10 frames' worth for 30 more frames
