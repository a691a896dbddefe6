"""The one-bit PNG decoder (engine.capture.png1) returns what OpenCV's reader and the mask rule
return, bit for bit, for the engine's masks and for one-bit PNGs written with every row filter;
anything else it declines (None), and the mask readers then use OpenCV as before."""

import struct
import zlib

import cv2
import numpy as np
import pytest

from engine.capture.masks import MASK_PNG_PARAMS, _as_mask, decode_mask, encode_mask, read_mask
from engine.capture.png1 import decode_bilevel


def opencv_mask(data):
    return _as_mask(cv2.imdecode(np.frombuffer(bytes(data), np.uint8), cv2.IMREAD_UNCHANGED), "x")


def blobs(rng, h, w):
    yy, xx = np.mgrid[:h, :w]
    m = np.zeros((h, w), bool)
    for _ in range(4):
        cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(0.5, max(h, w) / 3 + 1)
        m |= (yy - cy) ** 2 + (xx - cx) ** 2 < r * r
    m ^= rng.random((h, w)) < 0.01  # speckle
    return m


def chunk(kind, body):
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(body, zlib.crc32(kind)))


def filtered_png(bits, filters, extra=b""):
    """A one-bit greyscale PNG of the (h, w) 0/1 array ``bits``, row y filtered with
    ``filters[y % len(filters)]`` (the PNG specification's filters, bpp 1)."""
    h, w = bits.shape
    rows = np.packbits(bits.astype(np.uint8), axis=1).astype(np.int32)  # MSB first, zero padded
    stride = rows.shape[1]
    raw = bytearray()
    prev = np.zeros(stride, np.int32)
    for y in range(h):
        ft = filters[y % len(filters)]
        x = rows[y]
        a = np.concatenate([[0], x[:-1]])
        c = np.concatenate([[0], prev[:-1]])
        if ft == 0:
            f = x
        elif ft == 1:
            f = x - a
        elif ft == 2:
            f = x - prev
        elif ft == 3:
            f = x - (a + prev) // 2
        else:
            p = a + prev - c
            pa, pb, pc = np.abs(p - a), np.abs(p - prev), np.abs(p - c)
            f = x - np.where((pa <= pb) & (pa <= pc), a, np.where(pb <= pc, prev, c))
        raw += bytes([ft]) + bytes((f & 255).astype(np.uint8))
        prev = x
    ihdr = struct.pack(">IIBBBBB", w, h, 1, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + extra
        + chunk(b"IDAT", zlib.compress(bytes(raw), 6))
        + chunk(b"IEND", b"")
    )


@pytest.mark.parametrize("size", [(480, 640), (37, 53), (1, 1), (9, 8), (240, 321)])
def test_engine_masks_decode_as_opencv_does(size):
    rng = np.random.default_rng(size[0] * 1000 + size[1])
    for _ in range(3):
        m = blobs(rng, *size)
        data = encode_mask(m)
        got = decode_bilevel(data)
        assert got is not None and got.dtype == np.uint8 and got.shape == size
        assert np.array_equal(got, opencv_mask(data))
        assert np.array_equal(got, np.where(m, 255, 0))
        assert np.array_equal(decode_mask(data), got)


@pytest.mark.parametrize("filters", [[0], [1], [2], [3], [4], [0, 1, 2, 3, 4], [4, 3, 2, 1]])
def test_every_row_filter_decodes_as_opencv_does(filters):
    rng = np.random.default_rng(len(filters) * 7 + filters[0])
    for h, w in ((31, 45), (16, 64), (60, 3)):
        bits = blobs(rng, h, w) | (rng.random((h, w)) < 0.2)
        data = filtered_png(bits, filters)
        want = opencv_mask(data)
        assert np.array_equal(want, np.where(bits, 255, 0))  # the hand-made file is a valid PNG
        got = decode_bilevel(data)
        assert got is not None and np.array_equal(got, want)


def test_other_images_are_declined_and_read_by_opencv(tmp_path):
    rng = np.random.default_rng(3)
    m = blobs(rng, 40, 50)
    eight = cv2.imencode(".png", np.where(m, 255, 0).astype(np.uint8))[1].ravel()  # 8-bit grey
    rgb = cv2.imencode(".png", np.dstack([np.where(m, 200, 0).astype(np.uint8)] * 3))[1].ravel()
    grey16 = cv2.imencode(".png", np.where(m, 40000, 0).astype(np.uint16))[1].ravel()
    interlaced = bytearray(filtered_png(m, [0]))
    interlaced[8 + 8 + 12] = 1  # IHDR's interlace byte (its CRC now wrong too)
    good = filtered_png(m, [0])
    bad_crc = bytearray(good)
    bad_crc[-20] ^= 0xFF  # inside the IDAT stream
    with_trns = filtered_png(m, [0], extra=chunk(b"tRNS", b"\x00\x00"))
    truncated = good[: len(good) - 30]
    for data in (eight, rgb, grey16, bytes(interlaced), bytes(bad_crc), with_trns, truncated, b"not a png"):
        assert decode_bilevel(data) is None
    for data in (eight, rgb, grey16):  # the readers' rule through OpenCV, as before
        assert np.array_equal(decode_mask(data), np.where(m, 255, 0))
        p = tmp_path / "m.png"
        p.write_bytes(bytes(data))
        assert np.array_equal(read_mask(p), np.where(m, 255, 0))


def test_read_mask_takes_the_engine_files(tmp_path):
    m = blobs(np.random.default_rng(4), 48, 64)
    p = tmp_path / "a.png"
    assert cv2.imwrite(str(p), np.where(m, 255, 0).astype(np.uint8), MASK_PNG_PARAMS)
    assert decode_bilevel(p.read_bytes()) is not None
    assert np.array_equal(read_mask(p), opencv_mask(p.read_bytes()))
