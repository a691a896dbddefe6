"""Slow, obvious twins of the carving kernels, and analytic test scenes, for tests/test_carve.py.

The twin re-implements the node test of :mod:`engine.carve` (module doc) in plain Python: world
corners through ``Camera.to_camera`` / ``Camera.project``, pixel counts by summing the mask slice,
one recursive visit per node. It reuses only the per-camera distortion constants of the wrapper
(``_distortion_info``), never the kernels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from engine.cameras.projection import NEAR_MM
from engine.voxels.carve import _distortion_info
from engine.voxels.hull import EMPTY, FULL, PARTIAL

OFFSETS = np.array([[a & 1, (a >> 1) & 1, (a >> 2) & 1] for a in range(8)])


def naive_view_state(cam, corners, mask, dinfo, pad, full_pad=1.0):
    """State of a cube (8 world corners, mm) in one view, per the rules of engine.carve."""
    full_pad = max(full_pad, pad)
    pc = cam.to_camera(corners)
    z = pc[:, 2]
    behind = z <= NEAR_MM
    if behind.all():
        return EMPTY
    if behind.any():
        return PARTIAL
    xn, yn = pc[:, 0] / z, pc[:, 1] / z
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    if cam.has_distortion:
        _, bx0, bx1, by0, by1, rmax2 = dinfo
        if xn.max() < bx0 or xn.min() > bx1 or yn.max() < by0 or yn.min() > by1:
            return EMPTY
        r2 = xn**2 + yn**2
        if r2.max() > rmax2:
            return PARTIAL
        uv = cam.project(corners)
        k1, k2, p1, p2, k3 = cam.dist
        rho2 = r2.max()
        rho = math.sqrt(rho2)
        g1 = abs(k1) + 2 * abs(k2) * rho2 + 3 * abs(k3) * rho2**2
        g2 = 2 * abs(k2) + 6 * abs(k3) * rho2
        second = 6 * rho * g1 + 4 * rho**3 * g2 + 6 * max(abs(p1), abs(p2))
        span2 = (xn.max() - xn.min()) ** 2 + (yn.max() - yn.min()) ** 2
        padt = pad + max(fx, fy) * math.sqrt(2) / 4 * span2 * second
    else:
        uv = np.column_stack([fx * xn + cx, fy * yn + cy])
        padt = pad
    h, w = mask.shape
    # full test: lattice rectangle (pad 1), inside the image and all foreground
    lo, hi = uv.min(axis=0) - padt - (full_pad - pad), uv.max(axis=0) + padt + (full_pad - pad)
    c0, c1, r0, r1 = math.ceil(lo[0]), math.floor(hi[0]), math.ceil(lo[1]), math.floor(hi[1])
    if c0 >= 0 and r0 >= 0 and c1 <= w - 1 and r1 <= h - 1:
        count = int(mask[r0 : r1 + 1, c0 : c1 + 1].sum())
        if count == (c1 - c0 + 1) * (r1 - r0 + 1):
            return FULL
    # empty test: cell rectangle (pad), pixel centres outside the image are background
    lo, hi = uv.min(axis=0) - padt, uv.max(axis=0) + padt
    c0, c1 = max(math.ceil(lo[0]), 0), min(math.floor(hi[0]), w - 1)
    r0, r1 = max(math.ceil(lo[1]), 0), min(math.floor(hi[1]), h - 1)
    if c1 < c0 or r1 < r0 or mask[r0 : r1 + 1, c0 : c1 + 1].sum() == 0:
        return EMPTY
    return PARTIAL


def naive_carve(masks, cameras, level, partial, root_edge_mm, origin_mm, pad=1.0, inherit=True):
    """-> (states: dict (level, i, j, k) -> state, voxels: set of finest (i, j, k))."""
    masks = [np.asarray(m) > 0 for m in masks]
    dinfo = [_distortion_info(c, pad) for c in cameras]
    origin = np.asarray(origin_mm, dtype=np.float64)
    states, voxels = {}, set()

    def visit(lev, ijk, views):
        e = root_edge_mm / 2**lev
        corners = origin + (np.asarray(ijk) + OFFSETS) * e
        state, left = FULL, []
        for c in views:
            r = naive_view_state(cameras[c], corners, masks[c], dinfo[c], pad)
            if r == EMPTY:
                state = EMPTY
                break
            if r == PARTIAL:
                state = PARTIAL
                left.append(c)
        states[(lev, *ijk)] = state
        if state == FULL or (state == PARTIAL and lev == level and partial == "keep"):
            s = 2 ** (level - lev)
            for a in range(s):
                for b in range(s):
                    for d in range(s):
                        voxels.add((ijk[0] * s + a, ijk[1] * s + b, ijk[2] * s + d))
        if state == PARTIAL and lev < level:
            nxt = left if inherit else list(range(len(cameras)))
            for o in OFFSETS:
                visit(lev + 1, tuple(int(v) for v in 2 * np.asarray(ijk) + o), nxt)

    visit(0, (0, 0, 0), list(range(len(cameras))))
    return states, voxels


# ---------------------------------------------------------------------------------------------
# analytic scenes: capsules (a sphere is a capsule with a == b)


def pixel_rays(cam):
    """Unit world directions (h * w, 3) of every pixel centre's ray, row-major."""
    rows, cols = np.mgrid[0 : cam.height, 0 : cam.width]
    pix = np.column_stack([cols.ravel(), rows.ravel()]).astype(np.float64)
    if cam.has_distortion:
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)
        xn = cv2.undistortPointsIter(pix.reshape(-1, 1, 2), cam.K, cam.dist, None, None, crit).reshape(-1, 2)
    else:
        xn = (pix - cam.K[[0, 1], [2, 2]]) / cam.K[[0, 1], [0, 1]]
    d = np.column_stack([xn, np.ones(len(xn))]) @ cam.R  # R^T applied to each row
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def capsule_mask(cam, capsules):
    """Exact mask: a pixel is foreground iff its centre's ray hits one of the capsules
    ((a (3,), b (3,), radius) in mm, all in front of the camera)."""
    u = pixel_rays(cam)
    c = cam.center
    hit = np.zeros(len(u), bool)
    for a, b, r in capsules:
        a, b = np.asarray(a, float), np.asarray(b, float)
        D = b - a
        w0 = a - c
        du = u @ D
        wu = u @ w0
        qa = D @ D - du**2
        qb = w0 @ D - wu * du
        t = np.clip(np.where(qa > 1e-12, -qb / np.where(qa > 1e-12, qa, 1.0), 0.0), 0.0, 1.0)
        w = w0 + t[:, None] * D
        d2 = np.einsum("ij,ij->i", w, w) - np.einsum("ij,ij->i", w, u) ** 2
        hit |= d2 <= r * r
    return np.where(hit.reshape(cam.height, cam.width), 255, 0).astype(np.uint8)


def capsule_distance(points, capsules):
    """Signed-free distance (n,) from points to the union's surface inside test: < 0 inside."""
    points = np.asarray(points, float)
    out = np.full(len(points), np.inf)
    for a, b, r in capsules:
        a, b = np.asarray(a, float), np.asarray(b, float)
        D = b - a
        t = np.clip(((points - a) @ D) / max(D @ D, 1e-12), 0.0, 1.0)
        out = np.minimum(out, np.linalg.norm(points - (a + t[:, None] * D), axis=1) - r)
    return out


def brute_distance(points, origin, h, ijk):
    """Exact distance (n,) from points to the union of the voxel cubes, and a nearest point."""
    lo = origin + ijk * h
    best = np.full(len(points), np.inf)
    for k, p in enumerate(points):
        q = np.clip(p, lo, lo + h)
        best[k] = np.sqrt(((p - q) ** 2).sum(axis=1).min())
    return best
