"""Silhouette simulator: rasterise a closed triangle mesh into one binary mask per camera.

A pixel is foreground when its centre (integer coordinates, OpenCV convention) lies inside or
on the edge of a projected front-facing triangle. For a closed mesh the front faces cover the
whole silhouette, so back faces are skipped. Vertices are projected with the camera's
distortion through the one kernel of :mod:`engine.cameras.projection`; edges stay straight
between projected vertices (exact for dist = 0). A fisheye camera
(:mod:`engine.cameras.fisheye`) is rendered the same way, its vertices projected through the
fisheye model (:meth:`Camera.project`): a mesh edge of a few mm spans a few pixels, over which
the fisheye's bend of a straight edge is far below a pixel. Triangles with a vertex that is not projectable
(camera depth ``<= NEAR_MM`` = 1 mm, that module's near-plane rule) are skipped (the hand must be
in front).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..cameras.projection import NEAR_MM, world_to_pixel
from ..errors import HandHullError


def stack_cameras(cameras):
    """Cameras -> contiguous arrays for the kernels: intr (c, 4) fx, fy, cx, cy, R (c, 3, 3),
    t (c, 3), dist (c, 5), sizes (c, 2) int64 [height, width]."""
    intr = np.ascontiguousarray(
        [[c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]] for c in cameras], dtype=np.float64
    )
    R = np.ascontiguousarray([c.R for c in cameras], dtype=np.float64)
    t = np.ascontiguousarray([c.t for c in cameras], dtype=np.float64)
    dist = np.ascontiguousarray([c.dist for c in cameras], dtype=np.float64)
    sizes = np.ascontiguousarray([[c.height, c.width] for c in cameras], dtype=np.int64)
    return intr, R, t, dist, sizes


@njit(cache=True)
def camera_centre(R, t):
    """The camera centre in the world (mm), for back-face culling in 3D."""
    cx = -(R[0, 0] * t[0] + R[1, 0] * t[1] + R[2, 0] * t[2])
    cy = -(R[0, 1] * t[0] + R[1, 1] * t[1] + R[2, 1] * t[2])
    cz = -(R[0, 2] * t[0] + R[1, 2] * t[1] + R[2, 2] * t[2])
    return cx, cy, cz


@njit(cache=True)
def front_triangle(verts, uv, face, cx, cy, cz):
    """Pixel corners (x0, y0, x1, y1, x2, y2) and twice the signed area of ``face`` (3,) projected
    (``uv`` (n, 2), NaN where a vertex is not projectable); the area is 0 for a back face (seen from
    the camera centre (cx, cy, cz)), an edge-on one or one with a vertex not projectable."""
    a = face[0]
    b = face[1]
    c = face[2]
    ex = verts[b, 0] - verts[a, 0]
    ey = verts[b, 1] - verts[a, 1]
    ez = verts[b, 2] - verts[a, 2]
    fx = verts[c, 0] - verts[a, 0]
    fy = verts[c, 1] - verts[a, 1]
    fz = verts[c, 2] - verts[a, 2]
    nx = ey * fz - ez * fy
    ny = ez * fx - ex * fz
    nz = ex * fy - ey * fx
    x0 = uv[a, 0]
    y0 = uv[a, 1]
    x1 = uv[b, 0]
    y1 = uv[b, 1]
    x2 = uv[c, 0]
    y2 = uv[c, 1]
    if nx * (verts[a, 0] - cx) + ny * (verts[a, 1] - cy) + nz * (verts[a, 2] - cz) >= 0.0:
        return x0, y0, x1, y1, x2, y2, 0.0  # back face (or edge-on)
    if np.isnan(x0) or np.isnan(x1) or np.isnan(x2):
        return x0, y0, x1, y1, x2, y2, 0.0
    return x0, y0, x1, y1, x2, y2, (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)


@njit(cache=True)
def _raster_one(verts, faces, intr, R, t, dist, near, h, w, mask):
    nv = verts.shape[0]
    uv = np.empty((nv, 2))
    for i in range(nv):
        _, u, v = world_to_pixel(R, t, intr, dist, verts[i, 0], verts[i, 1], verts[i, 2], near)
        uv[i, 0] = u
        uv[i, 1] = v
    _fill(verts, faces, uv, R, t, h, w, mask)


@njit(parallel=True, cache=True)
def _raster_uv_all(verts, faces, uv, R, t, sizes, out):
    for k in prange(R.shape[0]):
        _fill(verts, faces, uv[k], R[k], t[k], sizes[k, 0], sizes[k, 1], out[k])


@njit(cache=True)
def _fill(verts, faces, uv, R, t, h, w, mask):
    """Fill the front faces of a mesh whose vertices project to ``uv`` (n, 2) px (NaN: not
    projectable) into ``mask`` (h, w) uint8."""
    cx, cy, cz = camera_centre(R, t)
    for f in range(faces.shape[0]):
        x0, y0, x1, y1, x2, y2, area = front_triangle(verts, uv, faces[f], cx, cy, cz)
        if area == 0.0:
            continue  # a back face, edge-on, or not projectable
        s = 1.0 if area > 0 else -1.0
        c0 = max(0, int(np.ceil(min(x0, min(x1, x2)))))
        c1 = min(w - 1, int(np.floor(max(x0, max(x1, x2)))))
        r0 = max(0, int(np.ceil(min(y0, min(y1, y2)))))
        r1 = min(h - 1, int(np.floor(max(y0, max(y1, y2)))))
        for r in range(r0, r1 + 1):
            py = float(r)
            for col in range(c0, c1 + 1):
                px = float(col)
                e0 = s * ((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0))
                e1 = s * ((x2 - x1) * (py - y1) - (y2 - y1) * (px - x1))
                e2 = s * ((x0 - x2) * (py - y2) - (y0 - y2) * (px - x2))
                if e0 >= 0.0 and e1 >= 0.0 and e2 >= 0.0:
                    mask[r, col] = 255


@njit(parallel=True, cache=True)
def _raster_all(verts, faces, intr, R, t, dist, near, sizes, out):
    for k in prange(intr.shape[0]):
        _raster_one(verts, faces, intr[k], R[k], t[k], dist[k], near, sizes[k, 0], sizes[k, 1], out[k])


def rasterize(vertices: np.ndarray, faces: np.ndarray, cameras) -> list:
    """Masks of a closed mesh seen by each camera.

    Parameters
    ----------
    vertices : (v, 3) float64, world mm
    faces : (f, 3) int, outward-wound
    cameras : list of Camera

    Returns
    -------
    list of (height, width) uint8 arrays, 255 = hand, 0 = background, one per camera.
    """
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if verts.ndim != 2 or verts.shape[1] != 3 or not np.isfinite(verts).all():
        raise HandHullError("vertices must be a finite (v, 3) array")
    intr, R, t, dist, sizes = stack_cameras(cameras)
    hmax, wmax = int(sizes[:, 0].max()), int(sizes[:, 1].max())
    out = np.zeros((len(cameras), hmax, wmax), np.uint8)
    if any(c.is_fisheye for c in cameras):  # vertices through each camera's own model
        uv = np.ascontiguousarray([c.project(verts) for c in cameras], dtype=np.float64)
        _raster_uv_all(verts, faces, uv, R, t, sizes, out)
    else:
        _raster_all(verts, faces, intr, R, t, dist, NEAR_MM, sizes, out)
    return [out[k, : c.height, : c.width] for k, c in enumerate(cameras)]


def simulate(rig, q, cameras, surface=None, base=None) -> list:
    """The paper's hand-pose simulator: masks of the rig posed at ``q``, one per camera."""
    from ..model.kinematics import forward_nb
    from ..model.surface import build_surface, posed_vertices

    surface = build_surface(rig) if surface is None else surface
    rig.check_limits(q)
    verts = posed_vertices(surface, forward_nb(rig, q, base))
    return rasterize(verts, surface.faces, cameras)
