"""What an LM fit's set-up derives once (:class:`engine.solvers.lm.fit.LMFit`'s ``__init__``): values
kept per rig object, the inverse of a rig-to-world transform, the hull's centroid and bounds in one
pass, the row buffers (reused from fits that have ended)."""

from __future__ import annotations

import threading
import weakref

import numpy as np

from .kernels_fit import ijk_extent, inverse_affine

_RIG_CACHE = weakref.WeakKeyDictionary()


def per_rig(rig, name, build):
    """``build(rig)``, computed once per rig object (what a fit derives from the rig alone and never
    changes: the fingers' capsules, the finger search's tables)."""
    per = _RIG_CACHE.setdefault(rig, {})
    if name not in per:
        per[name] = build(rig)
    return per[name]


_ROW_SETS: dict = {}  # (slots, rows) -> row buffer sets of fits that have ended, free to take
_ROW_LOCK = threading.Lock()
#: Free row buffer sets kept per shape (a tracked frame's fit uses two: Objective._rows_at).
ROW_SETS_KEPT = 2


def row_buffers(owner, nslot, width) -> dict:
    """A set of the LM's row buffers for ``nslot`` camera slots of ``width`` rows (``r``, ``k``,
    ``cols``, ``J``, ``id``, and the counts ``n`` = 0), lent to ``owner`` (a fit) until it is
    garbage collected, then kept for the next fit (at most :data:`ROW_SETS_KEPT` a shape). The
    kernels fill rows 0..n-1 of each slot and nothing reads past them, so a set's old contents
    are never read; a fresh set of 8 cameras' rows (8 MB) costs about 1.2 ms of page faults when
    the kernels first touch it, once a tracked frame per set."""
    key = (int(nslot), int(width))
    with _ROW_LOCK:
        free = _ROW_SETS.get(key)
        R = free.pop() if free else None
    if R is None:
        R = {
            "r": np.empty(key),
            "k": np.empty(key, np.int8),
            "cols": np.empty(key + (12,), np.int64),
            "J": np.empty(key + (12,)),
            "id": np.empty(key, np.int64),
            "n": np.zeros(key[0], np.int64),
        }
    R["n"][:] = 0
    weakref.finalize(owner, _return_rows, key, R)
    return R


def _return_rows(key, R):
    with _ROW_LOCK:
        free = _ROW_SETS.setdefault(key, [])
        if len(free) < ROW_SETS_KEPT:
            free.append(R)


def inverse_transform(M):
    """Inverse of a (4, 4) rig-to-world transform (affine: the adjugate; anything else: LAPACK)."""
    M = np.ascontiguousarray(M, np.float64)
    if not np.array_equal(M[3], [0.0, 0.0, 0.0, 1.0]):
        return np.linalg.inv(M)
    out = np.empty((4, 4))
    inverse_affine(M, out)
    return out


def hull_extent(hull):
    """(centroid of the voxel centres (3,), bounds (2, 3) as ``hull.bounds_mm()``), mm, in one pass
    over the voxels (the fit's init needs both; numpy's reductions along the short axis of the
    (n, 3) indices cost milliseconds a frame)."""
    if hull.is_empty:
        return hull.centers().mean(axis=0), hull.bounds_mm()
    ijk = np.ascontiguousarray(hull.ijk)
    lo, hi, total = np.empty(3, ijk.dtype), np.empty(3, ijk.dtype), np.empty(3)
    ijk_extent(ijk, lo, hi, total)
    h = float(hull.voxel_size_mm)
    centre = hull.origin_mm + (total / len(ijk) + 0.5) * h
    return centre, hull.origin_mm + np.stack([lo, hi + 1]).astype(np.float64) * h
