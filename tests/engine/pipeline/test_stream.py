"""The streaming cutter of ``engine run`` (engine/pipeline/stream.py): the masks of the
``silhouettes`` command, one frame at a time, written only when asked."""

import cv2
import numpy as np
import pytest

from engine.cameras.camera import make_camera
from engine.capture import silhouettes as sil
from engine.capture.masks import read_mask
from engine.errors import MaskError
from engine.pipeline.stream import StreamingCutter

H, W, N = 120, 160, 16


def _video(path, seed):
    rng = np.random.default_rng(seed)
    bg = cv2.resize(rng.uniform(40, 160, (6, 8, 3)), (W, H), interpolation=cv2.INTER_CUBIC)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (W, H))
    for k in range(N):  # a skin-coloured block sweeping across the textured backdrop
        img = bg.copy()
        x = int(10 + (W - 50) * k / (N - 1))
        img[30:90, x : x + 30] = (110, 140, 205)
        vw.write(np.clip(np.round(img + rng.normal(0, 2, img.shape)), 0, 255).astype(np.uint8))
    vw.release()


@pytest.fixture
def videos(tmp_path):
    (tmp_path / "vid").mkdir()
    for k, name in enumerate(("camA", "camB")):
        _video(tmp_path / "vid" / f"{name}.avi", k)
    K = [[150.0, 0, W / 2], [0, 150.0, H / 2], [0, 0, 1]]
    cams = [make_camera(n, W, H, K, np.eye(3), [0, 0, 500]) for n in ("camA", "camB")]
    return tmp_path, cams


def test_the_learned_cut_streams_the_masks_of_the_silhouettes_command(videos):
    root, cams = videos
    params = sil.SilhouetteParams(method="learn")
    sil.cut_folder(root / "vid", root / "ref", params=params)  # the command's cut, checked on its own
    frames = list(range(N))
    seen = []
    cutter = StreamingCutter(cams, sil.find_sources(root / "vid"), params, write_dir=root / "w", keep=[3])
    cutter.on_cut = seen.append
    cutter.learn(frames)
    for f in reversed(frames):  # any order: the model is frozen once learned
        masks = cutter(f)
        assert len(masks) == 2
        for c, m in zip(cams, masks):
            assert np.array_equal(m, read_mask(root / "ref" / c.name / f"{f:06d}.png")), (c.name, f)
            assert np.array_equal(m, read_mask(root / "w" / c.name / f"{f:06d}.png"))
    cutter.close()
    assert seen == frames[::-1] and cutter.cut_frames == N
    assert list(cutter.kept) == [3] and [i.shape for i in cutter.kept[3]] == [(H, W, 3)] * 2
    assert sum((m > 0).sum() > 1000 for m in masks) == 2


def test_nothing_is_written_unless_asked_and_sizes_are_checked(videos):
    root, cams = videos
    cutter = StreamingCutter(cams, sil.find_sources(root / "vid"), sil.SilhouetteParams(method="chroma"))
    assert len(cutter(0)) == 2
    assert sorted(p.name for p in root.iterdir()) == ["vid"]
    small = [
        make_camera("camA", W // 2, H // 2, [[75.0, 0, 40], [0, 75.0, 30], [0, 0, 1]], np.eye(3), [0, 0, 1])
    ]
    bad = StreamingCutter(small, sil.find_sources(root / "vid"), sil.SilhouetteParams(method="chroma"))
    with pytest.raises(MaskError, match="camera 'camA': its video is 160x120 but the camera is 80x60"):
        bad(0)
