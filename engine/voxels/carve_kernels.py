"""Numba kernels of octree carving: the per-view node test, level classification, split, expand.

Owns no policy: :mod:`engine.carve` validates, prepares the per-camera arrays and documents the
rules (read its module doc first). Frames: world mm -> camera frame (OpenCV) -> normalised
coordinates (x/z, y/z) -> pixels with integer centres (:mod:`engine.cameras.projection`: the one
distortion kernel and the near plane, passed in as ``near``); summed-area tables as in
:mod:`engine.sat`.

Per-camera arrays (c cameras): base (c, 3) camera-frame position of the root min corner;
E (c, 3, 3) with E[c, a] the camera-frame vector of one node edge along world axis a at the
level being tested; intr (c, 4) fx, fy, cx, cy; dist (c, 5) k1, k2, p1, p2, k3; dinfo (c, 6)
has_dist, undistorted image box x0, x1, y0, y1 (normalised), r_max^2; sizes (c, 7) int64
(h, w, then the foreground box's first row and column, height and width, and the table's unit:
what one foreground pixel adds, 1 or 255); sats (c, H + 1, W + 1) int32, the tables of the
foreground boxes (:func:`engine.voxels.sat.cropped_tables`).
Arrays are indexed, never sliced, inside the loops (a slice costs two reference-count updates).
Views still to test are bits of an int64.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..cameras.projection import normalised_to_pixel
from .octree_kernels import assemble_voxels, count_states, next_level

EMPTY, FULL, PARTIAL = 0, 1, 2  # as engine.hull (kept literal here: numba globals are frozen)


@njit(cache=True, inline="always")
def _count(c, r0, r1, c0, c1, sizes, sats):
    """Foreground pixels of view c in rows r0..r1, columns c0..c1 (inclusive, inside the image),
    times the table's unit ``sizes[c, 6]``, from its table of the foreground box
    (engine.voxels.sat.cropped_tables): the rectangle is clipped to the box, outside which there
    is no foreground."""
    a0 = max(r0 - sizes[c, 2], 0)
    a1 = min(r1 - sizes[c, 2], sizes[c, 4] - 1)
    b0 = max(c0 - sizes[c, 3], 0)
    b1 = min(c1 - sizes[c, 3], sizes[c, 5] - 1)
    if a1 < a0 or b1 < b0:
        return 0
    return sats[c, a1 + 1, b1 + 1] - sats[c, a0, b1 + 1] - sats[c, a1 + 1, b0] + sats[c, a0, b0]


@njit(cache=True, inline="always")
def _rect_state(umin, umax, vmin, vmax, padt, c, sizes, sats, pad, pad_full):
    """State in view c of the pixel box [umin, umax] x [vmin, vmax] padded by ``padt`` (the
    cell rectangle) and by ``padt + pad_full - pad`` (the lattice rectangle); see engine.carve."""
    h = sizes[c, 0]
    w = sizes[c, 1]
    # full test: the lattice rectangle (pixel centres enclosing the box), inside the image
    grow = pad_full - pad
    lo_x = umin - padt - grow
    hi_x = umax + padt + grow
    lo_y = vmin - padt - grow
    hi_y = vmax + padt + grow
    if lo_x > -1.0 and lo_y > -1.0 and hi_x < w and hi_y < h:
        c0 = int(math.ceil(lo_x))
        c1 = int(math.floor(hi_x)) + 1
        r0 = int(math.ceil(lo_y))
        r1 = int(math.floor(hi_y)) + 1
        count = _count(c, r0, r1 - 1, c0, c1 - 1, sizes, sats)
        if count == (c1 - c0) * (r1 - r0) * sizes[c, 6]:
            return FULL
        if count == 0:
            return EMPTY  # the cell rectangle lies inside the lattice rectangle
        if grow == 0.0:
            return PARTIAL  # the cell rectangle is this one (the default pad): no second count
    # empty test: the cell rectangle; pixel centres outside the image are background
    lo_x = umin - padt
    hi_x = umax + padt
    lo_y = vmin - padt
    hi_y = vmax + padt
    if hi_x < 0.0 or lo_x > w - 1.0 or hi_y < 0.0 or lo_y > h - 1.0:
        return EMPTY
    c0 = max(int(math.ceil(max(lo_x, -1.0))), 0)
    c1 = min(int(math.floor(min(hi_x, float(w)))), w - 1)
    r0 = max(int(math.ceil(max(lo_y, -1.0))), 0)
    r1 = min(int(math.floor(min(hi_y, float(h)))), h - 1)
    if c1 < c0 or r1 < r0:
        return EMPTY
    if _count(c, r0, r1, c0, c1, sizes, sats) == 0:
        return EMPTY
    return PARTIAL


@njit(cache=True, inline="always")
def _distortion_pad(xmin, xmax, ymin, ymax, r2max, c, intr, dist, dinfo, pad):
    """Padding (px) of a node in distorted view c: ``pad`` plus the bend bound of engine.carve;
    -1 when the node misses the undistorted image region (empty), -2 when a corner lies beyond
    r_max (partial: no bound)."""
    if xmax < dinfo[c, 1] or xmin > dinfo[c, 2] or ymax < dinfo[c, 3] or ymin > dinfo[c, 4]:
        return -1.0
    if r2max > dinfo[c, 5]:
        return -2.0
    k1 = abs(dist[c, 0])
    k2 = abs(dist[c, 1])
    k3 = abs(dist[c, 4])
    rho = math.sqrt(r2max)
    g1 = k1 + 2.0 * k2 * r2max + 3.0 * k3 * r2max * r2max
    g2 = 2.0 * k2 + 6.0 * k3 * r2max
    second = 6.0 * rho * g1 + 4.0 * rho * r2max * g2 + 6.0 * max(abs(dist[c, 2]), abs(dist[c, 3]))
    span2 = (xmax - xmin) ** 2 + (ymax - ymin) ** 2
    return pad + max(intr[c, 0], intr[c, 1]) * 0.3535533905932738 * span2 * second  # sqrt(2) / 4


@njit(cache=True, inline="always")
def _decide(
    xmin, xmax, ymin, ymax, r2max, umin, umax, vmin, vmax, c, intr, dist, dinfo, sizes, sats, pad, pad_full
):
    """State in view c of a node whose corners (all in front) have the normalised box
    [xmin, xmax] x [ymin, ymax], largest squared radius r2max and, for a distorted camera, the
    distorted pixel box [umin, umax] x [vmin, vmax] (ignored without distortion)."""
    if dinfo[c, 0] != 0.0:
        padt = _distortion_pad(xmin, xmax, ymin, ymax, r2max, c, intr, dist, dinfo, pad)
        if padt == -1.0:
            return EMPTY  # misses the undistorted image region
        if padt == -2.0:
            return PARTIAL  # distortion not one-to-one out there: no bound
    else:
        umin = intr[c, 0] * xmin + intr[c, 2]
        umax = intr[c, 0] * xmax + intr[c, 2]
        vmin = intr[c, 1] * ymin + intr[c, 3]
        vmax = intr[c, 1] * ymax + intr[c, 3]
        padt = pad
    return _rect_state(umin, umax, vmin, vmax, padt, c, sizes, sats, pad, pad_full)


@njit(cache=True, inline="always")
def _distort_px(xn, yn, c, intr, dist):
    """Pixel (u, v) of a normalised point through camera c's distortion (the one kernel of
    :mod:`engine.cameras.projection`; here only the camera's row is unpacked)."""
    return normalised_to_pixel(
        xn,
        yn,
        intr[c, 0],
        intr[c, 1],
        intr[c, 2],
        intr[c, 3],
        dist[c, 0],
        dist[c, 1],
        dist[c, 2],
        dist[c, 3],
        dist[c, 4],
    )


@njit(cache=True)
def _classify_root(base, E, intr, dist, dinfo, sizes, sats, pad, pad_full, near, state, views_out, ntests):
    """Classify the root node (level 0, ijk 0) in every view: one-slot outputs."""
    s = FULL
    left = np.int64(0)
    t = 0
    for c in range(base.shape[0]):
        t += 1
        xmin = np.inf
        xmax = -np.inf
        ymin = np.inf
        ymax = -np.inf
        umin = np.inf
        umax = -np.inf
        vmin = np.inf
        vmax = -np.inf
        r2max = 0.0
        behind = 0
        for corner in range(8):
            a = float(corner & 1)
            b = float((corner >> 1) & 1)
            d = float((corner >> 2) & 1)
            z = base[c, 2] + a * E[c, 0, 2] + b * E[c, 1, 2] + d * E[c, 2, 2]
            if z <= near:
                behind += 1
                continue
            xn = (base[c, 0] + a * E[c, 0, 0] + b * E[c, 1, 0] + d * E[c, 2, 0]) / z
            yn = (base[c, 1] + a * E[c, 0, 1] + b * E[c, 1, 1] + d * E[c, 2, 1]) / z
            xmin = min(xmin, xn)
            xmax = max(xmax, xn)
            ymin = min(ymin, yn)
            ymax = max(ymax, yn)
            r2max = max(r2max, xn * xn + yn * yn)
            u, v = _distort_px(xn, yn, c, intr, dist)
            umin = min(umin, u)
            umax = max(umax, u)
            vmin = min(vmin, v)
            vmax = max(vmax, v)
        if behind == 8:
            r = EMPTY
        elif behind > 0:
            r = PARTIAL
        else:
            r = _decide(
                xmin,
                xmax,
                ymin,
                ymax,
                r2max,
                umin,
                umax,
                vmin,
                vmax,
                c,
                intr,
                dist,
                dinfo,
                sizes,
                sats,
                pad,
                pad_full,
            )
        if r == EMPTY:
            s = EMPTY
            left = np.int64(0)
            break
        if r == PARTIAL:
            s = PARTIAL
            left |= np.int64(1) << c
    state[0] = s
    views_out[0] = left
    ntests[0] = t


#: Lattice point (of the 27, n = lx + 3 ly + 9 lz) of child k's min corner, and of its corner j
#: relative to that; bit n of CHILD_POINTS[k] is set for the 8 points of child k.
CHILD_BASE = np.array([(k & 1) + 3 * ((k >> 1) & 1) + 9 * ((k >> 2) & 1) for k in range(8)], np.int64)
CORNER_STEP = CHILD_BASE.copy()
CHILD_POINTS = np.array([sum(1 << int(b + o) for o in CORNER_STEP) for b in CHILD_BASE], np.int64)
#: Children still alive for the straight projection of all 27 lattice points (fewer: only the
#: points they need, one by one); used where the affine boxes are not (distortion, near plane,
#: a margin over AFFINE_MAX_PX).
FAST_MIN_ALIVE = 4
#: Largest bound (px) on the second-order term for which a pinhole view's children get affine
#: boxes (:func:`_affine_frame`); over it, the exact projection. The bound is about 0.03 px for
#: 2 mm children at 500 mm (f = 930 px) and 4 times more per coarser level, so the boxes of the
#: finest two levels are affine and those of the coarse ones (a few thousand nodes) exact
#: (1/8 px left most of level 7 exact, and the finest level of a level-7 carve slower than exact).
AFFINE_MAX_PX = 0.25
#: Largest bound (px) on the third-order rest for which :func:`_second_order_lattice`'s boxes
#: are certified (:func:`_certified_state`) instead of projecting the corners: about 2e-4 px for
#: 2 mm children at 500 mm, 8 times more per coarser level.
SECOND_ORDER_MAX_PX = 0.02
#: Added to the affine bound (px): covers the rounding of the affine arithmetic in float64
#: (about 1e-12 px at these magnitudes) many times over.
AFFINE_SLACK_PX = 1e-7


@njit(cache=True, inline="always")
def _pinhole_lattice(x0, y0, z0, e00, e01, e02, e10, e11, e12, e20, e21, e22, fx, fy, cx, cy, scratch):
    """Pixels of the 27 lattice points of a parent's children in a camera without distortion
    into scratch rows 2 (u) and 3 (v), then the children's pixel boxes: umin, umax, vmin, vmax
    of child k in rows 10, 11, 4, 5 at column k (the other rows are work space). Returns the
    smallest lattice depth (mm); the boxes are only meaningful when it exceeds the near plane.
    Same arithmetic, point by point, as the general loop of :func:`_classify_block`, so the
    same boxes bit for bit."""
    us = scratch[2]
    vs = scratch[3]
    zmin = np.inf
    for lz in range(3):
        for ly in range(3):
            for lx in range(3):
                n = lx + 3 * ly + 9 * lz
                z = z0 + lx * e02 + ly * e12 + lz * e22
                zmin = min(zmin, z)
                iz = 1.0 / z
                xn = (x0 + lx * e00 + ly * e10 + lz * e20) * iz
                yn = (y0 + lx * e01 + ly * e11 + lz * e21) * iz
                us[n] = fx * xn + cx
                vs[n] = fy * yn + cy
    _child_boxes(scratch)
    return zmin


@njit(cache=True, inline="always")
def _child_boxes(scratch):
    """The pixel boxes of a parent's 8 children from its 27 lattice points (u in scratch row 2,
    v in row 3, n = lx + 3 ly + 9 lz): umin, umax, vmin, vmax of child k into rows 10, 11, 4, 5
    at column k (rows 0, 1, 6 to 9 are work space)."""
    us = scratch[2]
    vs = scratch[3]
    # the boxes of the 8 children as separable min / max: along x (27 -> 18 points), y (-> 12),
    # z (-> 8); a min or max is exact, so the order does not change the result
    for lz in range(3):
        for ly in range(3):
            for a in range(2):
                n = a + 3 * ly + 9 * lz
                m = a + 2 * ly + 6 * lz
                scratch[4, m] = min(us[n], us[n + 1])
                scratch[5, m] = max(us[n], us[n + 1])
                scratch[6, m] = min(vs[n], vs[n + 1])
                scratch[7, m] = max(vs[n], vs[n + 1])
    for lz in range(3):
        for b in range(2):
            for a in range(2):
                m = a + 2 * b + 6 * lz
                o = a + 2 * b + 4 * lz
                scratch[0, o] = min(scratch[4, m], scratch[4, m + 2])
                scratch[1, o] = max(scratch[5, m], scratch[5, m + 2])
                scratch[8, o] = min(scratch[6, m], scratch[6, m + 2])
                scratch[9, o] = max(scratch[7, m], scratch[7, m + 2])
    for k in range(8):
        scratch[10, k] = min(scratch[0, k], scratch[0, k + 4])
        scratch[11, k] = max(scratch[1, k], scratch[1, k + 4])
        scratch[4, k] = min(scratch[8, k], scratch[8, k + 4])
        scratch[5, k] = max(scratch[9, k], scratch[9, k + 4])


@njit(cache=True, inline="always")
def _second_order_lattice(E, base, intr, c, fi, fj, fk, near, scratch):
    """A parent's children's boxes in pinhole view c from the second-order expansion of the
    projection about the parent's centre M (its lowest lattice point (fi, fj, fk) in child edges
    plus one child edge along each axis), without a division per point.

    With the notation of :func:`_affine_frame` (t = d_z / Z_M, delta = (d_x - x_m d_z) / Z_M),
    exactly x = x_m + delta / (1 + t) = x_m + delta (1 - t) + delta t^2 / (1 + t), so lattice
    point n's pixel is u_m + du_n (1 - t_n) to within ``sum_a |du_a| T^2 / (1 - T)`` (T = zs /
    Z_M; about 2e-4 px for 2 mm children at 500 mm, a hundred times less than the first-order
    bound). The children's boxes of these points go into scratch rows 10, 11, 4, 5
    (:func:`_child_boxes`); returns that bound plus AFFINE_SLACK_PX (the float64 rounding),
    by which each box must be grown to hold the exact one, or -1 when some lattice point may lie
    at or before the near plane."""
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = _edges(E, c)
    xm = base[c, 0] + (fi + 1.0) * e00 + (fj + 1.0) * e10 + (fk + 1.0) * e20
    ym = base[c, 1] + (fi + 1.0) * e01 + (fj + 1.0) * e11 + (fk + 1.0) * e21
    zm = base[c, 2] + (fi + 1.0) * e02 + (fj + 1.0) * e12 + (fk + 1.0) * e22
    zs = abs(e02) + abs(e12) + abs(e22)
    if zm - zs <= near:
        return -1.0
    fx = intr[c, 0]
    fy = intr[c, 1]
    iz = 1.0 / zm
    xn = xm * iz
    yn = ym * iz
    du0 = fx * (e00 - xn * e02) * iz
    du1 = fx * (e10 - xn * e12) * iz
    du2 = fx * (e20 - xn * e22) * iz
    dv0 = fy * (e01 - yn * e02) * iz
    dv1 = fy * (e11 - yn * e12) * iz
    dv2 = fy * (e21 - yn * e22) * iz
    t0 = e02 * iz
    t1 = e12 * iz
    t2 = e22 * iz
    g = zs * iz
    g = g * g / (1.0 - g)
    rem = max(abs(du0) + abs(du1) + abs(du2), abs(dv0) + abs(dv1) + abs(dv2)) * g
    um = fx * xn + intr[c, 2]
    vm = fy * yn + intr[c, 3]
    us = scratch[2]
    vs = scratch[3]
    for lz in range(3):
        sz = lz - 1.0
        for ly in range(3):
            sy = ly - 1.0
            for lx in range(3):
                sx = lx - 1.0
                n = lx + 3 * ly + 9 * lz
                w = 1.0 - (sx * t0 + sy * t1 + sz * t2)
                us[n] = um + (sx * du0 + sy * du1 + sz * du2) * w
                vs[n] = vm + (sx * dv0 + sy * dv1 + sz * dv2) * w
    _child_boxes(scratch)
    return rem + AFFINE_SLACK_PX


@njit(cache=True, inline="always")
def _affine_frame(xm, ym, zm, e00, e01, e02, e10, e11, e12, e20, e21, e22, fx, fy, cx, cy, zs, near):
    """A parent's children's boxes in a camera without distortion from the parent's centre
    (camera frame xm, ym, zm) and its first-order expansion, padded by a bound on the rest.

    Lattice point n of the children's corners is M + d with d = sum_a s_a e_a, s_a in {-1, 0, 1}
    (M the parent's centre, e_a the child edges, zs = sum_a |e_a.z|). With x_m = X_M / Z_M,
    t = d_z / Z_M and delta = (d_x - x_m d_z) / Z_M, exactly x = x_m + delta / (1 + t), so
    x - (x_m + delta) = -delta t / (1 + t) and, as |t| <= T = zs / Z_M and |delta| <=
    sum_a |delta_a|, the pixel error of the affine image u_m + sum_a s_a du_a is at most
    ``sum_a |du_a| T / (1 - T)`` (likewise for v). Each child's affine box (its 8 corners are
    lattice points) grown by that bound and AFFINE_SLACK_PX therefore holds the exact box of its
    corners, so a rectangle test on it is conservative: EMPTY or FULL only where the exact box
    gives the same, a superset hull (engine.voxels.carve).

    Returns (bound px, ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2) for
    :func:`_affine_child`; bound -1 when some lattice point may lie at or before the near plane.
    """
    if zm - zs <= near:
        return -1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    iz = 1.0 / zm
    xn = xm * iz
    yn = ym * iz
    g = zs * iz
    g = g / (1.0 - g)
    du0 = fx * (e00 - xn * e02) * iz
    du1 = fx * (e10 - xn * e12) * iz
    du2 = fx * (e20 - xn * e22) * iz
    dv0 = fy * (e01 - yn * e02) * iz
    dv1 = fy * (e11 - yn * e12) * iz
    dv2 = fy * (e21 - yn * e22) * iz
    mu = (abs(du0) + abs(du1) + abs(du2)) * g
    mv = (abs(dv0) + abs(dv1) + abs(dv2)) * g
    um = fx * xn + cx
    vm = fy * yn + cy
    # child k = a + 2 b + 4 c spans s_a in {a - 1, a}: its box is the centre's plus
    # a du0 + b du1 + c du2, from [um - sum max(du, 0), um - sum min(du, 0)]
    ulo = um - mu - AFFINE_SLACK_PX - max(du0, 0.0) - max(du1, 0.0) - max(du2, 0.0)
    uhi = um + mu + AFFINE_SLACK_PX - min(du0, 0.0) - min(du1, 0.0) - min(du2, 0.0)
    vlo = vm - mv - AFFINE_SLACK_PX - max(dv0, 0.0) - max(dv1, 0.0) - max(dv2, 0.0)
    vhi = vm + mv + AFFINE_SLACK_PX - min(dv0, 0.0) - min(dv1, 0.0) - min(dv2, 0.0)
    return max(mu, mv), ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2


@njit(cache=True, inline="always")
def _edges(E, c):
    """Camera ``c``'s child edges in its frame, ``E[c]`` row by row as 9 scalars."""
    r0, r1, r2 = E[c, 0], E[c, 1], E[c, 2]
    return r0[0], r0[1], r0[2], r1[0], r1[1], r1[2], r2[0], r2[1], r2[2]


@njit(cache=True, inline="always")
def _parent_affine(E, base, intr, c, fi, fj, fk, near):
    """:func:`_affine_frame` of the parent whose lowest corner is lattice point (fi, fj, fk) (in
    child edges) in camera ``c``: the parent's centre is that corner plus one child edge along
    each axis. The one place both classifiers compute it, so their boxes agree bit for bit."""
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = _edges(E, c)
    x0 = base[c, 0] + fi * e00 + fj * e10 + fk * e20
    y0 = base[c, 1] + fi * e01 + fj * e11 + fk * e21
    z0 = base[c, 2] + fi * e02 + fj * e12 + fk * e22
    return _affine_frame(
        x0 + e00 + e10 + e20,
        y0 + e01 + e11 + e21,
        z0 + e02 + e12 + e22,
        e00,
        e01,
        e02,
        e10,
        e11,
        e12,
        e20,
        e21,
        e22,
        intr[c, 0],
        intr[c, 1],
        intr[c, 2],
        intr[c, 3],
        abs(e02) + abs(e12) + abs(e22),
        near,
    )


@njit(cache=True, inline="always")
def _affine_child(k, ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2):
    """(umin, umax, vmin, vmax) px of child k's box from :func:`_affine_frame`."""
    a = float(k & 1)
    b = float((k >> 1) & 1)
    c = float((k >> 2) & 1)
    su = a * du0 + b * du1 + c * du2
    sv = a * dv0 + b * dv1 + c * dv2
    return ulo + su, uhi + su, vlo + sv, vhi + sv


@njit(cache=True, inline="always")
def _exact_child_box(k, x0, y0, z0, e00, e01, e02, e10, e11, e12, e20, e21, e22, fx, fy, cx, cy):
    """(umin, umax, vmin, vmax) px of child k's 8 projected corners in a camera without
    distortion, every corner in front (the caller knows): lattice point n = lx + 3 ly + 9 lz of
    the parent whose lowest lattice point is (x0, y0, z0) in the camera's frame, with the
    arithmetic of :func:`_pinhole_lattice` and :func:`_classify_block`'s general loop, so the
    exact box bit for bit."""
    umin = np.inf
    umax = -np.inf
    vmin = np.inf
    vmax = -np.inf
    n0 = CHILD_BASE[k]
    for j in range(8):
        n = n0 + CORNER_STEP[j]
        lx = n % 3
        ly = (n // 3) % 3
        lz = n // 9
        z = z0 + lx * e02 + ly * e12 + lz * e22
        iz = 1.0 / z
        xn = (x0 + lx * e00 + ly * e10 + lz * e20) * iz
        yn = (y0 + lx * e01 + ly * e11 + lz * e21) * iz
        u = fx * xn + cx
        v = fy * yn + cy
        umin = min(umin, u)
        umax = max(umax, u)
        vmin = min(vmin, v)
        vmax = max(vmax, v)
    return umin, umax, vmin, vmax


@njit(cache=True, inline="always")
def _certified_state(
    r, k, umin, umax, vmin, vmax, shrink, E, base, intr, c, fi, fj, fk, sizes, sats, pad, pad_full
):
    """The exact corner box's state in pinhole view c of child k, given r, the state of its
    affine box grown by the bound (umin..vmax, holding the exact box B), and ``shrink``, twice
    the grown margin (the affine box shrunk by the bound, S, lies inside B).

    The state of a box is monotone in the box: a larger box's EMPTY or FULL holds for every box
    inside it (fewer pixels, all background or all foreground; still inside the image), and a
    smaller box's PARTIAL for every box holding it (both kinds of pixel, or foreground and the
    image border). So r EMPTY or FULL is B's state, and so is S's PARTIAL; only otherwise are
    the 8 corners projected exactly (:func:`_exact_child_box`). Bit for bit the exact carve."""
    if r != PARTIAL:
        return r
    if (
        _rect_state(
            umin + shrink, umax - shrink, vmin + shrink, vmax - shrink, pad, c, sizes, sats, pad, pad_full
        )
        == PARTIAL
    ):
        return PARTIAL
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = _edges(E, c)
    x0 = base[c, 0] + fi * e00 + fj * e10 + fk * e20
    y0 = base[c, 1] + fi * e01 + fj * e11 + fk * e21
    z0 = base[c, 2] + fi * e02 + fj * e12 + fk * e22
    bu0, bu1, bv0, bv1 = _exact_child_box(
        k,
        x0,
        y0,
        z0,
        e00,
        e01,
        e02,
        e10,
        e11,
        e12,
        e20,
        e21,
        e22,
        intr[c, 0],
        intr[c, 1],
        intr[c, 2],
        intr[c, 3],
    )
    return _rect_state(bu0, bu1, bv0, bv1, pad, c, sizes, sats, pad, pad_full)


@njit(cache=True)
def _classify_block(
    p_lo,
    p_hi,
    pijk,
    pviews,
    base,
    E,
    intr,
    dist,
    dinfo,
    sizes,
    sats,
    pad,
    pad_full,
    near,
    affine_max,
    certify,
    scratch,
    state,
    views_out,
    ntests,
):
    """Classify the children of parents p_lo..p_hi - 1 (see :func:`_classify_children`), view by
    view (one view's table is read at a time); scratch (12, 27) float64 holds the projected
    lattice (x, y normalised; u, v pixels) and :func:`_pinhole_lattice`'s work space."""
    xs = scratch[0]
    ys = scratch[1]
    us = scratch[2]
    vs = scratch[3]
    for q in range(8 * p_lo, 8 * p_hi):
        state[q] = FULL
        views_out[q] = 0
        ntests[q] = 0
    for c in range(base.shape[0]):
        bit = np.int64(1) << c
        e00, e01, e02, e10, e11, e12, e20, e21, e22 = _edges(E, c)
        fx = intr[c, 0]
        fy = intr[c, 1]
        cx = intr[c, 2]
        cy = intr[c, 3]
        has_dist = dinfo[c, 0] != 0.0
        for p in range(p_lo, p_hi):
            if (pviews[p] & bit) == 0:
                continue
            q0 = 8 * p
            need = np.int64(0)  # lattice points of the children still alive
            alive = 0
            for k in range(8):
                if state[q0 + k] != EMPTY:
                    need |= CHILD_POINTS[k]
                    alive += 1
            if need == 0:
                continue
            fi = 2.0 * pijk[p, 0]
            fj = 2.0 * pijk[p, 1]
            fk = 2.0 * pijk[p, 2]
            x0 = base[c, 0] + fi * e00 + fj * e10 + fk * e20
            y0 = base[c, 1] + fi * e01 + fj * e11 + fk * e21
            z0 = base[c, 2] + fi * e02 + fj * e12 + fk * e22
            if not has_dist and affine_max > 0.0:  # the affine boxes with their bound
                bound, ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2 = _parent_affine(
                    E, base, intr, c, fi, fj, fk, near
                )
                if 0.0 <= bound <= affine_max:
                    for k in range(8):
                        q = q0 + k
                        if state[q] == EMPTY:
                            continue
                        ntests[q] += 1
                        umin, umax, vmin, vmax = _affine_child(
                            k, ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2
                        )
                        r = _rect_state(umin, umax, vmin, vmax, pad, c, sizes, sats, pad, pad_full)
                        if certify:
                            r = _certified_state(
                                r,
                                k,
                                umin,
                                umax,
                                vmin,
                                vmax,
                                2.0 * (bound + AFFINE_SLACK_PX),
                                E,
                                base,
                                intr,
                                c,
                                fi,
                                fj,
                                fk,
                                sizes,
                                sats,
                                pad,
                                pad_full,
                            )
                        if r == EMPTY:
                            state[q] = EMPTY
                            views_out[q] = 0
                        elif r == PARTIAL:
                            state[q] = PARTIAL
                            views_out[q] |= bit
                    continue
            if not has_dist and alive >= FAST_MIN_ALIVE:  # else only the points needed
                zmin = _pinhole_lattice(
                    x0, y0, z0, e00, e01, e02, e10, e11, e12, e20, e21, e22, fx, fy, cx, cy, scratch
                )
                if zmin > near:  # every lattice point in front: the fast path
                    for k in range(8):
                        q = q0 + k
                        if state[q] == EMPTY:
                            continue
                        ntests[q] += 1
                        r = _rect_state(
                            scratch[10, k],
                            scratch[11, k],
                            scratch[4, k],
                            scratch[5, k],
                            pad,
                            c,
                            sizes,
                            sats,
                            pad,
                            pad_full,
                        )
                        if r == EMPTY:
                            state[q] = EMPTY
                            views_out[q] = 0
                        elif r == PARTIAL:
                            state[q] = PARTIAL
                            views_out[q] |= bit
                    continue
            behind = np.int64(0)
            for lz in range(3):
                for ly in range(3):
                    for lx in range(3):
                        n = lx + 3 * ly + 9 * lz
                        if ((need >> n) & 1) == 0:
                            continue
                        z = z0 + lx * e02 + ly * e12 + lz * e22
                        if z > near:
                            iz = 1.0 / z
                            xn = (x0 + lx * e00 + ly * e10 + lz * e20) * iz
                            yn = (y0 + lx * e01 + ly * e11 + lz * e21) * iz
                            if has_dist:
                                xs[n] = xn
                                ys[n] = yn
                                u, v = _distort_px(xn, yn, c, intr, dist)
                                us[n] = u
                                vs[n] = v
                            else:
                                us[n] = fx * xn + cx  # monotone in xn: the box of these is
                                vs[n] = fy * yn + cy  # the pixel image of the normalised box
                        else:
                            behind |= np.int64(1) << n
            for k in range(8):
                q = q0 + k
                if state[q] == EMPTY:
                    continue
                ntests[q] += 1
                pts = CHILD_POINTS[k]
                if (behind & pts) == pts:
                    r = EMPTY
                elif (behind & pts) != 0:
                    r = PARTIAL
                else:
                    n0 = CHILD_BASE[k]
                    umin = np.inf
                    umax = -np.inf
                    vmin = np.inf
                    vmax = -np.inf
                    for j in range(8):
                        n = n0 + CORNER_STEP[j]
                        umin = min(umin, us[n])
                        umax = max(umax, us[n])
                        vmin = min(vmin, vs[n])
                        vmax = max(vmax, vs[n])
                    padt = pad
                    if has_dist:
                        xmin = np.inf
                        xmax = -np.inf
                        ymin = np.inf
                        ymax = -np.inf
                        r2max = 0.0
                        for j in range(8):
                            n = n0 + CORNER_STEP[j]
                            xn = xs[n]
                            yn = ys[n]
                            xmin = min(xmin, xn)
                            xmax = max(xmax, xn)
                            ymin = min(ymin, yn)
                            ymax = max(ymax, yn)
                            r2max = max(r2max, xn * xn + yn * yn)
                        padt = _distortion_pad(xmin, xmax, ymin, ymax, r2max, c, intr, dist, dinfo, pad)
                    if padt == -1.0:
                        r = EMPTY  # misses the undistorted image region
                    elif padt == -2.0:
                        r = PARTIAL  # distortion not one-to-one out there: no bound
                    else:
                        r = _rect_state(umin, umax, vmin, vmax, padt, c, sizes, sats, pad, pad_full)
                if r == EMPTY:
                    state[q] = EMPTY
                    views_out[q] = 0
                elif r == PARTIAL:
                    state[q] = PARTIAL
                    views_out[q] |= bit


@njit(cache=True)
def _classify_leaves(
    p_lo,
    p_hi,
    pijk,
    pviews,
    base,
    E,
    intr,
    dist,
    dinfo,
    sizes,
    sats,
    pad,
    pad_full,
    near,
    affine_max,
    certify,
    scratch,
    state,
    views_out,
    ntests,
):
    """:func:`_classify_block` at the finest level when no camera has distortion, parent by
    parent: its children's states stay in two bit masks over the views it is partial in (no
    views are kept: the finest level has no children), written once. A parent with a view whose
    affine bound exceeds ``affine_max`` (or with a lattice point near the plane) is left to
    :func:`_classify_block`. The same boxes, tests and order of views as
    :func:`_classify_block`, so the same states and counts bit for bit; ``ntests`` of a parent's
    children are all counted on its first child (only their sum is kept)."""
    for p in range(p_lo, p_hi):
        alive = 255
        part = 0
        nt = 0
        fi = 2.0 * pijk[p, 0]
        fj = 2.0 * pijk[p, 1]
        fk = 2.0 * pijk[p, 2]
        pv = pviews[p]
        for c in range(base.shape[0]):
            if ((pv >> c) & 1) == 0:
                continue
            bound = -1.0
            second = False  # boxes from _second_order_lattice, grown by ``grow``
            grow = 0.0
            if certify and affine_max > 0.0:
                grow = _second_order_lattice(E, base, intr, c, fi, fj, fk, near, scratch)
                second = 0.0 <= grow <= SECOND_ORDER_MAX_PX
            elif affine_max > 0.0:
                bound, ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2 = _parent_affine(
                    E, base, intr, c, fi, fj, fk, near
                )
            affine = 0.0 <= bound <= affine_max
            if not affine and not second:  # the exact boxes of the 27 projected lattice points
                e00, e01, e02, e10, e11, e12, e20, e21, e22 = _edges(E, c)
                zmin = _pinhole_lattice(
                    base[c, 0] + fi * e00 + fj * e10 + fk * e20,
                    base[c, 1] + fi * e01 + fj * e11 + fk * e21,
                    base[c, 2] + fi * e02 + fj * e12 + fk * e22,
                    e00,
                    e01,
                    e02,
                    e10,
                    e11,
                    e12,
                    e20,
                    e21,
                    e22,
                    intr[c, 0],
                    intr[c, 1],
                    intr[c, 2],
                    intr[c, 3],
                    scratch,
                )
                if not zmin > near:  # a lattice point near the plane: _classify_block's rules
                    alive = -1
                    break
            h = sizes[c, 0]
            w = sizes[c, 1]
            unit = sizes[c, 6]
            shrink = 2.0 * (bound + AFFINE_SLACK_PX)  # grown affine box -> shrunk one
            if second:
                shrink = 2.0 * grow
            cert = certify and (affine or second)
            for k in range(8):
                if ((alive >> k) & 1) == 0:
                    continue
                nt += 1
                if affine:
                    umin, umax, vmin, vmax = _affine_child(
                        k, ulo, uhi, vlo, vhi, du0, du1, du2, dv0, dv1, dv2
                    )
                elif second:
                    umin = scratch[10, k] - grow
                    umax = scratch[11, k] + grow
                    vmin = scratch[4, k] - grow
                    vmax = scratch[5, k] + grow
                else:
                    umin = scratch[10, k]
                    umax = scratch[11, k]
                    vmin = scratch[4, k]
                    vmax = scratch[5, k]
                lo_x = umin - pad
                hi_x = umax + pad
                lo_y = vmin - pad
                hi_y = vmax + pad
                if lo_x > -1.0 and lo_y > -1.0 and hi_x < w and hi_y < h:
                    # _rect_state's first count with pad_full == pad, its outcome as bits (no
                    # data-dependent branch): EMPTY at no foreground, FULL at all of it
                    c0 = int(math.ceil(lo_x))
                    c1 = int(math.floor(hi_x))
                    r0 = int(math.ceil(lo_y))
                    r1 = int(math.floor(hi_y))
                    count = _count(c, r0, r1, c0, c1, sizes, sats)
                    none = count == 0
                    partial = not none and count != (c1 - c0 + 1) * (r1 - r0 + 1) * unit
                    if (
                        cert
                        and partial
                        and (
                            int(math.ceil(lo_x + shrink)) != c0
                            or int(math.floor(hi_x - shrink)) != c1
                            or int(math.ceil(lo_y + shrink)) != r0
                            or int(math.floor(hi_y - shrink)) != r1
                        )
                    ):
                        # the shrunk box's rectangle is another one: B's state may not be partial
                        r = _certified_state(
                            PARTIAL,
                            k,
                            umin,
                            umax,
                            vmin,
                            vmax,
                            shrink,
                            E,
                            base,
                            intr,
                            c,
                            fi,
                            fj,
                            fk,
                            sizes,
                            sats,
                            pad,
                            pad_full,
                        )
                        none = r == EMPTY
                        partial = r == PARTIAL
                    alive &= ~(int(none) << k)
                    part |= int(partial) << k
                    continue
                r = _rect_state(umin, umax, vmin, vmax, pad, c, sizes, sats, pad, pad_full)
                if cert:
                    r = _certified_state(
                        r,
                        k,
                        umin,
                        umax,
                        vmin,
                        vmax,
                        shrink,
                        E,
                        base,
                        intr,
                        c,
                        fi,
                        fj,
                        fk,
                        sizes,
                        sats,
                        pad,
                        pad_full,
                    )
                if r == EMPTY:
                    alive &= ~(1 << k)
                elif r == PARTIAL:
                    part |= 1 << k
            if alive == 0:
                break
        if alive < 0:
            _classify_block(
                p,
                p + 1,
                pijk,
                pviews,
                base,
                E,
                intr,
                dist,
                dinfo,
                sizes,
                sats,
                pad,
                pad_full,
                near,
                affine_max,
                certify,
                scratch,
                state,
                views_out,
                ntests,
            )
            continue
        for k in range(8):
            q = 8 * p + k
            views_out[q] = 0
            ntests[q] = 0
            if ((alive >> k) & 1) == 0:
                state[q] = EMPTY
            elif ((part >> k) & 1) != 0:
                state[q] = PARTIAL
            else:
                state[q] = FULL
        ntests[8 * p] = nt


@njit(cache=True, inline="always")
def _all_pinhole(dinfo):
    """True when no camera has distortion (then :func:`_classify_leaves` classifies the finest level)."""
    for c in range(dinfo.shape[0]):
        if dinfo[c, 0] != 0.0:
            return False
    return True


@njit(parallel=True, cache=True)
def _classify_children(
    pijk,
    pviews,
    base,
    E,
    intr,
    dist,
    dinfo,
    sizes,
    sats,
    pad,
    pad_full,
    near,
    affine_max,
    certify,
    leaves,
    chunk,
    state,
    views_out,
    ntests,
):
    """Classify the 8 children of every partial parent.

    pijk : (p, 3) int32 parents at level l - 1; pviews : (p,) int64 their views still partial
    (all 8 children inherit them); E : edge vectors at the children's level l. Children of
    parent p are ``8 p + k``, k = a + 2 b + 4 c at ``2 pijk + (a, b, c)``; outputs state (8 p,)
    int8, views_out (8 p,) int64 (views still partial), ntests (8 p,) int32 (views tested).

    Per parent and view, the points of the children's 3 x 3 x 3 corner lattice that a child still
    alive needs are projected once. Parents are cut into fixed chunks of ``chunk`` (scratch per
    chunk); each parent's result depends on it alone, so not on the thread count.
    """
    npar = pijk.shape[0]
    nchunk = (npar + chunk - 1) // chunk
    for ch in prange(nchunk):
        scratch = np.empty((12, 27))
        if leaves:
            _classify_leaves(
                ch * chunk,
                min(npar, (ch + 1) * chunk),
                pijk,
                pviews,
                base,
                E,
                intr,
                dist,
                dinfo,
                sizes,
                sats,
                pad,
                pad_full,
                near,
                affine_max,
                certify,
                scratch,
                state,
                views_out,
                ntests,
            )
            continue
        _classify_block(
            ch * chunk,
            min(npar, (ch + 1) * chunk),
            pijk,
            pviews,
            base,
            E,
            intr,
            dist,
            dinfo,
            sizes,
            sats,
            pad,
            pad_full,
            near,
            affine_max,
            certify,
            scratch,
            state,
            views_out,
            ntests,
        )


@njit(cache=True, nogil=True)  # a tracker carves the next frame on a thread beside the fit
def carve_octree(
    base,
    E_all,
    intr,
    dist,
    dinfo,
    sizes,
    sats,
    pad,
    pad_full,
    near,
    affine_max,
    certify,
    level,
    chunk,
    parallel_min,
    keep_partial,
):
    """Every level of the octree in one call (no interpreter between levels), then the output.

    E_all : (level + 1, c, 3, 3) edge vectors of every level; other per-camera arrays as the
    module doc. Levels with at least ``parallel_min`` partial parents run
    :func:`_classify_children` (work items of ``chunk`` parents; the caller sets numba's
    parallel chunk size, :func:`engine.voxels.carve.carve` 1 item), smaller ones on this thread.
    ``affine_max`` (px): pinhole views give a parent's children affine boxes when the bound of
    :func:`_affine_frame` is at most this (0: every corner projected); the finest level then
    runs :func:`_classify_leaves` when no camera has distortion and ``pad_full == pad``.

    Returns
    -------
    node_ijk (M, 3) int32, node_state (M,) int8, node_child (M,) int32, level_start
    (level + 2,) int64 : the nodes of every level, level by level (:class:`engine.voxels.hull.Hull`);
    voxels (N, 3) int32 : :func:`engine.voxels.octree_kernels.assemble_voxels`;
    counts (level + 1, 5) int64 : per level nodes tested, node-view tests, full, partial, empty.
    """
    counts = np.zeros((level + 1, 5), np.int64)
    scratch = np.empty((12, 27))  # of the levels run on this thread
    pinhole = _all_pinhole(dinfo)
    ijk = np.zeros((1, 3), np.int32)
    state = np.empty(1, np.int8)
    views = np.empty(1, np.int64)
    ntests = np.empty(1, np.int32)
    _classify_root(base, E_all[0], intr, dist, dinfo, sizes, sats, pad, pad_full, near, state, views, ntests)
    ijks = [ijk]
    states = [state]
    childs = []
    ne, nf, npart, nv = count_states(state, ntests)
    counts[0, 0] = 1
    counts[0, 1] = nv
    counts[0, 2] = nf
    counts[0, 3] = npart
    counts[0, 4] = ne
    start = 1
    for lev in range(1, level + 1):
        child = np.empty(ijk.shape[0], np.int32)
        parents, pviews, ijk = next_level(ijk, state, views, start, child)
        childs.append(child)
        n = ijk.shape[0]
        start += n
        state = np.empty(n, np.int8)
        views = np.empty(n, np.int64)
        ntests = np.empty(n, np.int32)
        E = E_all[lev]
        leaves = lev == level and pinhole and pad_full == pad
        if parents.shape[0] >= parallel_min:
            _classify_children(
                parents,
                pviews,
                base,
                E,
                intr,
                dist,
                dinfo,
                sizes,
                sats,
                pad,
                pad_full,
                near,
                affine_max,
                certify,
                leaves,
                chunk,
                state,
                views,
                ntests,
            )
        elif n and leaves:  # a small level on this thread: no parallel launch
            _classify_leaves(
                0,
                parents.shape[0],
                parents,
                pviews,
                base,
                E,
                intr,
                dist,
                dinfo,
                sizes,
                sats,
                pad,
                pad_full,
                near,
                affine_max,
                certify,
                scratch,
                state,
                views,
                ntests,
            )
        elif n:
            _classify_block(
                0,
                parents.shape[0],
                parents,
                pviews,
                base,
                E,
                intr,
                dist,
                dinfo,
                sizes,
                sats,
                pad,
                pad_full,
                near,
                affine_max,
                certify,
                scratch,
                state,
                views,
                ntests,
            )
        ijks.append(ijk)
        states.append(state)
        ne, nf, npart, nv = count_states(state, ntests)
        counts[lev, 0] = n
        counts[lev, 1] = nv
        counts[lev, 2] = nf
        counts[lev, 3] = npart
        counts[lev, 4] = ne
    last = np.empty(ijk.shape[0], np.int32)
    last[:] = -1  # the finest level has no children
    childs.append(last)
    level_start = np.zeros(level + 2, np.int64)
    for lev in range(level + 1):
        level_start[lev + 1] = level_start[lev] + counts[lev, 0]
    m = level_start[level + 1]
    node_ijk = np.empty((m, 3), np.int32)
    node_state = np.empty(m, np.int8)
    node_child = np.empty(m, np.int32)
    for lev in range(level + 1):
        o = level_start[lev]
        a = ijks[lev]
        s = states[lev]
        ch = childs[lev]
        for q in range(a.shape[0]):
            node_ijk[o + q, 0] = a[q, 0]
            node_ijk[o + q, 1] = a[q, 1]
            node_ijk[o + q, 2] = a[q, 2]
            node_state[o + q] = s[q]
            node_child[o + q] = ch[q]
    voxels = assemble_voxels(node_ijk, node_state, level_start, keep_partial)
    return node_ijk, node_state, node_child, level_start, voxels, counts
