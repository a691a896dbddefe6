"""Summed-area tables of silhouette masks: O(1) counts of foreground pixels in pixel rectangles.

Owns the table layout. Units are pixels, indexing is the masks' ``[row, col]`` (row 0 at the
top). For a (h, w) mask the table is (h + 1, w + 1) int32 with ``table[r, c]`` = number of
foreground pixels in ``mask[:r, :c]``, so the count in rows r0..r1 and columns c0..c1 (inclusive)
is ``T[r1+1, c1+1] - T[r0, c1+1] - T[r1+1, c0] + T[r0, c0]``. int32 holds any image up to
2^31 pixels (a 46k x 46k mask; cameras are at most 64 Mpx). Several cameras share one stacked
(c, H + 1, W + 1) array sized for the largest image; a smaller camera uses the top-left corner of
its slice (the rest is never read).

The tables are built by ``cv2.integral`` (the floor the carving benchmark compares against)
from masks binarised to 0 / 1 (``> 0``) in one stacked buffer, each written in place into its
slice of the stacked array (OpenCV fills a given output of the right size and type instead of
allocating one: a fresh output per call costs page faults that dwarf the sums).
"""

from __future__ import annotations

import cv2
import numpy as np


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
