"""What an LM fit's set-up derives once (:class:`engine.solvers.lm.fit.LMFit`'s ``__init__``): values
kept per rig object, the inverse of a rig-to-world transform, the hull's centroid and bounds in one
pass."""

from __future__ import annotations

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
