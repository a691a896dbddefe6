"""A decoder of the one-bit greyscale PNG masks the engine writes (:func:`~engine.capture.masks.encode_mask`).

Owns :func:`decode_bilevel`: such a file's bytes -> the (h, w) uint8 0/255 mask OpenCV's reader
returns for it, or None for any other image (another bit depth or colour type, interlacing, a
chunk besides IHDR, IDAT and IEND, a bad checksum, a truncated stream), which the caller then
decodes with OpenCV as before. Why: OpenCV's PNG reader expands the one bit a pixel to a byte
through libpng's transformations row by row, then the mask's rule binarises it again; here the
zlib stream is inflated whole (Python's zlib, releasing the GIL), and one kernel undoes the PNG
row filters and writes each bit as 0 or 255 (libpng's expansion of a one-bit grey level: 1 -> 255).
Measured on `bench track`'s 640x480 masks, one thread's CPU: see docs/profile_track.md (session 11).
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
from numba import njit

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Byte value -> its eight pixels, most significant bit first, 0 or 255.
_BITS = np.ascontiguousarray(np.unpackbits(np.arange(256, dtype=np.uint8)[:, None], axis=1) * np.uint8(255))
_BITS64 = _BITS.view(np.uint64).ravel()  # the same eight bytes as one word (either byte order)


def decode_bilevel(data):
    """(h, w) uint8 0/255 mask of the one-bit greyscale PNG ``data`` (bytes-like), or None when
    ``data`` is not one this decoder takes (module doc; never raises for bad bytes)."""
    b = memoryview(data).cast("B") if not isinstance(data, bytes) else data
    n = len(b)
    if n < 8 + 25 + 12 or bytes(b[:8]) != _SIGNATURE:
        return None
    pos = 8
    idat = []
    w = h = 0
    first = True
    while True:
        if pos + 12 > n:
            return None
        length, ctype = struct.unpack(">I4s", b[pos : pos + 8])
        end = pos + 12 + length
        if end > n:
            return None
        body = b[pos + 8 : pos + 8 + length]
        (crc,) = struct.unpack(">I", b[end - 4 : end])
        if zlib.crc32(body, zlib.crc32(ctype)) != crc:
            return None
        if first:
            if ctype != b"IHDR" or length != 13:
                return None
            w, h, depth, colour, comp, filt, interlace = struct.unpack(">IIBBBBB", body)
            if depth != 1 or colour != 0 or comp != 0 or filt != 0 or interlace != 0 or not w or not h:
                return None
            first = False
        elif ctype == b"IDAT":
            idat.append(body)
        elif ctype == b"IEND":
            break
        else:
            return None  # any other chunk (tRNS, gAMA, ...) may change what OpenCV returns
        pos = end
    stride = (w + 7) // 8
    try:
        d = zlib.decompressobj()
        raw = d.decompress(b"".join(idat), h * (stride + 1) + 1)
        if not d.eof or len(raw) != h * (stride + 1) or d.unconsumed_tail:
            return None
    except zlib.error:
        return None
    out = np.empty((h, w), np.uint8)
    scratch = np.empty((2, stride), np.uint8)
    out64 = out.view(np.uint64) if w % 8 == 0 else np.empty((0, 0), np.uint64)
    if not _unfilter_unpack(np.frombuffer(raw, np.uint8), h, w, stride, scratch, _BITS, _BITS64, out, out64):
        return None
    return out


@njit(cache=True, nogil=True)
def _unfilter_unpack(raw, h, w, stride, scratch, bits, bits64, out, out64):
    """Undo the PNG row filters of ``raw`` (h rows of a filter byte and ``stride`` bytes, one
    byte a pixel group: bpp 1) and write every bit, most significant first, as 0 or 255 into
    ``out`` (h, w) (``bits``: :data:`_BITS`; ``out64``, when the width is a multiple of 8, the same
    memory as (h, w / 8) uint64 and ``bits64`` the table's rows as such, else empty); False for an
    unknown filter type."""
    prev = scratch[0]
    cur = scratch[1]
    for j in range(stride):
        prev[j] = 0
    for y in range(h):
        base = y * (stride + 1)
        ft = raw[base]
        if ft > 4:
            return False
        for j in range(stride):
            x = np.int32(raw[base + 1 + j])
            a = np.int32(cur[j - 1]) if j > 0 else np.int32(0)
            up = np.int32(prev[j])
            if ft == 1:
                x += a
            elif ft == 2:
                x += up
            elif ft == 3:
                x += (a + up) >> 1
            elif ft == 4:
                c = np.int32(prev[j - 1]) if j > 0 else np.int32(0)
                p = a + up - c
                pa = abs(p - a)
                pb = abs(p - up)
                pc = abs(p - c)
                if pa <= pb and pa <= pc:
                    x += a
                elif pb <= pc:
                    x += up
                else:
                    x += c
            cur[j] = np.uint8(x & 255)
        if out64.shape[0]:  # a width of whole bytes: eight pixels a store
            row64 = out64[y]
            for j in range(stride):
                row64[j] = bits64[cur[j]]
        else:
            row = out[y]
            for x in range(w):
                row[x] = bits[cur[x >> 3], x & 7]
        prev, cur = cur, prev
    return True
