"""OpenCV's fisheye lens model (numpy): projection of world points and viewing rays of pixels.

Model (``cv2.fisheye``, no skew): ``(x, y, z) = R @ X + t`` (mm, the camera frame of
:mod:`engine.cameras.camera`); ``theta = atan(sqrt(x^2 + y^2) / z)``, the angle off the axis;
``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``; pixels
``u = fx theta_d x / rho + cx``, ``v = fy theta_d y / rho + cy`` with ``rho = sqrt(x^2 + y^2)``.
Points at camera depth ``z <= NEAR_MM`` are not projectable (NaN), the engine's one near-plane
rule (:mod:`engine.cameras.projection`). What the engine does with such cameras downstream is
:mod:`engine.cameras.fisheye`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import CameraError
from .projection import NEAR_MM

#: Newton steps when inverting theta_d(theta) (quadratic convergence: 1e-15 rad in < 8 steps).
NEWTON_STEPS = 12


def theta_d(theta, k):
    """Distorted angle of the fisheye model (arrays of rad) -> rad."""
    t2 = theta * theta
    return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def _dtheta_d(theta, k):
    t2 = theta * theta
    return 1.0 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))


def project_fisheye(points, R, t, K, k) -> np.ndarray:
    """World points (n, 3) mm -> fisheye pixels (n, 2); NaN at or behind the near plane.

    ``K`` (3, 3) intrinsics, ``k`` (4,) OpenCV fisheye k1..k4 (module doc)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise CameraError(f"points must have shape (n, 3), got {p.shape}")
    c = p @ np.asarray(R, dtype=np.float64).T + np.asarray(t, dtype=np.float64)
    z = c[:, 2]
    ok = z > NEAR_MM
    zs = np.where(ok, z, 1.0)
    a, b = c[:, 0] / zs, c[:, 1] / zs
    r = np.hypot(a, b)
    th = np.arctan(r)
    scale = np.where(r > 1e-12, theta_d(th, np.asarray(k, dtype=np.float64)) / np.maximum(r, 1e-300), 1.0)
    u = K[0, 0] * a * scale + K[0, 2]
    v = K[1, 1] * b * scale + K[1, 2]
    out = np.column_stack([u, v])
    out[~ok] = np.nan
    return out


def fisheye_rays(u, v, K, k, theta_max=None):
    """Fisheye pixels (arrays) -> unit viewing rays (..., 3) in the camera frame.

    Inverts ``theta_d`` by Newton's method from ``theta = theta_d``; rays at more than
    ``theta_max`` rad off the axis (default: any beyond pi) come back NaN."""
    xd = (np.asarray(u, dtype=np.float64) - K[0, 2]) / K[0, 0]
    yd = (np.asarray(v, dtype=np.float64) - K[1, 2]) / K[1, 1]
    rd = np.hypot(xd, yd)
    k = np.asarray(k, dtype=np.float64)
    th = rd.copy()
    for _ in range(NEWTON_STEPS):
        th = th - (theta_d(th, k) - rd) / _dtheta_d(th, k)
    limit = math.pi if theta_max is None else theta_max
    bad = ~(np.isfinite(th) & (th >= 0) & (th <= limit) & (np.abs(theta_d(th, k) - rd) < 1e-9))
    s = np.where(rd > 1e-12, np.sin(th) / np.maximum(rd, 1e-300), 1.0)
    rays = np.stack([xd * s, yd * s, np.cos(th)], axis=-1)
    rays[bad] = np.nan
    return rays
