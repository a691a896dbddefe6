"""The one containment kernel (engine.voxels.contain) against its slow twin, and Hull.contains."""

import numpy as np
import pytest

from engine.voxels.contain import contains_parallel, contains_serial, point_in_grid
from tests.helpers.hulls import voxel_hull
from tests.helpers.reference import naive_contains


def grid_and_points(rng, shape=(7, 5, 9), h=2.5):
    occ = (rng.random(shape) > 0.6).astype(np.uint8)
    g0 = rng.uniform(-30, 30, 3)
    hi = g0 + np.array(shape) * h
    pts = [rng.uniform(g0 - 3 * h, hi + 3 * h, (400, 3))]  # inside and around the grid
    cells = rng.integers(0, shape, (100, 3))
    pts.append(g0 + cells * h)  # exactly on cell min corners (faces belong to the upper cell)
    pts.append(g0 + (cells + 1) * h)  # exactly on max corners, some on the grid's far faces
    face = g0 + (cells + rng.random((100, 3))) * h
    face[:, 0] = g0[0] + cells[:, 0] * h  # on an x face, elsewhere inside the cell
    pts.append(face)
    pts.append(np.array([[np.nan, 0, 0], [g0[0], np.inf, g0[2]], [-np.inf, g0[1], g0[2]]]))
    return g0, h, occ, np.ascontiguousarray(np.concatenate(pts))


@pytest.mark.parametrize("seed", range(5))
def test_kernels_match_the_slow_twin(seed):
    rng = np.random.default_rng(seed)
    g0, h, occ, pts = grid_and_points(rng)
    ref = naive_contains(pts, g0, h, occ)
    assert ref.sum() > 50 and (~ref).sum() > 50
    for kernel in (contains_serial, contains_parallel):
        out = np.empty(len(pts), np.bool_)
        kernel(pts, g0, h, occ, out)
        assert np.array_equal(out, ref)
    one = [point_in_grid(p[0], p[1], p[2], g0, h, occ) for p in pts]
    assert np.array_equal(one, ref)


def test_hand_picked_cells_and_faces():
    occ = np.zeros((2, 2, 2), np.uint8)
    occ[1, 0, 1] = 1
    g0, h = np.array([10.0, 20.0, 30.0]), 4.0
    inside = [(14.0, 20.0, 34.0), (17.9, 23.9, 37.9), (16.0, 22.0, 36.0)]
    outside = [(18.0, 22.0, 36.0), (13.99, 22.0, 36.0), (16.0, 24.0, 36.0), (9.0, 20.0, 30.0), (15, 21, 29.9)]
    pts = np.array(inside + outside)
    out = np.empty(len(pts), np.bool_)
    contains_serial(pts, g0, h, occ, out)
    assert out.tolist() == [True] * 3 + [False] * 5
    assert np.array_equal(out, naive_contains(pts, g0, h, occ))


def test_hull_contains_uses_the_kernel_on_its_occupancy_grid():
    rng = np.random.default_rng(9)
    ijk = np.unique(rng.integers(0, 10, (120, 3)), axis=0).astype(np.int32)
    hull = voxel_hull(ijk)
    g0, occ = hull.occupancy_grid()
    lo, hi = hull.bounds_mm()
    pts = np.concatenate(
        [rng.uniform(lo - 30, hi + 30, (500, 3)), hull.centers(), hull.origin_mm + ijk * 2.0]
    )
    got = hull.contains(pts)
    assert np.array_equal(got, naive_contains(pts, g0, 2.0, occ))
    # and the twin on the grid agrees with the voxel list itself
    cell = np.floor((pts - hull.origin_mm) / 2.0).astype(int)
    voxels = set(map(tuple, ijk.tolist()))
    assert np.array_equal(got, [tuple(c) in voxels for c in cell.tolist()])


def test_cell_floor_is_the_division_floor_near_every_face():
    """The multiply-then-check rule of cell_floor gives floor(d / h) bit for bit, on values a few
    ulps from cell faces where d * (1 / h) alone rounds to the wrong side."""
    from engine.voxels.contain import cell_floor

    rng = np.random.default_rng(15)
    wrong_by_multiplying = 0
    for h in (0.1, 1 / 3, 0.5, 2.0, 0.7, 512 / 2**9 * 1.1, 8.0 / 3.0, 1e-3 * np.pi):
        k = rng.integers(-4000, 4000, 4000).astype(np.float64)
        d = k * h
        steps = rng.integers(-3, 4, d.shape)
        d = np.array([np.nextafter(x, np.inf if s > 0 else -np.inf) if s else x for x, s in zip(d, steps)])
        for _ in range(2):
            d = np.where(
                steps > 1, np.nextafter(d, np.inf), np.where(steps < -1, np.nextafter(d, -np.inf), d)
            )
        d = np.concatenate([d, rng.uniform(-5000, 5000, 2000) * h, [0.0, -0.0, 5e-324, -5e-324]])
        inv = 1.0 / h
        got = np.array([cell_floor(x, h, inv) for x in d])
        assert np.array_equal(got, np.floor(d / h)), h
        wrong_by_multiplying += int((np.floor(d * inv) != np.floor(d / h)).sum())
    assert wrong_by_multiplying > 0  # the cases the division fallback is there for


@pytest.mark.parametrize("seed", range(3))
def test_occupancy_grid_and_bounds_are_numpys(seed):
    """Hull's grid and bounds (one-pass kernels) are the numpy statement of them: the voxels'
    per-axis min and max, the margin, a 1 at every voxel; negative indices and one voxel too."""
    from engine.voxels.hull import GRID_MARGIN_MM

    rng = np.random.default_rng(seed)
    n = (1, 57, 400)[seed]
    ijk = np.unique(rng.integers(-40, 60, (n, 3)), axis=0).astype(np.int32)
    rng.shuffle(ijk)
    h = 2.0
    hull = voxel_hull(ijk, h)
    margin = max(2, int(np.ceil(GRID_MARGIN_MM / h)))
    lo = ijk.min(0).astype(np.int64) - margin
    want = np.zeros(tuple(ijk.max(0).astype(np.int64) + 1 + margin - lo), np.uint8)
    want[tuple((ijk - lo).T)] = 1
    g0, occ = hull.occupancy_grid()
    assert occ.dtype == np.uint8 and np.array_equal(occ, want)
    assert np.array_equal(g0, hull.origin_mm + lo * h)
    want_b = hull.origin_mm + np.stack([ijk.min(0), ijk.max(0) + 1]) * h
    assert np.array_equal(hull.bounds_mm(), want_b)
