"""Triangulation of one world point from its pixels in several calibrated cameras (numpy).

Pixels (OpenCV: centres at integers, u = column, v = row) are undistorted to normalised
coordinates (:func:`undistort_normalised`, a fixed-point inversion of the distortion of
:mod:`engine.cameras.projection`), then the point is the weighted DLT (direct linear transform):
each view ``k`` with camera ``[R | t]`` and normalised ``(x, y)`` adds the rows
``w_k (x P3 - P1)`` and ``w_k (y P3 - P2)`` (``P_i`` the rows of ``[R | t]``), and X is the right
singular vector of the smallest singular value. Exact for exact pixels in two or more views.

Outliers (a detector's wrong finger in one view) are rejected by reprojection error: every pair
of views is triangulated, the pair whose point has the most views within ``threshold_px`` (ties:
the smaller sum of their errors) gives the inliers, and the weighted DLT over the inliers is
repeated until the inlier set stops changing. Units: mm, pixels.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np

from ..errors import HandHullError
from .projection import distort_points

#: Views whose reprojection error is below this are inliers (px; at 640x480 and the default
#: layout's 500 mm a pixel is about 0.54 mm on the hand, so 15 px is about 8 mm: a detector's
#: joint placed within a finger's width). Checked for MediaPipe on the peer benchmark's tuning
#: seed 0 (21 poses): 8, 15, 25, 40, 80 px and no rejection gave MPJPE means 14.1, 13.4, 13.4,
#: 13.8, 15.0 and 16.1 mm.
THRESHOLD_PX = 15.0
#: Fixed-point iterations of the undistortion (converges to 1e-12 for dist of a real lens).
UNDISTORT_ITERATIONS = 30


def undistort_normalised(uv, camera) -> np.ndarray:
    """Pixels (n, 2) of ``camera`` -> normalised undistorted coordinates (n, 2) (x / z, y / z)."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    K = camera.K
    if camera.is_fisheye:  # the fisheye model's rays (NaN beyond 90 deg off the axis)
        from .fisheye_lens import fisheye_rays

        rays = fisheye_rays(uv[:, 0], uv[:, 1], K, camera.fisheye_dist, math.pi / 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            return rays[:, :2] / np.where(rays[:, 2:] > 0, rays[:, 2:], np.nan)
    xd = (uv[:, 0] - K[0, 2]) / K[0, 0]
    yd = (uv[:, 1] - K[1, 2]) / K[1, 1]
    if not camera.has_distortion:
        return np.column_stack([xd, yd])
    x, y = xd.copy(), yd.copy()
    for _ in range(UNDISTORT_ITERATIONS):
        fx, fy = distort_points(x, y, camera.dist)
        x, y = x + (xd - fx), y + (yd - fy)
    return np.column_stack([x, y])


def dlt(normalised, cameras, weights=None) -> np.ndarray:
    """Weighted DLT point (3,) mm from normalised coordinates (k, 2) in ``cameras`` (k >= 2)."""
    xn = np.asarray(normalised, np.float64).reshape(-1, 2)
    w = np.ones(len(xn)) if weights is None else np.asarray(weights, np.float64)
    rows = []
    for (x, y), cam, wk in zip(xn, cameras, w):
        P = np.hstack([cam.R, cam.t[:, None]])
        rows.append(wk * (x * P[2] - P[0]))
        rows.append(wk * (y * P[2] - P[1]))
    A = np.asarray(rows)
    # scale columns so that mm-sized translations do not dominate the conditioning
    scale = np.maximum(np.abs(A).max(axis=0), 1e-300)
    _, _, vt = np.linalg.svd(A / scale)
    X = vt[-1] / scale
    if abs(X[3]) < 1e-300:
        return np.full(3, np.nan)
    return X[:3] / X[3]


def reprojection_px(X, uv, cameras) -> np.ndarray:
    """Pixel distance (k,) of ``X`` projected in each camera to ``uv`` (k, 2); inf when the
    point is not in front of the camera."""
    out = np.empty(len(cameras))
    for k, cam in enumerate(cameras):
        p = cam.project(np.asarray(X, np.float64)[None])[0]
        d = float(np.hypot(*(p - uv[k])))
        out[k] = d if np.isfinite(d) else np.inf
    return out


def triangulate(uv, cameras, weights=None, threshold_px=THRESHOLD_PX, max_rounds=5):
    """One point from its pixels in several views, with outlier rejection (module doc).

    Parameters
    ----------
    uv : (k, 2) float64, pixels of the point in each of the k views
    cameras : list of k Camera
    weights : (k,) float64 >= 0 or None, the views' confidences (rows of the DLT scaled by them)
    threshold_px : float > 0, inlier reprojection error
    max_rounds : int, refits of the inlier set at most

    Returns
    -------
    X : (3,) float64, mm (NaN when fewer than two views agree)
    inliers : (k,) bool
    errors : (k,) float64, reprojection error of X in every view, px
    """
    uv = np.asarray(uv, np.float64)
    k = len(cameras)
    if uv.shape != (k, 2):
        raise HandHullError(f"triangulate: uv must be ({k}, 2) for {k} cameras, got {uv.shape}")
    w = np.ones(k) if weights is None else np.asarray(weights, np.float64)
    if w.shape != (k,) or not np.all(np.isfinite(w)) or np.any(w < 0):
        raise HandHullError(f"triangulate: weights must be {k} finite numbers >= 0")
    if not (np.isfinite(threshold_px) and threshold_px > 0):
        raise HandHullError(f"triangulate: threshold_px must be > 0, got {threshold_px!r}")
    none = (np.full(3, np.nan), np.zeros(k, bool), np.full(k, np.inf))
    usable = np.flatnonzero(np.all(np.isfinite(uv), axis=1) & (w > 0))
    if len(usable) < 2:
        return none
    xn = np.full((k, 2), np.nan)
    for i in usable:
        xn[i] = undistort_normalised(uv[i], cameras[i])[0]
    best = None
    for i, j in combinations(usable, 2):
        X = dlt(xn[[i, j]], [cameras[i], cameras[j]])
        if not np.all(np.isfinite(X)):
            continue
        err = reprojection_px(X, uv, cameras)
        inl = np.isfinite(err) & (err < threshold_px)
        inl[[n for n in range(k) if n not in usable]] = False
        key = (-int(inl.sum()), float(err[inl].sum()))
        if inl[i] and inl[j] and (best is None or key < best[0]):
            best = (key, inl)
    if best is None:
        return none
    inl = best[1]
    for _ in range(max_rounds):
        idx = np.flatnonzero(inl)
        X = dlt(xn[idx], [cameras[i] for i in idx], w[idx])
        err = reprojection_px(X, uv, cameras)
        new = np.isfinite(err) & (err < threshold_px)
        new[[n for n in range(k) if n not in usable]] = False
        if new.sum() < 2 or np.array_equal(new, inl):
            break
        inl = new
    used = np.zeros(k, bool)
    used[idx] = True  # the views X was solved from
    return X, used, err
