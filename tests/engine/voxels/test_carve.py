"""Octree carving (engine.carve), the hull's queries (engine.hull, engine.edt) and the SAT."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys

import numba
import numpy as np
import pytest

import engine
from engine.cameras.camera import make_camera, make_layout, save_cameras
from engine.capture.masks import save_masks
from engine.cli.carve import add_command as add_carve_command
from engine.errors import CameraError, HandHullError, MaskError
from engine.voxels import carve_kernels
from engine.voxels.carve import carve, carve_files
from engine.voxels.edt import edt_nearest
from engine.voxels.hull import EMPTY, FULL, PARTIAL, HullError, load_hull
from engine.voxels.sat import cropped_tables, rect_count, summed_area_tables
from tests.helpers import ROOT
from tests.helpers.hulls import voxel_hull
from tests.helpers.naive_carve import (
    OFFSETS,
    brute_distance,
    capsule_distance,
    capsule_mask,
    naive_carve,
)

TARGET = np.array([0.0, 95.0, 0.0])


def blob_masks(rng, cams, n=4):
    out = []
    for c in cams:
        yy, xx = np.mgrid[0 : c.height, 0 : c.width]
        m = np.zeros((c.height, c.width), bool)
        for _ in range(n):
            cx, cy = rng.uniform(0.2, 0.8) * c.width, rng.uniform(0.2, 0.8) * c.height
            ax, ay = rng.uniform(3, c.width / 4), rng.uniform(3, c.height / 4)
            m |= ((xx - cx) / ax) ** 2 + ((yy - cy) / ay) ** 2 <= 1
        out.append(np.where(m, 255, 0).astype(np.uint8))
    return out


def with_distortion(cams, rng):
    return [
        make_camera(
            c.name,
            c.width,
            c.height,
            c.K,
            c.R,
            c.t,
            [
                rng.uniform(-0.2, 0.1),
                rng.uniform(-0.05, 0.05),
                rng.uniform(-3e-3, 3e-3),
                rng.uniform(-3e-3, 3e-3),
                0.0,
            ],
        )
        for c in cams
    ]


def node_dict(hull):
    return {
        (int(lv), *map(int, ijk)): int(s)
        for lv, ijk, s in zip(hull.node_level, hull.node_ijk, hull.node_state)
    }


def voxel_set(hull):
    return set(map(tuple, hull.ijk.tolist()))


@pytest.fixture(scope="module")
def hand():
    """A mildly bent simulated hand seen by 8 sphere cameras at 640 x 480."""
    rig = engine.load_rig()
    q = rig.zero_pose()
    for name in rig.dof_names:
        if name.endswith(".flex") and ".cm." not in name:
            q[rig.dof_index(name)] = 20.0
    cams = make_layout("sphere", 8, 500, 640, 480)
    surface = engine.build_surface(rig)
    verts = engine.posed_vertices(surface, engine.forward_nb(rig, q))
    return cams, engine.simulate(rig, q, cams, surface=surface), verts


SPHERE = [(TARGET, TARGET, 30.0)]
CAPSULE = [((-45.0, 70.0, -5.0), (40.0, 120.0, 12.0), 9.0)]


@pytest.fixture(scope="module")
def shapes_scene():
    out = {}
    for name, shape in (("sphere", SPHERE), ("capsule", CAPSULE)):
        for distorted in (False, True):
            cams = make_layout("sphere", 4, 300, 160, 120)
            if distorted:
                cams = [
                    make_camera(c.name, c.width, c.height, c.K, c.R, c.t, [-0.15, 0.03, 2e-3, -1e-3, 0])
                    for c in cams
                ]
            out[name, distorted] = (cams, [capsule_mask(c, shape) for c in cams], shape)
    return out


# -- the kernel against its naive twin --------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("partial", ["keep", "drop"])
@pytest.mark.parametrize("pad", [0.5, 1.0])
def test_kernel_matches_naive_twin(seed, partial, pad):
    rng = np.random.default_rng(seed)
    cams = make_layout("sphere", 2 + seed % 2, 300, 64, 48)
    if seed >= 2:
        cams = with_distortion(cams, rng)
    masks = blob_masks(rng, cams)
    origin = TARGET - 128 + rng.uniform(-10, 10, 3)
    level = 4 + seed % 2
    # the exact corner projection (affine_max_px=0); the default's affine boxes: test below
    hull = carve(
        masks,
        cams,
        level=level,
        partial=partial,
        root_edge_mm=256.0,
        origin_mm=origin,
        pad_px=pad,
        affine_max_px=0.0,
    )
    states, voxels = naive_carve(masks, cams, level, partial, 256.0, origin, pad=pad)
    assert node_dict(hull) == states
    assert voxel_set(hull) == voxels
    assert hull.n_voxels == len(voxels)  # no duplicates
    # octree arrays: children of a partial node are its 8 consecutive successors
    for q in np.flatnonzero(hull.node_child >= 0)[:50]:
        kids = hull.node_child[q] + np.arange(8)
        assert (hull.node_level[kids] == hull.node_level[q] + 1).all()
        assert (hull.node_ijk[kids] == 2 * hull.node_ijk[q] + OFFSETS).all()
    assert (hull.node_state[hull.node_child >= 0] == PARTIAL).all()


def test_affine_boxes_hold_the_exact_corner_boxes():
    """_affine_frame's boxes, grown by its bound, hold the box of the 8 projected corners of
    every child, for random cameras, node sizes and depths down to near the plane."""
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(400):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        e = q * rng.uniform(0.05, 20.0)  # rows: child edges in the camera frame
        zs = np.abs(e[:, 2]).sum()
        m = np.array([rng.uniform(-300, 300), rng.uniform(-300, 300), rng.uniform(zs + 2.0, 900.0)])
        fx, fy, cx, cy = rng.uniform(100, 2000), rng.uniform(100, 2000), 320.0, 240.0
        out = carve_kernels._affine_frame(*m, *e.ravel(), fx, fy, cx, cy, zs, 1.0)
        bound = out[0]
        assert bound >= 0.0
        p0 = m - e.sum(axis=0)  # the parent's min corner
        for k in range(8):
            kk = np.array([k & 1, (k >> 1) & 1, (k >> 2) & 1])
            corners = np.array([p0 + (kk + OFFSETS[j]) @ e for j in range(8)])
            u = fx * corners[:, 0] / corners[:, 2] + cx
            v = fy * corners[:, 1] / corners[:, 2] + cy
            umin, umax, vmin, vmax = carve_kernels._affine_child(k, *out[1:])
            assert umin <= u.min() and u.max() <= umax and vmin <= v.min() and v.max() <= vmax
            # and no looser than the bound: the affine box is the exact one to within it
            worst = max(worst, (u.min() - umin) / (bound + 1e-7), (umax - u.max()) / (bound + 1e-7))
    assert worst <= 2.0 + 1e-9
    # a lattice point at or before the near plane: no affine boxes
    e = np.eye(3) * 5.0
    assert (
        carve_kernels._affine_frame(0.0, 0.0, 14.0, *e.ravel(), 500.0, 500.0, 0.0, 0.0, 15.0, 1.0)[0] == -1.0
    )


def test_second_order_boxes_bracket_the_exact_corner_boxes():
    """_second_order_lattice's boxes grown by its bound hold the box of every child's 8 projected
    corners and, shrunk by it, lie inside it (what _certified_state relies on); the bound is
    tight to within a factor (the rest is third order: far below the first-order bound)."""
    rng = np.random.default_rng(12)
    scratch = np.empty((12, 27))
    worst = 0.0
    for _ in range(400):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        e = q * rng.uniform(0.05, 20.0)  # rows: child edges in the camera frame
        zs = np.abs(e[:, 2]).sum()
        m = np.array([rng.uniform(-300, 300), rng.uniform(-300, 300), rng.uniform(zs + 2.0, 900.0)])
        intr = np.array([[rng.uniform(100, 2000), rng.uniform(100, 2000), 320.0, 240.0]])
        p0 = m - e.sum(axis=0)  # the parent's min corner = lattice point (0, 0, 0): base, ijk 0
        grow = carve_kernels._second_order_lattice(e[None], p0[None], intr, 0, 0.0, 0.0, 0.0, 1.0, scratch)
        assert grow > 0.0
        first = carve_kernels._affine_frame(*m, *e.ravel(), *intr[0], zs, 1.0)[0]
        assert grow <= first + 1e-7
        fx, fy, cx, cy = intr[0]
        for k in range(8):
            kk = np.array([k & 1, (k >> 1) & 1, (k >> 2) & 1])
            corners = np.array([p0 + (kk + OFFSETS[j]) @ e for j in range(8)])
            u = fx * corners[:, 0] / corners[:, 2] + cx
            v = fy * corners[:, 1] / corners[:, 2] + cy
            umin, umax, vmin, vmax = scratch[10, k], scratch[11, k], scratch[4, k], scratch[5, k]
            assert umin - grow <= u.min() <= umin + grow and umax - grow <= u.max() <= umax + grow
            assert vmin - grow <= v.min() <= vmin + grow and vmax - grow <= v.max() <= vmax + grow
            worst = max(worst, abs(u.min() - umin) / grow, abs(v.max() - vmax) / grow)
    assert 0.01 < worst <= 1.0
    # a lattice point at or before the near plane: no boxes
    e = np.eye(3) * 5.0
    base = np.array([[-5.0, -5.0, 9.0]])  # centre at depth 14, lattice down to 9
    assert carve_kernels._second_order_lattice(e[None], base, intr, 0, 0.0, 0.0, 0.0, 10.0, scratch) == -1.0


@pytest.mark.parametrize("level", [6, 8])
@pytest.mark.parametrize("partial", ["keep", "drop"])
@pytest.mark.parametrize("pad", [0.5, 1.0, 2.0])
def test_certified_carve_is_the_exact_one(hand, level, partial, pad):
    """certify=True (the default): every answer of the fast boxes that the exact box might not
    give is re-decided, so the carve is the exact one bit for bit, with the first-order affine
    boxes (affine_max_px) as with the default second-order ones."""
    cams, masks, _ = hand
    exact = carve(masks, cams, level=level, partial=partial, pad_px=pad, affine_max_px=0.0)
    for amax in (carve_kernels.AFFINE_MAX_PX, 1.0):
        fast = carve(masks, cams, level=level, partial=partial, pad_px=pad, affine_max_px=amax)
        assert np.array_equal(fast.node_ijk, exact.node_ijk)
        assert np.array_equal(fast.node_state, exact.node_state)
        assert np.array_equal(fast.ijk, exact.ijk)
        assert fast.stats["camera_tests"] == exact.stats["camera_tests"]


@pytest.mark.parametrize("level", [6, 8])
@pytest.mark.parametrize("partial", ["keep", "drop"])
def test_affine_hull_is_a_tight_superset_of_the_exact_one(hand, level, partial):
    """Affine boxes at fine nodes only turn exact EMPTY or FULL answers partial: with ``keep``
    their voxels hold the exact hull's (the default), with ``drop`` they lie in them, and they
    differ, by well under 1 %."""
    cams, masks, verts = hand
    exact = carve(masks, cams, level=level, partial=partial)
    affine = carve(
        masks, cams, level=level, partial=partial, affine_max_px=carve_kernels.AFFINE_MAX_PX, certify=False
    )
    a, b = voxel_set(exact), voxel_set(affine)
    assert a <= b if partial == "keep" else b <= a
    assert len(a ^ b) <= 0.01 * len(a)
    if level == 8:
        assert a != b  # (the finest level is affine there: the test compares two different carves)
    if partial == "keep":
        assert affine.contains(verts).all()


def test_inherited_views_equal_retesting_without_distortion():
    rng = np.random.default_rng(7)
    cams = make_layout("sphere", 3, 300, 64, 48)
    masks = blob_masks(rng, cams)
    origin = TARGET - 128
    a, _ = naive_carve(masks, cams, 4, "keep", 256.0, origin, inherit=True)
    b, _ = naive_carve(masks, cams, 4, "keep", 256.0, origin, inherit=False)
    assert a == b


def test_results_do_not_depend_on_threads_or_chunks(hand):
    cams, masks, _ = hand
    ref = carve(masks, cams, level=7)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = carve(masks, cams, level=7, chunk=5)
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(ref.node_state, one.node_state)
    assert np.array_equal(ref.ijk, one.ijk)
    # every level on the parallel kernel, or every level on one thread: the same hull
    for parallel_min in (1, 10**9):
        other = carve(masks, cams, level=7, chunk=3, parallel_min=parallel_min)
        assert np.array_equal(ref.node_state, other.node_state) and np.array_equal(ref.ijk, other.ijk)
        assert other.stats["camera_tests"] == ref.stats["camera_tests"]


def test_state_constants_agree():
    assert (EMPTY, FULL, PARTIAL) == (carve_kernels.EMPTY, carve_kernels.FULL, carve_kernels.PARTIAL)


# -- conservative on exact silhouettes --------------------------------------------------------


@pytest.mark.parametrize("name", ["sphere", "capsule"])
@pytest.mark.parametrize("distorted", [False, True])
@pytest.mark.parametrize("level", [5, 7])
def test_conservative_on_exact_silhouettes(shapes_scene, name, distorted, level):
    cams, masks, shape = shapes_scene[name, distorted]
    origin = TARGET - 64 + 0.37
    hull = carve(masks, cams, level=level, root_edge_mm=128.0, origin_mm=origin)
    n = 2**level
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    corners = origin + (g[:, None, :] + OFFSETS[None]) * hull.voxel_size_mm
    inside = (capsule_distance(corners.reshape(-1, 3), shape).reshape(-1, 8) <= 0).all(axis=1)
    assert inside.sum() > 20
    kept = voxel_set(hull)
    assert all(v in kept for v in map(tuple, g[inside].tolist())), "a voxel inside the shape was carved"
    # every full node projects inside every true silhouette: the rays of its corners hit the shape
    full = np.flatnonzero(hull.node_state == FULL)
    assert full.size > 0
    e = hull.root_edge_mm / 2.0 ** hull.node_level[full]
    pts = (origin + (hull.node_ijk[full][:, None, :] + OFFSETS[None]) * e[:, None, None]).reshape(-1, 3)
    for cam in cams:
        d = pts - cam.center
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        # distance of each corner ray (line) to the shape's axis segment <= radius
        ((a, b, r),) = shape
        a, b = np.asarray(a, float), np.asarray(b, float)
        D, w0 = b - a, a - cam.center
        du, wu = d @ D, d @ w0
        qa = D @ D - du**2
        t = np.clip(np.where(qa > 1e-12, -(w0 @ D - wu * du) / np.where(qa > 1e-12, qa, 1), 0), 0, 1)
        w = w0 + t[:, None] * D
        miss = np.einsum("ij,ij->i", w, w) - np.einsum("ij,ij->i", w, d) ** 2 > r * r + 1e-9
        assert not miss.any(), f"{miss.sum()} corners of full nodes project outside {cam.name}'s silhouette"


# -- invariants -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def blob_scene():
    cams = make_layout("sphere", 4, 300, 96, 72)
    masks = [capsule_mask(c, SPHERE + CAPSULE) for c in cams]
    return cams, masks


def test_adding_a_camera_never_adds_a_voxel(blob_scene):
    cams, masks = blob_scene
    origin = TARGET - 128
    for partial in ("keep", "drop"):
        prev = None
        for k in range(1, len(cams) + 1):
            cur = voxel_set(
                carve(masks[:k], cams[:k], level=6, partial=partial, root_edge_mm=256.0, origin_mm=origin)
            )
            if prev is not None:
                assert cur <= prev
            prev = cur


def test_all_background_empties_the_hull(blob_scene):
    cams, masks = blob_scene
    masks = list(masks)
    masks[2] = np.zeros_like(masks[2])
    hull = carve(masks, cams, level=6)
    assert hull.is_empty and hull.n_voxels == 0 and hull.ijk.shape == (0, 3)
    assert hull.volume_mm3 == 0 and not hull.contains(TARGET[None]).any()
    assert "EMPTY" in hull.summary()
    with pytest.raises(HullError, match="empty"):
        hull.distance(TARGET[None])


def test_all_foreground_view_changes_nothing(blob_scene):
    cams, masks = blob_scene
    origin = TARGET - 128
    extra = make_layout("sphere", 5, 300, 96, 72)[4:]
    for partial in ("keep", "drop"):
        base = carve(masks, cams, level=6, partial=partial, root_edge_mm=256.0, origin_mm=origin)
        more = carve(
            masks + [np.full((72, 96), 255, np.uint8)],
            cams + extra,
            level=6,
            partial=partial,
            root_edge_mm=256.0,
            origin_mm=origin,
        )
        assert voxel_set(more) == voxel_set(base)


def test_levels_nest_under_keep(blob_scene):
    cams, masks = blob_scene
    origin = TARGET - 128
    coarse = None
    for level in (4, 5, 6, 7):
        hull = carve(masks, cams, level=level, root_edge_mm=256.0, origin_mm=origin)
        if coarse is not None:
            assert set(map(tuple, (hull.ijk // 2).tolist())) <= coarse
        coarse = voxel_set(hull)


def test_drop_is_inside_keep(blob_scene):
    cams, masks = blob_scene
    keep = carve(masks, cams, level=6, partial="keep")
    drop = carve(masks, cams, level=6, partial="drop")
    assert voxel_set(drop) < voxel_set(keep)
    assert np.array_equal(keep.node_state, drop.node_state)


# -- agreement with the simulator -------------------------------------------------------------


@pytest.mark.parametrize("level", [8, 9])
def test_hull_contains_the_simulated_surface(hand, level):
    cams, masks, verts = hand
    hull = carve(masks, cams, level=level)
    assert hull.voxel_size_mm == 512.0 / 2**level and hull.level == level
    assert hull.contains(verts).mean() >= 0.999
    # stats are consistent
    s = hull.stats
    assert len(s["tests"]) == level + 1 and s["tests"][0] == 1
    assert [f + p + e for f, p, e in zip(s["full"], s["partial"], s["empty"])] == s["tests"]
    assert hull.ijk.dtype == np.int32 and hull.ijk.shape[1] == 3


def test_default_origin_centres_the_root_on_the_rig(hand):
    cams, masks, _ = hand
    hull = carve(masks, cams, level=6)
    np.testing.assert_allclose(hull.origin_mm + 256.0, TARGET, atol=1e-6)


# -- queries against brute force --------------------------------------------------------------


def random_hull(rng, h=2.0):
    ijk = np.unique(rng.integers(0, 12, (150, 3)), axis=0).astype(np.int32)
    ijk = np.concatenate([ijk, ijk + 30])  # two clusters, far apart
    return voxel_hull(ijk, h)


def test_contains_distance_nearest_against_brute_force():
    rng = np.random.default_rng(3)
    hull = random_hull(rng)
    h = hull.voxel_size_mm
    lo, hi = hull.bounds_mm()
    pts = rng.uniform(lo - 60, hi + 60, (600, 3))  # many beyond the 10 mm grid margin
    pts = np.concatenate([pts, hull.centers()[:50], rng.uniform(lo, hi, (200, 3))])
    cell = np.floor((pts - hull.origin_mm) / h).astype(int)
    occ = voxel_set(hull)
    expect = np.array([tuple(c) in occ for c in cell.tolist()])
    got = hull.contains(pts)
    assert np.array_equal(got, expect)
    d_true = brute_distance(pts, hull.origin_mm, h, hull.ijk)
    d, near = hull.distance_and_nearest(pts)
    assert np.array_equal(hull.distance(pts), d) and np.array_equal(hull.nearest(pts), near)
    assert (d[got] == 0).all() and np.array_equal(near[got], pts[got])
    assert (d >= d_true - 1e-9).all()
    # inside the query grid: within 3 sqrt(3) / 2 voxels of the truth, almost always exact
    g = hull._grid()
    g_lo, g_hi = g["g0"], g["g0"] + np.array(g["occ"].shape) * h
    in_grid = ((pts >= g_lo) & (pts <= g_hi)).all(axis=1)
    assert in_grid.sum() > 300 and (~in_grid).sum() > 100
    assert (d[in_grid] <= d_true[in_grid] + 1.5 * math.sqrt(3) * h + 1e-9).all()
    assert np.mean(np.abs(d - d_true)[in_grid] < 1e-9) > 0.95
    # outside it: never more than the distance to the clamped point plus that point's distance
    clamped = np.clip(pts, g_lo, g_hi)
    bound = np.linalg.norm(pts - clamped, axis=1) + hull.distance(clamped)
    assert (d <= bound + 1e-9).all()
    # the nearest point is on an occupied cube, at the reported distance
    np.testing.assert_allclose(np.linalg.norm(pts - near, axis=1), d, atol=1e-9)
    assert (brute_distance(near, hull.origin_mm, h, hull.ijk) < 1e-9).all()


def test_edt_against_brute_force():
    rng = np.random.default_rng(5)
    occ = (rng.random((9, 7, 11)) > 0.97).astype(np.uint8)
    occ[0, 0, 0] = 1
    d2, ax, ay, az = edt_nearest(occ)
    sites = np.argwhere(occ)
    cells = np.argwhere(np.ones_like(occ))
    brute = ((cells[:, None, :] - sites[None]) ** 2).sum(-1).min(1)
    assert np.array_equal(d2[tuple(cells.T)], brute)
    x, y, z = cells.T
    sx = ax[x, y, z]
    sy = ay[sx, y, z]
    sz = az[sx, sy, z]
    assert occ[sx, sy, sz].all()
    assert np.array_equal(((cells - np.column_stack([sx, sy, sz])) ** 2).sum(1), brute)
    e2, *_ = edt_nearest(np.zeros((3, 4, 5), np.uint8))
    assert np.isinf(e2).all()


def test_summed_area_tables():
    rng = np.random.default_rng(2)
    masks = [rng.random((48, 64)) > 0.5, (rng.random((30, 20)) > 0.3).astype(np.uint8) * 255]
    tables = summed_area_tables(masks)
    assert tables.shape == (2, 49, 65) and tables.dtype == np.int32
    for k, m in enumerate(masks):
        ref = np.zeros((m.shape[0] + 1, m.shape[1] + 1), np.int64)
        ref[1:, 1:] = (m > 0).cumsum(0).cumsum(1)
        assert np.array_equal(tables[k, : m.shape[0] + 1, : m.shape[1] + 1], ref)


@pytest.mark.parametrize("width", [64, 61])  # rows as uint64 words, and byte by byte
def test_cropped_tables_count_as_the_full_tables(width):
    rng = np.random.default_rng(5)
    blob = np.zeros((48, width), np.uint8)
    blob[9:30, 13:40] = (rng.random((21, 27)) > 0.4) * rng.integers(1, 256, (21, 27))
    corner = np.zeros((30, 20), bool)
    corner[29, 19] = True  # one pixel in the last row and column
    masks = [blob, blob > 0, corner, np.zeros((48, width), np.uint8), blob.astype(np.float32) - 1.0]
    tables, boxes = cropped_tables(masks)
    full = summed_area_tables(masks)
    assert tables.dtype == np.int32 and boxes.shape == (5, 5)
    assert boxes[0, :4].tolist() == boxes[1, :4].tolist() and boxes[3, 2:4].tolist() == [0, 0]
    assert boxes[2].tolist() == [29, 19, 1, 1, 1]
    assert boxes[:, 4].tolist() == [1, 1, 1, 1, 1]  # blob's values 1..255: binarised
    sizes = np.concatenate([[m.shape for m in masks], boxes], axis=1).astype(np.int64)
    for k, m in enumerate(masks):
        h, w = m.shape
        r0, c0, bh, bw, _ = (int(v) for v in boxes[k])
        fg = np.argwhere(m > 0)
        if fg.size:  # the box is the foreground's bounding box
            assert [r0, c0, r0 + bh, c0 + bw] == [*fg.min(0), *(fg.max(0) + 1)]
        for _ in range(200):
            ra, rb = np.sort(rng.integers(0, h, 2))
            ca, cb = np.sort(rng.integers(0, w, 2))
            got = carve_kernels._count(k, ra, rb, ca, cb, sizes, tables)  # the kernels' count
            assert got == rect_count(full[k], ra, rb, ca, cb)


@pytest.mark.parametrize("width", [64, 61])  # rows as uint64 words, and byte by byte
def test_two_level_masks_are_summed_as_they_are(width):
    """A uint8 mask of 0 and 255 only counts 255 a pixel (no binarising pass), one of 0 and 1 counts
    1; a single other value anywhere (inside the box or out of it) makes it binarised. Every
    count divided by its unit is the full table's."""
    rng = np.random.default_rng(8)
    fg = np.zeros((40, width), bool)
    fg[5:33, 11:50] = rng.random((28, 39)) > 0.5
    m255 = np.where(fg, 255, 0).astype(np.uint8)
    m01 = fg.astype(np.uint8)
    odd_in = m255.copy()
    odd_in[20, 30] = 128 if fg[20, 30] else 0
    odd_in[6, 12] = 254  # foreground, not 255
    odd_out = m255.copy()
    odd_out[0, width - 1] = 7  # outside the box
    masks = [m255, m01, odd_in, odd_out, np.zeros((40, width), np.uint8)]
    tables, boxes = cropped_tables(masks)
    assert boxes[:, 4].tolist() == [255, 1, 1, 1, 1]
    full = summed_area_tables(masks)
    sizes = np.concatenate([[m.shape for m in masks], boxes], axis=1).astype(np.int64)
    for k in range(len(masks)):
        unit = int(boxes[k, 4])
        for _ in range(300):
            ra, rb = np.sort(rng.integers(0, 40, 2))
            ca, cb = np.sort(rng.integers(0, width, 2))
            got = carve_kernels._count(k, ra, rb, ca, cb, sizes, tables)
            assert got == unit * rect_count(full[k], ra, rb, ca, cb)
    # the carve of 0 / 255 masks is that of the same masks as bool (unit 1)
    cams = make_layout("sphere", 4, 300, 160, 120)
    rng = np.random.default_rng(2)
    u8 = blob_masks(rng, cams)
    a = carve(u8, cams, level=5)
    b = carve([m > 0 for m in u8], cams, level=5)
    assert np.array_equal(a.node_state, b.node_state) and np.array_equal(a.ijk, b.ijk)


def test_points_are_validated():
    hull = random_hull(np.random.default_rng(0))
    for bad in ([[0, 0]], [[np.nan, 0, 0]], "abc"):
        with pytest.raises(HullError):
            hull.contains(bad)
    assert hull.contains([1.0, 2.0, 3.0]).shape == (1,)


# -- outputs and I/O --------------------------------------------------------------------------


def test_save_load_round_trip(hand, tmp_path):
    cams, masks, verts = hand
    hull = carve(masks, cams, level=7, partial="drop")
    path = hull.save(tmp_path / "hull.npz")
    with np.load(path) as z:
        assert z["voxel_size_mm"].dtype == np.float64 and z["origin_mm"].shape == (3,)
        assert z["ijk"].dtype == np.int32 and int(z["level"]) == 7
    back = load_hull(path)
    for name in ("ijk", "origin_mm", "node_level", "node_ijk", "node_state", "node_child", "level_start"):
        assert np.array_equal(getattr(back, name), getattr(hull, name)), name
    assert (back.voxel_size_mm, back.level, back.root_edge_mm, back.partial) == (4.0, 7, 512.0, "drop")
    assert back.stats["tests"] == hull.stats["tests"]
    np.testing.assert_allclose(back.centers(), hull.origin_mm + (hull.ijk + 0.5) * 4.0)
    assert back.volume_mm3 == hull.n_voxels * 64.0
    assert np.array_equal(back.contains(verts), hull.contains(verts))
    leaves = hull.occupied_leaves
    assert (hull.node_state[leaves] == FULL).all()


def test_load_hull_refuses_bad_files(tmp_path):
    with pytest.raises(HullError, match="not found"):
        load_hull(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(HullError, match="readable"):
        load_hull(tmp_path / "junk.npz")
    np.savez(tmp_path / "partial.npz", level=3)
    with pytest.raises(HullError, match="lacks"):
        load_hull(tmp_path / "partial.npz")


# -- bad input --------------------------------------------------------------------------------


def test_bad_arguments_are_refused(blob_scene):
    cams, masks = blob_scene
    with pytest.raises(MaskError, match="3 masks for 4 cameras"):
        carve(masks[:3], cams)
    with pytest.raises(MaskError, match="shape"):
        carve([m[:-1] for m in masks], cams)
    with pytest.raises(MaskError, match="dtype"):
        carve([m.astype(str) for m in masks], cams)
    with pytest.raises(MaskError, match="NaN"):
        carve([np.full(m.shape, np.nan) for m in masks], cams)
    for level in (0, 11, 8.0, True, "8"):
        with pytest.raises(HullError, match="level must be an integer from 1 to 10"):
            carve(masks, cams, level=level)
    with pytest.raises(HullError, match="'keep'"):
        carve(masks, cams, partial="maybe")
    with pytest.raises(HullError, match="root edge"):
        carve(masks, cams, root_edge_mm=-5)
    with pytest.raises(HullError, match="origin_mm"):
        carve(masks, cams, origin_mm=(1, 2))
    with pytest.raises(HullError, match="origin_mm"):
        carve(masks, cams, origin_mm=(1, np.nan, 2))
    with pytest.raises(HullError, match="certify must be True or False"):
        carve(masks, cams, certify="yes")
    with pytest.raises(CameraError, match="no cameras"):
        carve([], [])
    with pytest.raises(CameraError, match="optical axes"):
        carve(masks[:1], cams[:1])  # one camera: no common view to place the root
    assert not carve(masks[:1], cams[:1], level=4, origin_mm=TARGET - 256).is_empty
    assert issubclass(HullError, HandHullError)


def test_folded_distortion_is_refused():
    cam = make_layout("sphere", 1, 300, 64, 48)[0]
    bad = make_camera("bad", 64, 48, cam.K, cam.R, cam.t, [-3.0, 0, 0, 0, 0])
    with pytest.raises(CameraError, match="bad"):
        carve([np.zeros((48, 64), np.uint8)], [bad], level=3, origin_mm=TARGET - 256)


@pytest.fixture()
def files(tmp_path, blob_scene):
    cams, masks = blob_scene
    save_cameras(tmp_path / "cameras.json", cams)
    save_masks(tmp_path / "masks", cams, masks)
    return tmp_path


def test_files_end_to_end_errors(files):
    hull = carve_files(files / "cameras.json", files / "masks", level=5)
    assert not hull.is_empty
    (files / "empty").mkdir()
    with pytest.raises(MaskError, match="folder is empty"):
        carve_files(files / "cameras.json", files / "empty")
    (files / "masks" / "cam02.png").write_bytes(b"garbage")
    with pytest.raises(MaskError, match="not a readable image"):
        carve_files(files / "cameras.json", files / "masks")
    data = json.loads((files / "cameras.json").read_text())
    for field_ in ("K", "R", "t"):
        broken = json.loads(json.dumps(data))
        v = broken["cameras"][1][field_]
        if isinstance(v[0], list):
            v[0][0] = float("nan")
        else:
            v[0] = float("nan")
        (files / "nan.json").write_text(json.dumps(broken))
        with pytest.raises(CameraError, match=f"{field_} contains NaN"):
            carve_files(files / "nan.json", files / "masks")


def _cli(argv):
    parser = argparse.ArgumentParser(prog="engine")
    add_carve_command(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cli_writes_a_hull_and_prints_one_line(files, capsys):
    out = files / "hull.npz"
    assert (
        _cli(
            [
                "carve",
                "--cameras",
                str(files / "cameras.json"),
                "--masks",
                str(files / "masks"),
                "--level",
                "6",
                "--partial",
                "drop",
                "--root-edge",
                "256",
                "--origin=-128,-33,-128",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    line = capsys.readouterr().out
    assert line.count("\n") == 1 and "voxels of 4 mm (level 6, drop)" in line
    hull = load_hull(out)
    assert hull.level == 6 and hull.root_edge_mm == 256.0
    np.testing.assert_allclose(hull.origin_mm, [-128, -33, -128])
    with pytest.raises(HandHullError, match="--origin"):
        _cli(
            [
                "carve",
                "--cameras",
                str(files / "cameras.json"),
                "--masks",
                str(files / "masks"),
                "--origin",
                "1,2",
                "--out",
                str(out),
            ]
        )
    with pytest.raises(HandHullError, match="level"):
        _cli(
            [
                "carve",
                "--cameras",
                str(files / "cameras.json"),
                "--masks",
                str(files / "masks"),
                "--level",
                "12",
                "--out",
                str(out),
            ]
        )


def test_engine_stays_free_of_bpy_and_compiles_from_cache():
    code = (
        "import sys, time; t = time.perf_counter(); from engine.voxels.carve import warmup; warmup(); "
        "print(time.perf_counter() - t, 'bpy' in sys.modules)"
    )
    subprocess.run(
        [sys.executable, "-c", code],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )  # fills the cache if needed
    out = subprocess.run(
        [sys.executable, "-c", code],
        check=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
    ).stdout.split()
    assert out[1] == "False"


def test_prepared_rigs_are_reused_only_for_read_only_cameras(hand):
    """carve keeps the prepared per-camera arrays of recent rigs (engine.voxels.carve._prepared_rig):
    a cached carve is the fresh one bit for bit, a camera whose arrays can change is prepared
    anew (moving it in place moves the hull), and the cache stays bounded."""
    from dataclasses import replace

    from engine.voxels import carve_rig as carve_mod

    cams, masks, _ = hand
    carve_mod._rig_cache.clear()
    first = carve(masks, cams, level=6)
    assert len(carve_mod._rig_cache) == 1
    again = carve(masks, cams, level=6)  # from the cache
    assert len(carve_mod._rig_cache) == 1
    loose = [replace(c, R=c.R.copy(), t=c.t.copy()) for c in cams]  # writeable arrays: never cached
    fresh = carve(masks, loose, level=6)
    assert len(carve_mod._rig_cache) == 1
    for h in (again, fresh):
        assert np.array_equal(h.node_ijk, first.node_ijk) and np.array_equal(h.node_state, first.node_state)
        assert np.array_equal(h.ijk, first.ijk) and np.array_equal(h.origin_mm, first.origin_mm)
    # move one writeable camera in place by 40 mm along its image x: the hull follows the masks' new
    # meaning, as for a fresh camera at that place
    origin = first.origin_mm
    loose[0].t[0] += 40.0
    moved = carve(masks, loose, level=6, origin_mm=origin)
    shifted = [make_camera(c.name, c.width, c.height, c.K, c.R, c.t.copy()) for c in loose]
    expect = carve(masks, shifted, level=6, origin_mm=origin)
    assert np.array_equal(moved.ijk, expect.ijk)
    assert voxel_set(moved) != voxel_set(first)
    # bounded: one entry per (rig, level, root, pad, origin)
    for level in range(1, carve_mod.RIG_CACHE_SIZE + 4):
        carve(masks, cams, level=min(level, 6), pad_px=1.0 + level / 16)
    assert len(carve_mod._rig_cache) == carve_mod.RIG_CACHE_SIZE
