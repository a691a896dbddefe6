"""Reading mask images (engine.capture.masks): the one rule for files and bytes, against the plain
numpy statement of it; the threaded read of a frame's masks keeps camera order and the first
error in order."""

import cv2
import numpy as np
import pytest

from engine.capture import masks as M
from engine.errors import MaskError


def _plain(img):
    """The rule as first written (np.where over the image; RGB: any channel; RGBA: the alpha)."""
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, 3]
    elif img.ndim == 3:
        img = img.max(axis=2)
    return np.where(img > 0, 255, 0).astype(np.uint8)


def _images(rng):
    h, w = 37, 53
    gray = (rng.random((h, w)) < 0.4).astype(np.uint8) * rng.integers(1, 256, (h, w), dtype=np.uint8)
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[rng.random((h, w)) < 0.3, rng.integers(0, 3)] = 1  # one dim channel is still hand
    rgba = rng.integers(0, 256, (h, w, 4), dtype=np.uint8)
    rgba[:, :5, 3] = 0
    deep = (rng.random((h, w)) < 0.5).astype(np.uint16) * 300  # 16-bit: 300 > 0 but low byte 44
    deep[0, 0] = 256  # low byte 0: still hand
    return {"gray": gray, "rgb": rgb, "rgba": rgba, "uint16": deep}


@pytest.mark.parametrize("kind", ["gray", "rgb", "rgba", "uint16"])
def test_read_and_decode_follow_the_rule(kind, tmp_path):
    img = _images(np.random.default_rng(3))[kind]
    path = tmp_path / f"{kind}.png"
    assert cv2.imwrite(str(path), img)
    want = _plain(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))
    got = M.read_mask(path)
    assert got.dtype == np.uint8 and got.shape == img.shape[:2] and got.flags.c_contiguous
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(M.decode_mask(path.read_bytes(), kind), want)
    np.testing.assert_array_equal(M.decode_mask(np.fromfile(path, np.uint8), kind), want)
    assert set(np.unique(got)) <= {0, 255}


def test_decode_refusals(tmp_path):
    with pytest.raises(MaskError, match="cam3 is not a readable image"):
        M.decode_mask(b"not a png at all", "cam3")
    with pytest.raises(MaskError, match="encoded image's bytes"):
        M.decode_mask(b"", "cam3")
    with pytest.raises(MaskError, match="encoded image's bytes"):
        M.decode_mask(np.zeros((4, 4), np.uint8), "cam3")
    flat = np.full((8, 8, 4), 255, np.uint8)
    with pytest.raises(MaskError, match="same alpha"):
        M.decode_mask(cv2.imencode(".png", flat)[1], "flat")


def test_a_png_file_is_read_once_and_an_empty_one_refused(tmp_path, monkeypatch):
    """A PNG that is not the engine's one-bit kind (8-bit gray here) is decoded from the one read
    of its bytes, never opened again by OpenCV; an empty file is an unreadable image."""
    img = _images(np.random.default_rng(5))["gray"]
    path = tmp_path / "gray.png"
    assert cv2.imwrite(str(path), img)
    want = _plain(cv2.imread(str(path), cv2.IMREAD_UNCHANGED))

    def no_second_open(*a, **k):
        raise AssertionError("cv2.imread opened the file again")

    monkeypatch.setattr(M.cv2, "imread", no_second_open)
    np.testing.assert_array_equal(M.read_mask(path), want)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(MaskError, match="empty.png is not a readable image"):
        M.read_mask(tmp_path / "empty.png")


@pytest.mark.parametrize("threads", [1, 4])
def test_read_masks_keeps_order_and_the_first_error(threads, tmp_path, monkeypatch):
    monkeypatch.setattr(M, "READ_THREADS", threads)
    rng = np.random.default_rng(7)
    imgs = [(rng.random((20 + i, 30)) < 0.5).astype(np.uint8) * 255 for i in range(6)]
    paths = []
    for i, m in enumerate(imgs):
        paths.append(tmp_path / f"c{i}.png")
        cv2.imwrite(str(paths[-1]), m)
    for got, m in zip(M.read_masks(paths), imgs):
        np.testing.assert_array_equal(got, m)
    bufs = [p.read_bytes() for p in paths]
    for got, m in zip(M.decode_masks(bufs), imgs):
        np.testing.assert_array_equal(got, m)
    (tmp_path / "c2.png").write_bytes(b"garbage")
    (tmp_path / "c4.png").write_bytes(b"garbage")
    with pytest.raises(MaskError, match="c2.png is not a readable image"):
        M.read_masks(paths)
    with pytest.raises(MaskError, match="mask #1 is not"):
        M.decode_masks([bufs[0], b"garbage", b"more garbage"])


@pytest.mark.parametrize("shape", [(37, 53), (480, 640), (5, 8), (9, 1)])
def test_written_masks_read_back_the_same(shape, tmp_path):
    """The engine's one-bit mask PNG (save_masks, encode_mask) reads back as the 0/255 mask of
    the values > 0, in OpenCV's 8-bit read as in read_mask / decode_mask, any width (rows packed
    to bytes)."""
    rng = np.random.default_rng(shape[1])
    m = (rng.random(shape) < 0.4).astype(np.uint8) * rng.integers(1, 256, shape, dtype=np.uint8)
    want = np.where(m > 0, 255, 0).astype(np.uint8)
    buf = M.encode_mask(m)
    assert buf.dtype == np.uint8 and buf.ndim == 1
    raw = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    assert raw.dtype == np.uint8 and np.array_equal(raw, want)  # any 8-bit reader: 0/255
    assert np.array_equal(M.decode_mask(buf), want)
    assert np.array_equal(M.decode_mask(M.encode_mask(m > 0)), want)  # bool masks too

    class Cam:
        name = "c0"

    (path,) = M.save_masks(tmp_path, [Cam()], [m])
    assert path.read_bytes() == buf.tobytes()
    assert np.array_equal(M.read_mask(path), want)


def test_encode_mask_refuses_a_non_mask():
    with pytest.raises(MaskError, match="non-empty"):
        M.encode_mask(np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(MaskError, match="non-empty"):
        M.encode_mask(np.zeros((0, 4), np.uint8))
