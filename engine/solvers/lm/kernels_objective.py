"""Numba kernels of the LM objective (engine/solvers/lm): residual rows, normal equations, score.

Owns the analytic Jacobian through the kinematic chain and through the camera projection, the
rows of both modes (silhouettes: :func:`silhouette_rows`; hull only: :func:`hull_rows`), their
reduction to normal equations with the robust kernel (:func:`normal_equations`), and the same
objective without any Jacobian (:func:`silhouette_cost`, batched over rotations by
:func:`score_rotations`: the search's cheap score). Units: world mm, image pixels of one pyramid
level (pixel centres at integers, OpenCV convention), parameters in degrees (rotations), mm
(translations) or a unitless hand scale.

The projection. World points go to pixels through the engine's one projection,
:mod:`engine.cameras.projection` (:func:`~engine.cameras.projection.world_to_pixel` for the cost,
written out term by term in :func:`_project_model` with the camera's numbers in locals, which is
3.5x faster and bit-identical (a test checks it);
:func:`~engine.cameras.projection.world_to_camera` and
:func:`~engine.cameras.projection.distort_jac` for the rows' Jacobian), with its near-plane rule:
a vertex at a camera depth ``<= near`` is not projectable there. ``near`` is an argument of every
kernel that projects (callers pass ``NEAR_MM``), since numba freezes a global into the cache.

Why one file. numba's cache (``cache=True``) is invalidated only by changes to the file of the
cached function itself, not to the jitted helpers it calls from other files (so after an edit of
:mod:`engine.cameras.projection` this file's cache is stale until its ``__pycache__`` entries are
deleted). The row kernels and the cost kernels share the projection, field sampling and
outline-matching helpers, the two row kernels share the vertex Jacobian and the reduction and the
cost share the robust kernel: every kernel here calls helpers that another one calls too, so they
live together.

The parameter columns. Column ``k < d`` is DOF ``k`` of the rig, except that the root's three
rotation columns are world-frame rotation increments (degrees about the world x, y, z axes through
the wrist), which avoids the gimbal lock of the root's Euler angles; an optional last column is the
hand scale. Every column has a kind (``ROT`` per degree, ``LOC`` per mm, ``SCALE``), a world axis
and a pivot, so for a point ``v`` on a link the column's derivative is

* ``ROT``: ``(pi / 180) * axis x (v - pivot)``;
* ``LOC``: ``axis``;
* ``SCALE``: ``(v - pivot) * axis[0]`` (pivot = the wrist, ``axis[0] = 1 / scale``).

A vertex depends only on the columns of its link's chain (``chain[link, :nchain[link]]``: the
global columns, the DOFs of its ancestors-or-self, the scale): at most 12 of them, so every
residual row is stored sparse as (value, columns, derivatives) and the normal equations are
accumulated from those rows.

Rows are written per camera slot (``out[c]``) and reduced per slot; the caller sums the slots in
order, so the result does not depend on the number of threads.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ...cameras.projection import distort, distort_jac, world_to_camera

ROT, LOC, SCALE = 0, 1, 2
#: Row kinds: PUSH rows are plain least squares, PULL rows use the Cauchy kernel.
PUSH, PULL = 0, 1
DEG = math.pi / 180.0


@njit(cache=True, inline="always")
def _vertex_jac(vx, vy, vz, link, chain, nchain, col_kind, col_axis, col_piv, J3):
    """d(vertex)/d(column) for the columns of the vertex's chain -> J3 (3, m)."""
    for j in range(nchain[link]):
        c = chain[link, j]
        kd = col_kind[c]
        if kd == 0:
            dx = vx - col_piv[c, 0]
            dy = vy - col_piv[c, 1]
            dz = vz - col_piv[c, 2]
            a0 = col_axis[c, 0]
            a1 = col_axis[c, 1]
            a2 = col_axis[c, 2]
            J3[0, j] = DEG * (a1 * dz - a2 * dy)
            J3[1, j] = DEG * (a2 * dx - a0 * dz)
            J3[2, j] = DEG * (a0 * dy - a1 * dx)
        elif kd == 1:
            J3[0, j] = col_axis[c, 0]
            J3[1, j] = col_axis[c, 1]
            J3[2, j] = col_axis[c, 2]
        else:
            J3[0, j] = (vx - col_piv[c, 0]) * col_axis[c, 0]
            J3[1, j] = (vy - col_piv[c, 1]) * col_axis[c, 0]
            J3[2, j] = (vz - col_piv[c, 2]) * col_axis[c, 0]


@njit(cache=True, inline="always")
def _project_jac(R, t, intr, dist, near, inv_f, vx, vy, vz, uv, P):
    """Project a world point to level pixels ``uv`` (2,) and d(uv)/d(world) -> P (2, 3).

    The projection of :func:`~engine.cameras.projection.world_to_pixel` (``near``: pass
    ``NEAR_MM``); returns False when the point is not projectable (camera depth ``<= near``)."""
    x, y, z = world_to_camera(R, t, vx, vy, vz)
    if z <= near:
        return False
    xn = x / z
    yn = y / z
    xd, yd, dxx, dxy, dyx, dyy = distort_jac(xn, yn, dist[0], dist[1], dist[2], dist[3], dist[4])
    fx = intr[0] * inv_f
    fy = intr[1] * inv_f
    # full-resolution pixel u -> level pixel (u + 0.5) / f - 0.5
    uv[0] = (intr[0] * xd + intr[2] + 0.5) * inv_f - 0.5
    uv[1] = (intr[1] * yd + intr[3] + 0.5) * inv_f - 0.5
    iz = 1.0 / z
    # d(xn, yn)/d(x, y, z) = [[1/z, 0, -x/z^2], [0, 1/z, -y/z^2]]
    for a in range(3):
        P[0, a] = 0.0
        P[1, a] = 0.0
    # chain through x_cam = R v + t: d(x_cam[b])/d(v[a]) = R[b, a]
    for b in range(3):
        dxn = (iz if b == 0 else 0.0) - (xn * iz if b == 2 else 0.0)
        dyn = (iz if b == 1 else 0.0) - (yn * iz if b == 2 else 0.0)
        du = fx * (dxx * dxn + dxy * dyn)
        dv = fy * (dyx * dxn + dyy * dyn)
        for a in range(3):
            P[0, a] += du * R[b, a]
            P[1, a] += dv * R[b, a]
    return True


@njit(cache=True, inline="always")
def _sample_field(field, off, h, w, x, y, grad):
    """Bilinear sample of a (h, w) float32 field stored flat at ``off``; outside the field the
    point is clamped and its distance to the clamp added (the field is a distance in px)."""
    cx = min(max(x, 0.0), w - 1.0)
    cy = min(max(y, 0.0), h - 1.0)
    ex = x - cx
    ey = y - cy
    extra = math.sqrt(ex * ex + ey * ey)
    x0 = min(int(cx), w - 2) if w > 1 else 0
    y0 = min(int(cy), h - 2) if h > 1 else 0
    ax = cx - x0
    ay = cy - y0
    x1 = min(x0 + 1, w - 1)
    y1 = min(y0 + 1, h - 1)
    f00 = field[off + y0 * w + x0]
    f01 = field[off + y0 * w + x1]
    f10 = field[off + y1 * w + x0]
    f11 = field[off + y1 * w + x1]
    val = (1 - ax) * (1 - ay) * f00 + ax * (1 - ay) * f01 + (1 - ax) * ay * f10 + ax * ay * f11
    if extra > 0.0:
        grad[0] = ex / extra
        grad[1] = ey / extra
    else:
        grad[0] = (1 - ay) * (f01 - f00) + ay * (f11 - f10)
        grad[1] = (1 - ax) * (f10 - f00) + ax * (f11 - f01)
    return val + extra


#: Bucket size of the outline-vertex grid, level px. A constant of these kernels, not a tunable:
#: the nearest outline vertex is exact whatever the bucket size (it sets only the search's cost).
CELL = 6.0


@njit(cache=True, inline="always")
def _scan_cell(px, py, su, sv, sm, sidx, start, cell, best, bv, bm):
    """Best (d2, vertex, slot) after the outline vertices bucketed in one cell (stored
    contiguously, :func:`_project_model`'s grid)."""
    for p in range(start[cell], start[cell + 1]):
        dx = su[p] - px
        dy = sv[p] - py
        d2 = dx * dx + dy * dy
        if d2 < best or (d2 == best and sm[p] < bm):
            best = d2
            bv = sidx[p]
            bm = sm[p]
    return best, bv, bm


@njit(cache=True, inline="always")
def _cell_gap2(px, py, ix, iy, gx0, gy0, gw, gh):
    """A lower bound of the squared distance from (px, py) to any vertex bucketed in cell (ix, iy):
    to the cell's square, a border cell reaching to infinity outwards (it holds the vertices
    clamped into it), less a margin for the rounding of the bucketing's division."""
    lo = gx0 + ix * CELL
    dx = 0.0
    if ix > 0 and px < lo:
        dx = lo - px
    elif ix < gw - 1 and px > lo + CELL:
        dx = px - (lo + CELL)
    lo = gy0 + iy * CELL
    dy = 0.0
    if iy > 0 and py < lo:
        dy = lo - py
    elif iy < gh - 1 and py > lo + CELL:
        dy = py - (lo + CELL)
    return (dx * dx + dy * dy) * (1.0 - 1e-9) - 1e-7


@njit(cache=True)
def _nearest_in_grid(px, py, su, sv, sm, sidx, start, gx0, gy0, gw, gh):
    """Nearest bucketed outline vertex to (px, py): square rings of cells outwards (only the
    ring's border cells, so a far query costs O(rings^2), not O(rings^3)) until the ring is
    farther than the best found, skipping a cell that cannot hold a vertex as near as the best
    (exact nearest; ties go to the lower slot, whatever the order of the scan); -1 when there is
    none."""
    cx = min(max(int((px - gx0) / CELL), 0), gw - 1)
    cy = min(max(int((py - gy0) / CELL), 0), gh - 1)
    best = np.inf
    bv = -1
    bm = -1
    rmax = max(cx, gw - 1 - cx, cy, gh - 1 - cy)
    for ring in range(rmax + 1):
        if bv >= 0:
            reach = (ring - 1) * CELL
            if reach > 0 and reach * reach > best:
                break
        if ring == 0:
            best, bv, bm = _scan_cell(px, py, su, sv, sm, sidx, start, cy * gw + cx, best, bv, bm)
            continue
        x0 = max(cx - ring, 0)
        x1 = min(cx + ring, gw - 1)
        for iy in (cy - ring, cy + ring):  # top and bottom rows of the ring
            if 0 <= iy < gh:
                for ix in range(x0, x1 + 1):
                    if bv >= 0 and _cell_gap2(px, py, ix, iy, gx0, gy0, gw, gh) > best:
                        continue
                    best, bv, bm = _scan_cell(px, py, su, sv, sm, sidx, start, iy * gw + ix, best, bv, bm)
        y0 = max(cy - ring + 1, 0)
        y1 = min(cy + ring - 1, gh - 1)
        for ix in (cx - ring, cx + ring):  # left and right columns, corners excluded
            if 0 <= ix < gw:
                for iy in range(y0, y1 + 1):
                    if bv >= 0 and _cell_gap2(px, py, ix, iy, gx0, gy0, gw, gh) > best:
                        continue
                    best, bv, bm = _scan_cell(px, py, su, sv, sm, sidx, start, iy * gw + ix, best, bv, bm)
    return bv


@njit(cache=True)
def _project_model(
    verts,
    normals,
    vstride,
    Rc,
    tc,
    intr,
    dist,
    near,
    centre,
    inv_f,
    f_size,
    f_org,
    outline_cos,
    c,
    puv,
    ok,
    oidx,
):
    """Camera ``c``'s view of the model: project the push vertices (every ``vstride``-th) and the
    outline vertices into ``puv`` (``ok`` marks the projected ones), list the outline vertices in
    ``oidx`` and bucket them on a grid of CELL px over the field's crop (+ a border).
    Returns (number of outline vertices, the grid (cell starts and the cell-sorted outline vertices'
    pixels, slots and vertices), grid x0, y0, width, height)."""
    nv = verts.shape[0]
    oc2 = outline_cos * outline_cos
    # the camera's numbers in locals: the loop writes puv / ok / oidx, which numba cannot prove
    # apart from the camera arrays, so it would load these again for every vertex (3.5x slower)
    e0, e1, e2 = centre[c, 0], centre[c, 1], centre[c, 2]
    r00, r01, r02 = Rc[c, 0, 0], Rc[c, 0, 1], Rc[c, 0, 2]
    r10, r11, r12 = Rc[c, 1, 0], Rc[c, 1, 1], Rc[c, 1, 2]
    r20, r21, r22 = Rc[c, 2, 0], Rc[c, 2, 1], Rc[c, 2, 2]
    t0, t1, t2 = tc[c, 0], tc[c, 1], tc[c, 2]
    fx, fy, cx, cy = intr[c, 0], intr[c, 1], intr[c, 2], intr[c, 3]
    k1, k2, p1, p2, k3 = dist[c, 0], dist[c, 1], dist[c, 2], dist[c, 3], dist[c, 4]
    pinhole = k1 == 0.0 and k2 == 0.0 and p1 == 0.0 and p2 == 0.0 and k3 == 0.0
    no = 0
    k = vstride - 1  # v % vstride, counted (an integer division a vertex cost as much as the test)
    for v in range(nv):
        k = 0 if k == vstride - 1 else k + 1
        ok[v] = False
        X0 = verts[v, 0]
        X1 = verts[v, 1]
        X2 = verts[v, 2]
        ex = X0 - e0
        ey = X1 - e1
        ez = X2 - e2
        d = normals[v, 0] * ex + normals[v, 1] * ey + normals[v, 2] * ez
        outline = d * d < oc2 * (ex * ex + ey * ey + ez * ez)
        if not outline and (k != 0 or d > 0.0):  # push: front-facing vertices only
            continue
        # world_to_pixel term by term (bit-identical; no distortion is the identity exactly)
        z = r20 * X0 + r21 * X1 + r22 * X2 + t2
        if z <= near:
            continue
        xn = (r00 * X0 + r01 * X1 + r02 * X2 + t0) / z
        yn = (r10 * X0 + r11 * X1 + r12 * X2 + t1) / z
        if pinhole:
            xd, yd = xn, yn
        else:
            xd, yd = distort(xn, yn, k1, k2, p1, p2, k3)
        ok[v] = True
        puv[v, 0] = ((fx * xd + cx) + 0.5) * inv_f - 0.5
        puv[v, 1] = ((fy * yd + cy) + 0.5) * inv_f - 0.5
        if outline:
            oidx[no] = v
            no += 1
    gx0 = f_org[c, 0] - 4.0 * CELL
    gy0 = f_org[c, 1] - 4.0 * CELL
    gw = int((f_size[c, 1] + 8.0 * CELL) / CELL) + 1
    gh = int((f_size[c, 0] + 8.0 * CELL) / CELL) + 1
    # the outline vertices sorted by cell (a counting sort): cell k's are start[k]..start[k+1]-1,
    # their pixels, slots (oidx order) and vertices side by side in su, sv, sm, sidx
    start = np.zeros(gw * gh + 1, np.int64)
    cell = np.empty(max(no, 1), np.int64)
    for m in range(no):
        v = oidx[m]
        ix = min(max(int((puv[v, 0] - gx0) / CELL), 0), gw - 1)
        iy = min(max(int((puv[v, 1] - gy0) / CELL), 0), gh - 1)
        cell[m] = iy * gw + ix
        start[cell[m] + 1] += 1
    for k in range(gw * gh):
        start[k + 1] += start[k]
    fill = start[:-1].copy()
    su = np.empty(max(no, 1))
    sv = np.empty(max(no, 1))
    sm = np.empty(max(no, 1), np.int64)
    sidx = np.empty(max(no, 1), np.int64)
    for m in range(no):
        p = fill[cell[m]]
        fill[cell[m]] = p + 1
        v = oidx[m]
        su[p] = puv[v, 0]
        sv[p] = puv[v, 1]
        sm[p] = m
        sidx[p] = v
    return no, (start, su, sv, sm, sidx), gx0, gy0, gw, gh


@njit(cache=True, inline="always")
def _rho(r, c2):
    """(cost, IRLS weight) of a residual: Cauchy ``c^2 / 2 log(1 + r^2 / c^2)`` with ``c2 = c^2``,
    or plain ``r^2 / 2`` when ``c2 <= 0``."""
    if c2 <= 0.0:
        return 0.5 * r * r, 1.0
    u = r * r / c2
    return 0.5 * c2 * math.log1p(u), 1.0 / (1.0 + u)


@njit(cache=True, inline="always")
def _put_jac(cols, jrow, L, g0, g1, g2, J3, chain, nchain):
    """One row's columns and derivatives: ``(g0, g1, g2) . d(vertex)/d(column)`` for the columns of
    link ``L``'s chain (``J3`` from :func:`_vertex_jac`), padded with -1 / 0 to the row's width."""
    for j in range(cols.shape[0]):
        if j < nchain[L]:
            cols[j] = chain[L, j]
            jrow[j] = g0 * J3[0, j] + g1 * J3[1, j] + g2 * J3[2, j]
        else:
            cols[j] = -1
            jrow[j] = 0.0


# ---------------------------------------------------------------------------------------------
# rows and their reduction


@njit(cache=True, inline="always")
def _zero_near(field, off, h, w, x, y):
    """Is the field below 1/4 px at the four pixels :func:`_sample_field` blends at (x, y) inside
    the crop? Then the sample is too (a convex blend): no push row, and the sample is skipped."""
    if x < 0.0 or y < 0.0 or x > w - 1.0 or y > h - 1.0 or w < 2 or h < 2:
        return False
    x0 = min(int(x), w - 2)
    y0 = min(int(y), h - 2)
    k = off + y0 * w + x0
    return field[k] < 0.25 and field[k + 1] < 0.25 and field[k + w] < 0.25 and field[k + w + 1] < 0.25


@njit(cache=True)
def _view_rows(
    verts,
    normals,
    vlink,
    vstride,
    chain,
    nchain,
    col_kind,
    col_axis,
    col_piv,
    Rc,
    tc,
    intr,
    dist,
    near,
    centre,
    inv_f,
    mm_per_px,
    img_size,
    fields,
    f_off,
    f_size,
    f_org,
    cpts,
    cnrm,
    c_off,
    outline_cos,
    c,
    store,
    jacobian,
    w_push,
    w_pull,
    c2,
    c2p,
    puv,
    ok,
    oidx,
    r_out,
    k_out,
    cols_out,
    J_out,
    id_out,
):
    """Camera ``c``'s residual rows (:func:`silhouette_rows`): with ``store`` written to
    ``*_out[c]`` (their columns if ``jacobian``), returns (row count, 0); else only their cost
    ``sum w rho(r)`` (:func:`normal_equations`' kernel and weights; ``c2``, ``c2p``: the pull's
    and the push's squared Cauchy scales), returns (0, cost). ``puv``, ``ok``, ``oidx``: scratch
    of :func:`_project_model`."""
    nv = verts.shape[0]
    mcol = cols_out.shape[2]
    J3 = np.zeros((3, mcol))
    P = np.zeros((2, 3))
    uv = np.zeros(2)
    grad = np.zeros(2)
    s = mm_per_px[c]
    h = f_size[c, 0]
    w = f_size[c, 1]
    ox = f_org[c, 0]
    oy = f_org[c, 1]
    off = f_off[c]
    Rcc = Rc[c]
    tcc = tc[c]
    icc = intr[c]
    dcc = dist[c]
    n = 0
    acc = 0.0
    no, grid, gx0, gy0, gw, gh = _project_model(
        verts, normals, vstride, Rc, tc, intr, dist, near, centre, inv_f, f_size, f_org, outline_cos, c, puv,
        ok, oidx,
    )  # fmt: skip
    start, su, sv, sm, sidx = grid
    # push: distance of each vertex outside the mask
    wi = img_size[c, 1] - 0.5
    hi = img_size[c, 0] - 0.5
    for v in range(0, nv, vstride):
        if not ok[v] or puv[v, 0] < -0.5 or puv[v, 1] < -0.5 or puv[v, 0] > wi or puv[v, 1] > hi:
            continue
        x = puv[v, 0] - ox
        y = puv[v, 1] - oy
        if _zero_near(fields, off, h, w, x, y):
            continue
        val = _sample_field(fields, off, h, w, x, y, grad)
        if val <= 0.5:
            continue
        if not store:
            acc += w_push * _rho(s * (val - 0.5), c2p)[0]
            continue
        r_out[c, n] = s * (val - 0.5)
        k_out[c, n] = 0
        id_out[c, n] = v
        if not jacobian:
            cols_out[c, n, 0] = -1
            n += 1
            continue
        L = vlink[v]
        _project_jac(Rcc, tcc, icc, dcc, near, inv_f, verts[v, 0], verts[v, 1], verts[v, 2], uv, P)
        _vertex_jac(verts[v, 0], verts[v, 1], verts[v, 2], L, chain, nchain, col_kind, col_axis, col_piv, J3)
        g0 = s * (grad[0] * P[0, 0] + grad[1] * P[1, 0])
        g1 = s * (grad[0] * P[0, 1] + grad[1] * P[1, 1])
        g2 = s * (grad[0] * P[0, 2] + grad[1] * P[1, 2])
        _put_jac(cols_out[c, n], J_out[c, n], L, g0, g1, g2, J3, chain, nchain)
        n += 1
    # pull: every observed contour point to the nearest model outline vertex, point-to-line
    for i in range(c_off[c], c_off[c + 1]):
        px = cpts[i, 0]
        py = cpts[i, 1]
        bv = _nearest_in_grid(px, py, su, sv, sm, sidx, start, gx0, gy0, gw, gh)
        if bv < 0:
            continue
        nx = cnrm[i, 0]
        ny = cnrm[i, 1]
        if not jacobian:  # the projection of _project_model: puv[bv] is bit-identical to uv
            r = s * (nx * (puv[bv, 0] - px) + ny * (puv[bv, 1] - py))
            if not store:
                acc += w_pull * _rho(r, c2)[0]
                continue
            r_out[c, n] = r
            k_out[c, n] = 1
            id_out[c, n] = nv * (1 + i - c_off[c]) + bv
            cols_out[c, n, 0] = -1
            n += 1
            continue
        L = vlink[bv]
        _project_jac(Rcc, tcc, icc, dcc, near, inv_f, verts[bv, 0], verts[bv, 1], verts[bv, 2], uv, P)
        _vertex_jac(
            verts[bv, 0], verts[bv, 1], verts[bv, 2], L, chain, nchain, col_kind, col_axis, col_piv, J3
        )
        r_out[c, n] = s * (nx * (uv[0] - px) + ny * (uv[1] - py))
        k_out[c, n] = 1
        id_out[c, n] = nv * (1 + i - c_off[c]) + bv
        g0 = s * (nx * P[0, 0] + ny * P[1, 0])
        g1 = s * (nx * P[0, 1] + ny * P[1, 1])
        g2 = s * (nx * P[0, 2] + ny * P[1, 2])
        _put_jac(cols_out[c, n], J_out[c, n], L, g0, g1, g2, J3, chain, nchain)
        n += 1
    return n, acc


@njit(cache=True, parallel=True, nogil=True)  # the tracker's read-ahead thread runs beside it
def silhouette_rows(
    verts,
    normals,
    vlink,
    vstride,
    chain,
    nchain,
    col_kind,
    col_axis,
    col_piv,
    Rc,
    tc,
    intr,
    dist,
    near,
    centre,
    inv_f,
    mm_per_px,
    img_size,
    fields,
    f_off,
    f_size,
    f_org,
    cpts,
    cnrm,
    c_off,
    outline_cos,
    jacobian,
    r_out,
    k_out,
    cols_out,
    J_out,
    id_out,
    n_out,
):
    """Residual rows of every camera (camera c writes only ``*_out[c]``).

    Parameters
    ----------
    verts, normals : (v, 3) float64
        Posed vertices (mm) and unit outward normals, world frame.
    vlink : (v,) int64 ; vstride : int
        Link of every vertex; push rows use every ``vstride``-th vertex.
    chain, nchain, col_kind, col_axis, col_piv
        Parameter columns (module doc).
    Rc (c, 3, 3), tc (c, 3), intr (c, 4) [fx, fy, cx, cy], dist (c, 5), centre (c, 3)
        Cameras (full-resolution intrinsics) and their centres, mm.
    near : float
        The near plane, mm (pass :data:`~engine.cameras.projection.NEAR_MM`): a vertex at a camera
        depth ``<= near`` is not projectable in that camera and gets no row there.
    inv_f : float
        1 / pyramid factor (1, 1/2, 1/4).
    mm_per_px : (c,) float64
        Residual scale per camera: mm per level pixel at the hand's depth.
    img_size : (c, 2) int64
        Level image [height, width]: a vertex projecting outside the image is not seen by that
        camera and gets no push row (the image border is not the hand's outline).
    fields : (sum h w,) float32 ; f_off (c,) int64 ; f_size (c, 2) int64 [h, w] ; f_org (c, 2) [x0, y0]
        Per camera the distance outside its mask (level px) on a crop at ``f_org``.
    cpts, cnrm : (k, 2) float64 ; c_off : (c + 1,) int64
        Observed contour points (level px, on the boundary) and their outward unit normals.
    outline_cos : float
        A vertex is on the model's outline in a view when |n . view| < outline_cos.
    jacobian : bool
        False: the rows' values alone (a row's columns are none: ``cols_out[c, i, 0] = -1``, so
        :func:`normal_equations` gives their cost and a zero JtJ and g), for an evaluation whose
        Jacobian nothing reads (the LM's last trial step of a stage); a third cheaper.

    Returns rows in r_out (c, m), k_out (c, m) int8 (PUSH/PULL), cols_out (c, m, 12) int64,
    J_out (c, m, 12), id_out (c, m) int64 (what the row measures: the vertex ``v`` of a push row,
    ``nv * (1 + i) + v`` for contour point ``i`` matched to vertex ``v``), n_out (c,) int64.
    """
    nc = Rc.shape[0]
    nv = verts.shape[0]
    for c in prange(nc):  # cameras in parallel: each has its own scratch and its own output slot
        puv = np.empty((nv, 2))
        ok = np.zeros(nv, np.bool_)
        oidx = np.empty(nv, np.int64)
        n_out[c] = _view_rows(
            verts, normals, vlink, vstride, chain, nchain, col_kind, col_axis, col_piv, Rc, tc, intr,
            dist, near, centre, inv_f, mm_per_px, img_size, fields, f_off, f_size, f_org, cpts, cnrm,
            c_off, outline_cos, c, True, jacobian, 1.0, 1.0, 0.0, 0.0, puv, ok, oidx, r_out, k_out,
            cols_out, J_out, id_out,
        )[0]  # fmt: skip


@njit(cache=True)
def hull_rows(
    verts,
    normals,
    vlink,
    vstride,
    dist,
    nearest,
    bpts,
    bsub,
    offset,
    chain,
    nchain,
    col_kind,
    col_axis,
    col_piv,
    r_out,
    k_out,
    cols_out,
    J_out,
    id_out,
    n_out,
):
    """Residual rows against a voxel hull (one slot, ``*_out[0]``).

    Push: for every ``vstride``-th vertex outside the hull, its distance to the hull ``dist[v]``
    (mm, from the hull's exact distance field) with gradient along ``v - nearest[v]``. Pull: every
    hull surface point ``bpts`` (k, 3) to the nearest model vertex among ``bsub`` (indices),
    point-to-plane along that vertex's normal, offset by ``offset`` mm (the hull's dilation):
    ``r = n . (v - p) + offset``; its derivative includes the normal's rotation.
    """
    mcol = cols_out.shape[2]
    J3 = np.zeros((3, mcol))
    n = 0
    for v in range(0, verts.shape[0], vstride):
        d = dist[v]
        if d <= 0.0:
            continue
        L = vlink[v]
        _vertex_jac(verts[v, 0], verts[v, 1], verts[v, 2], L, chain, nchain, col_kind, col_axis, col_piv, J3)
        g0 = (verts[v, 0] - nearest[v, 0]) / d
        g1 = (verts[v, 1] - nearest[v, 1]) / d
        g2 = (verts[v, 2] - nearest[v, 2]) / d
        r_out[0, n] = d
        k_out[0, n] = 0
        id_out[0, n] = v
        _put_jac(cols_out[0, n], J_out[0, n], L, g0, g1, g2, J3, chain, nchain)
        n += 1
    for i in range(bpts.shape[0]):
        best = np.inf
        bv = -1
        for m in range(bsub.shape[0]):
            v = bsub[m]
            dx = verts[v, 0] - bpts[i, 0]
            dy = verts[v, 1] - bpts[i, 1]
            dz = verts[v, 2] - bpts[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            if d2 < best:
                best = d2
                bv = v
        if bv < 0:
            continue
        L = vlink[bv]
        _vertex_jac(
            verts[bv, 0], verts[bv, 1], verts[bv, 2], L, chain, nchain, col_kind, col_axis, col_piv, J3
        )
        ex = verts[bv, 0] - bpts[i, 0]
        ey = verts[bv, 1] - bpts[i, 1]
        ez = verts[bv, 2] - bpts[i, 2]
        n0 = normals[bv, 0]
        n1 = normals[bv, 1]
        n2 = normals[bv, 2]
        r_out[0, n] = n0 * ex + n1 * ey + n2 * ez + offset
        k_out[0, n] = 1
        id_out[0, n] = verts.shape[0] * (1 + i) + bv
        for j in range(mcol):
            if j < nchain[L]:
                c = chain[L, j]
                cols_out[0, n, j] = c
                dn = 0.0
                if col_kind[c] == 0:  # the normal turns with the link: d n = (pi/180) a x n
                    a0 = col_axis[c, 0]
                    a1 = col_axis[c, 1]
                    a2 = col_axis[c, 2]
                    dn = DEG * (
                        (a1 * n2 - a2 * n1) * ex + (a2 * n0 - a0 * n2) * ey + (a0 * n1 - a1 * n0) * ez
                    )
                J_out[0, n, j] = dn + n0 * J3[0, j] + n1 * J3[1, j] + n2 * J3[2, j]
            else:
                cols_out[0, n, j] = -1
                J_out[0, n, j] = 0.0
        n += 1
    n_out[0] = n


@njit(cache=True, nogil=True)
def normal_equations(r_out, k_out, cols_out, J_out, n_out, w_push, w_pull, c_pull, c_push, JtJ, g, cost):
    """Per slot: ``JtJ[c] = sum w J^T J``, ``g[c] = sum w J^T r``, ``cost[c] = sum rho(r)`` with the
    Cauchy kernel ``rho = c^2 / 2 log(1 + r^2 / c^2)`` (IRLS weight 1 / (1 + r^2 / c^2)) of scale
    ``c_pull`` on PULL rows and ``c_push`` on PUSH rows (0: plain ``r^2 / 2``); rows scaled by
    ``w_push`` / ``w_pull`` (weights of the squares)."""
    nslot = r_out.shape[0]
    mcol = cols_out.shape[2]
    P = JtJ.shape[1]
    c2 = c_pull * c_pull
    c2p = c_push * c_push
    for c in range(nslot):
        for a in range(P):
            g[c, a] = 0.0
            for b in range(P):
                JtJ[c, a, b] = 0.0
        acc = 0.0
        for i in range(n_out[c]):
            r = r_out[c, i]
            if k_out[c, i] == 0:
                rho, w = _rho(r, c2p)
                w *= w_push
                acc += w_push * rho
            else:
                rho, w = _rho(r, c2)
                w *= w_pull
                acc += w_pull * rho
            for j in range(mcol):
                a = cols_out[c, i, j]
                if a < 0:
                    break
                ja = J_out[c, i, j] * w
                g[c, a] += ja * r
                for k in range(mcol):
                    b = cols_out[c, i, k]
                    if b < 0:
                        break
                    JtJ[c, a, b] += ja * J_out[c, i, k]
        cost[c] = acc


# ---------------------------------------------------------------------------------------------
# the objective without a Jacobian: the search's score


@njit(cache=True)
def silhouette_cost(
    verts,
    normals,
    vstride,
    Rc,
    tc,
    intr,
    dist,
    near,
    centre,
    inv_f,
    mm_per_px,
    img_size,
    fields,
    f_off,
    f_size,
    f_org,
    cpts,
    cnrm,
    c_off,
    outline_cos,
    w_push,
    w_pull,
    c_pull,
    c_push,
):
    """The objective of :func:`silhouette_rows` + :func:`normal_equations` (same rows, same
    kernels) without any Jacobian: the search's cheap score. Returns the cost (cameras summed in
    order)."""
    nc = Rc.shape[0]
    nv = verts.shape[0]
    puv = np.empty((nv, 2))
    ok = np.zeros(nv, np.bool_)
    oidx = np.empty(nv, np.int64)
    # no rows stored, no columns: the row arguments are placeholders of their types
    i1, i2 = np.zeros(1, np.int64), np.zeros((1, 1), np.int64)
    f2 = np.zeros((1, 1))
    k2, i3, f3 = np.zeros((1, 1), np.int8), np.zeros((1, 1, 1), np.int64), np.zeros((1, 1, 1))
    c2 = c_pull * c_pull
    c2p = c_push * c_push
    total = 0.0
    for c in range(nc):
        total += _view_rows(
            verts, normals, i1, vstride, i2, i1, i1, f2, f2, Rc, tc, intr, dist, near, centre, inv_f,
            mm_per_px, img_size, fields, f_off, f_size, f_org, cpts, cnrm, c_off, outline_cos, c, False,
            False, w_push, w_pull, c2, c2p, puv, ok, oidx, f2, k2, i3, f3, i2,
        )[1]  # fmt: skip
    return total


@njit(cache=True, parallel=True)
def score_rotations(
    vs,
    ns,
    cm,
    centre,
    rots,
    Rc,
    tc,
    intr,
    dist,
    near,
    ccentre,
    inv_f,
    mm_per_px,
    img_size,
    fields,
    f_off,
    f_size,
    f_org,
    cpts,
    cnrm,
    c_off,
    outline_cos,
    w_push,
    w_pull,
    c_pull,
    c_push,
    out,
):
    """:func:`silhouette_cost` of the model points ``vs`` / normals ``ns`` (v, 3) turned by each
    rotation ``rots[k]`` (3, 3) about their centroid ``cm`` and moved to ``centre``: the search's
    candidate scores in one call, into ``out`` (k,).
    Candidates run in parallel; each is computed alone into its own slot, so the scores do not
    depend on the thread count."""
    nv = vs.shape[0]
    for k in prange(rots.shape[0]):
        vt = np.empty((nv, 3))
        nt = np.empty((nv, 3))
        A = rots[k]
        for v in range(nv):
            x = vs[v, 0] - cm[0]
            y = vs[v, 1] - cm[1]
            z = vs[v, 2] - cm[2]
            for i in range(3):
                vt[v, i] = A[i, 0] * x + A[i, 1] * y + A[i, 2] * z + centre[i]
                nt[v, i] = A[i, 0] * ns[v, 0] + A[i, 1] * ns[v, 1] + A[i, 2] * ns[v, 2]
        out[k] = silhouette_cost(
            vt,
            nt,
            1,
            Rc,
            tc,
            intr,
            dist,
            near,
            ccentre,
            inv_f,
            mm_per_px,
            img_size,
            fields,
            f_off,
            f_size,
            f_org,
            cpts,
            cnrm,
            c_off,
            outline_cos,
            w_push,
            w_pull,
            c_pull,
            c_push,
        )
