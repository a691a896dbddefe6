"""Summed-area tables of silhouette masks: O(1) counts of foreground pixels in pixel rectangles.

Owns the table layout. Units are pixels, indexing is the masks' ``[row, col]`` (row 0 at the
top). For a (h, w) mask the table is (h + 1, w + 1) int32 with ``table[r, c]`` = number of
foreground pixels in ``mask[:r, :c]``, so the count in rows r0..r1 and columns c0..c1 (inclusive)
is ``T[r1+1, c1+1] - T[r0, c1+1] - T[r1+1, c0] + T[r0, c0]``. int32 holds any image up to
2^31 pixels (a 46k x 46k mask; cameras are at most 64 Mpx). Several cameras share one stacked
(c, H + 1, W + 1) array sized for the largest image; a smaller camera uses the top-left corner of
its slice (the rest is never read).

The carving uses :func:`cropped_tables`: the table of each mask's foreground box only (found
by one pass over the mask's rows as 64-bit words), a rectangle clipped to the box before the
four reads; a hand's box is a fifth of a 640 x 480 image, so the tables cost 0.6 times
``cv2.integral`` over the whole masks instead of 1.3 times (8 masks of the carving benchmark, one
thread's CPU time). :func:`summed_area_tables` keeps the whole-image layout (the tests' reference).

A uint8 mask of 0 and 255 only (the masks the engine writes and reads) is summed as it is, each
foreground pixel counting its unit 255 (the same box pass tells; a binarising pass over the boxes
was a tenth of ``cv2.integral``'s time); masks of 0 and 1 and bool ones count 1; any other is
binarised to 0 / 1 in its box. The tables are built by ``cv2.integral`` (the floor the carving
benchmark compares against), each written in place into its slice of the stacked array (OpenCV
fills a given output of the right size and type instead of allocating one: a fresh output per
call costs page faults that dwarf the sums).
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit


def _binary(m: np.ndarray, out: np.ndarray) -> np.ndarray:
    """``m > 0`` as 0 / 1 uint8 into ``out`` (same shape) or, for bool, a uint8 view of m."""
    if m.dtype == np.bool_:
        return np.ascontiguousarray(m).view(np.uint8)
    np.greater(m, 0, out=out.view(np.bool_))  # numpy, not cv2.threshold: no thread pool
    return out


def summed_area_tables(masks) -> np.ndarray:
    """Summed-area tables of validated masks.

    Parameters
    ----------
    masks : list of (h_k, w_k) bool or numeric arrays
        Values > 0 are foreground (as :func:`engine.capture.masks.check_masks`); validated
        (:func:`engine.capture.masks.validate_masks`).

    Returns
    -------
    (c, H + 1, W + 1) int32
        Table k of mask k in ``[k, :h_k + 1, :w_k + 1]`` (see the module doc), H and W the largest
        height and width.
    """
    sizes = [np.shape(m)[:2] for m in masks]
    hmax = max((s[0] for s in sizes), default=0)
    wmax = max((s[1] for s in sizes), default=0)
    out = np.empty((len(masks), hmax + 1, wmax + 1), np.int32)
    if hmax == 0 or wmax == 0:
        out[:] = 0
        return out
    scratch = np.empty((hmax, wmax), np.uint8)
    for k, m in enumerate(masks):
        m = np.asarray(m)
        h, w = m.shape[:2]
        if (h, w) == (hmax, wmax):
            res = cv2.integral(_binary(m, scratch), out[k], cv2.CV_32S)
            if not np.shares_memory(res, out):  # OpenCV reallocated: copy (never seen)
                out[k] = res
        else:  # a smaller camera: its own buffers, then into the corner of its slice
            out[k, : h + 1, : w + 1] = cv2.integral(_binary(m, np.empty((h, w), np.uint8)), sdepth=cv2.CV_32S)
    return out


def rect_count(table: np.ndarray, r0: int, r1: int, c0: int, c1: int) -> int:
    """Foreground pixels in rows r0..r1, columns c0..c1 (inclusive, inside the image)."""
    return int(table[r1 + 1, c1 + 1] - table[r0, c1 + 1] - table[r1 + 1, c0] + table[r0, c0])


#: Largest box (pixels) whose table may count a 0 / 255 mask as it is (255 per foreground pixel,
#: no binarising pass): 255 times it stays within int32.
MAX_UNIT_BOX_PX = (2**31 - 1) // 255


@njit(cache=True)
def _foreground_box(m, words):
    """(r0, r1, c0, c1, unit) of a (h, w) uint8 array m: the box of its non-zero pixels, rows
    r0..r1 - 1 and columns c0..c1 - 1 ((0, 0, 0, 0) when there are none), and ``unit`` 1 when
    every value is 0 or 1, 255 when every value is 0 or 255 (then 1 when both hold), else 0.

    ``words`` is m's rows as (h, w / 8) uint64 (w a multiple of 8): one pass ORs each row's
    words (its rows) and ORs the rows together word by word (its columns: byte b of word j is
    column 8 j + b on a little-endian machine, as numpy's view); a byte is 0 or 1 when its bits
    1 to 7 are 0, 0 or 255 when its 8 bits are equal (bits 0 to 6 of x ^ (x >> 1) are 0).
    Otherwise (an empty ``words``) the bytes are read one by one."""
    h, w = m.shape
    r0 = h
    r1 = 0
    c0 = w
    c1 = 0
    over1 = False  # some value above 1
    mixed = False  # some value other than 0 and 255
    if words.shape[0] == h and words.shape[1] * 8 == w:
        nw = words.shape[1]
        cols = np.zeros(nw, np.uint64)
        high = np.uint64(0xFEFEFEFEFEFEFEFE)
        low7 = np.uint64(0x7F7F7F7F7F7F7F7F)
        one = np.uint64(1)
        big = np.uint64(0)
        odd = np.uint64(0)
        for r in range(h):
            acc = np.uint64(0)
            for j in range(nw):
                x = words[r, j]
                acc |= x
                cols[j] |= x
                odd |= (x ^ (x >> one)) & low7
            if acc != 0:
                if r0 == h:
                    r0 = r
                r1 = r + 1
        for j in range(nw):
            x = cols[j]
            big |= x & high
            for b in range(8):
                if (x >> np.uint64(8 * b)) & np.uint64(255):
                    c0 = min(c0, 8 * j + b)
                    c1 = max(c1, 8 * j + b + 1)
        over1 = big != 0
        mixed = odd != 0
    else:
        for r in range(h):
            for c in range(w):
                v = m[r, c]
                if v != 0:
                    over1 |= v > 1
                    mixed |= v != 255
                    if r0 == h:
                        r0 = r
                    r1 = r + 1
                    c0 = min(c0, c)
                    c1 = max(c1, c + 1)
    unit = 1 if not over1 else (255 if not mixed else 0)
    if r1 == 0:
        return 0, 0, 0, 0, 1
    return r0, r1, c0, c1, unit


_NO_WORDS = np.empty((0, 0), np.uint64)  # _foreground_box's "read the bytes" (a width not a multiple of 8)


def cropped_tables(masks):
    """Summed-area tables of the masks' foreground boxes (the carving's tables).

    Outside the box of its foreground pixels a mask is background, so a count over any
    rectangle is the count over its part inside the box: the table of the box alone answers it
    (clip the rectangle to the box). A hand fills a small part of each image, so this sums a
    few times fewer pixels than :func:`summed_area_tables` and the tables stay in cache.

    Parameters
    ----------
    masks : list of (h_k, w_k) bool or numeric arrays, validated; values > 0 are foreground.

    Returns
    -------
    tables : (c, Hb + 1, Wb + 1) int32
        Table k of mask k's box in ``[k, :hb_k + 1, :wb_k + 1]`` (layout of the module doc,
        rows and columns counted from the box's first), Hb and Wb the largest box's sides.
    boxes : (c, 5) int64
        First row, first column, height and width of each box (height and width 0 for a mask
        with no foreground), and the table's unit: 255 for a uint8 mask of 0 and 255 only (its
        table sums the values as they are, 255 a foreground pixel: no binarising pass), else 1.
    """
    bins = []  # (0 / 1 or 0 / non-zero uint8 array, whether its values still need binarising)
    spans = []  # (first row, first column, height, width, unit) as Python ints
    for m in masks:
        m = np.asarray(m)
        if m.dtype == np.bool_ or m.dtype == np.uint8:  # non-zero is > 0: binarised in the box only
            u8 = np.ascontiguousarray(m).view(np.uint8)
        else:
            u8 = np.ascontiguousarray(m > 0).view(np.uint8)
        words = u8.view(np.uint64) if u8.shape[1] % 8 == 0 else _NO_WORDS
        r0, r1, c0, c1, unit = _foreground_box(u8, words) if u8.size else (0, 0, 0, 0, 1)
        h, w = r1 - r0, c1 - c0
        if unit == 255 and h * w > MAX_UNIT_BOX_PX:
            unit = 0
        spans.append((r0, c0, h, w, unit or 1))
        bins.append((u8, unit == 0))
    hb = max((sp[2] for sp in spans), default=0)
    wb = max((sp[3] for sp in spans), default=0)
    out = np.empty((len(masks), hb + 1, wb + 1), np.int32)
    scratch = np.empty((hb, wb), np.uint8)
    for k, ((u8, raw), (r0, c0, h, w, _)) in enumerate(zip(bins, spans)):
        if h == 0:
            out[k, 0, 0] = 0
            continue
        crop = u8[r0 : r0 + h, c0 : c0 + w]
        if raw:
            crop = np.greater(crop, 0, out=scratch[:h, :w].view(np.bool_)).view(np.uint8)
        dst = out[k, : h + 1, : w + 1]
        res = cv2.integral(crop, dst, cv2.CV_32S)
        if not np.shares_memory(res, out):  # OpenCV reallocated: copy (never seen)
            dst[...] = res
    boxes = np.array(spans, np.int64).reshape(len(masks), 5)
    return out, boxes
