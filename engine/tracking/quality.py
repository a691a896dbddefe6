"""Tracking quality: how well a fit matches its hull, when a frame looks lost, which fit is better.

Units are the engine's (mm), the world frame is the cameras'. Quality of a fit:

- ``outside_fraction``: the share of surface vertices outside the hull (the fit's own measure);
- ``residual_mm``: the RMS over all surface vertices of their distance to the hull (0 inside,
  each capped at :data:`RESIDUAL_CAP_MM`).

A frame *looks lost* when ``outside_fraction > lost_outside`` or ``residual_mm >
lost_residual_mm`` (:func:`is_lost`). The defaults (2.5 %, 0.3 mm) were set on the simulated
motion (:mod:`engine.synth.motion`, 6-8 cameras, torque fit, levels 7-9): frames that tracked
within a few degrees had at most 1.2 % of the surface outside and an RMS residual under 0.1 mm
(the LM fit on silhouettes: under 0.15 % and 0.01 mm), while fits that had lost fingers or
started from a wrong pose (a fist's start for an open hand, the open hand's for pointing) ended
with 3.6-20 % outside and 0.2-4.8 mm. A finger folded into phantom volume can stay inside the
hull and is not caught by either measure.

Of two fits of one frame the better has fewer vertices outside, then the smaller residual
(:func:`better`). This is the one lost rule and the one comparison of the engine's tracker
(:mod:`engine.tracking.sequence`) and so of Blender's *Estimate Range*, which drives it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: A fit with more than this share of its surface vertices outside the hull looks lost.
LOST_OUTSIDE = 0.025
#: A fit whose RMS vertex distance to the hull exceeds this (mm) looks lost.
LOST_RESIDUAL_MM = 0.3
#: Vertex distances to the hull are capped here (mm) in the residual: far beyond the lost threshold,
#: and the cap bounds the search (see :func:`capped_distance`).
RESIDUAL_CAP_MM = 10.0


@njit(cache=True)
def _capped_distance(points, g0, h, occ, cap, out):
    """Distance (mm) from each point to the nearest occupied voxel cube of ``occ``, at most ``cap``.

    Searches shells of cells around the point's cell, nearest first, and stops once no farther
    shell can hold a closer cube (a cell ``s`` rings away is at least ``(s - 1) h`` away)."""
    nx, ny, nz = occ.shape
    rmax = int(math.ceil(cap / h)) + 1
    for i in range(points.shape[0]):
        px = points[i, 0] - g0[0]
        py = points[i, 1] - g0[1]
        pz = points[i, 2] - g0[2]
        ci = int(math.floor(px / h))
        cj = int(math.floor(py / h))
        ck = int(math.floor(pz / h))
        best2 = cap * cap
        for s in range(rmax + 1):
            if s >= 2 and (s - 1) * h * (s - 1) * h >= best2:
                break
            for a in range(ci - s, ci + s + 1):
                if a < 0 or a >= nx:
                    continue
                for b in range(cj - s, cj + s + 1):
                    if b < 0 or b >= ny:
                        continue
                    for c in range(ck - s, ck + s + 1):
                        if c < 0 or c >= nz:
                            continue
                        if max(abs(a - ci), max(abs(b - cj), abs(c - ck))) != s or occ[a, b, c] == 0:
                            continue
                        dx = max(a * h - px, max(0.0, px - (a + 1) * h))
                        dy = max(b * h - py, max(0.0, py - (b + 1) * h))
                        dz = max(c * h - pz, max(0.0, pz - (c + 1) * h))
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best2:
                            best2 = d2
        out[i] = math.sqrt(best2)


def capped_distance(hull, points, cap_mm=RESIDUAL_CAP_MM) -> np.ndarray:
    """Distance (n,) mm from points (n, 3) mm to the hull's occupied voxels, capped at ``cap_mm``.

    Exact for points within the cap (distance to the union of voxel cubes, 0 inside); needs no
    distance field, so it costs microseconds for the few vertices a good fit leaves outside.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    g0, occ = hull.occupancy_grid()
    out = np.empty(len(pts))
    _capped_distance(
        pts, np.ascontiguousarray(g0, np.float64), float(hull.voxel_size_mm), occ, float(cap_mm), out
    )
    return out


def fit_quality(hull, surface, frames_posed) -> tuple:
    """(outside_fraction, residual_mm) of a posed surface against a hull (see the module doc).

    Parameters
    ----------
    hull : engine.voxels.hull.Hull
    surface : engine.model.surface.Surface
    frames_posed : (n_links, 4, 4) float64
        The posed link frames in the world, mm (:func:`engine.model.kinematics.forward_nb`).
    """
    from ..model.kinematics import pose_points_nb
    from ..voxels.contain import contains_serial

    verts = pose_points_nb(frames_posed, surface.local, np.ascontiguousarray(surface.link, np.int64))
    # hull.contains' test on one thread: a few thousand points are less work than waking a pool
    g0, occ = hull.occupancy_grid()
    inside = np.empty(len(verts), np.bool_)
    contains_serial(verts, np.ascontiguousarray(g0, np.float64), float(hull.voxel_size_mm), occ, inside)
    out = ~inside
    if not out.any():
        return 0.0, 0.0
    d = capped_distance(hull, verts[out])
    return float(out.mean()), float(math.sqrt((d * d).sum() / len(verts)))


def is_lost(outside, residual_mm, lost_outside=LOST_OUTSIDE, lost_residual_mm=LOST_RESIDUAL_MM) -> bool:
    """Does a fit of quality (``outside``, ``residual_mm``) look lost (see the module doc)?"""
    return outside > lost_outside or residual_mm > lost_residual_mm


def frame_lost(res, outside, residual, lost_outside, lost_residual_mm) -> str:
    """The tracker's lost rule (:mod:`engine.tracking.sequence`): why the fit ``res`` of quality
    (``outside``, ``residual``) looks lost, ``""`` if it does not. A fit of the silhouettes has its
    own verdict, a fit of the hull alone the hull rule (:func:`is_lost`) at these thresholds."""
    if getattr(res, "fitted_to", "hull") == "silhouettes":
        return res.lost_reason or ("lost" if res.lost else "")
    if not is_lost(outside, residual, lost_outside, lost_residual_mm):
        return ""
    return (
        f"{100 * outside:.1f} % of the surface outside the voxel model, {residual:.2f} mm RMS "
        f"outside (thresholds {100 * lost_outside:g} %, {lost_residual_mm:g} mm)"
    )


def better(a, b) -> bool:
    """Is a fit of quality ``a`` = (outside, residual_mm) better than one of quality ``b``?

    Fewer vertices outside first (compared to 1e-9, below one vertex in any surface), then the
    smaller residual.
    """
    return (round(a[0], 9), a[1]) < (round(b[0], 9), b[1])
