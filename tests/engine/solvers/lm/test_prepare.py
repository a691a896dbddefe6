"""The LM's data preparation (engine/solvers/lm/prepare.py) and its small kernels (kernels_fit.py)
against their slow, obvious twins: OpenCV's area downsampling of the 0/255 mask thresholded at 128,
the speckle-free hand box over the whole image, numpy's reductions and inverse; the pyramid cache
shared by a frame's fits; the fit's history switch."""

import cv2
import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.model.rig import load_rig
from engine.model.surface import build_surface
from engine.solvers.lm.fit import LMFit
from engine.solvers.lm.prepare import _hand_box, block_mask, prepare_ahead, prepare_silhouettes
from engine.solvers.lm.setup import hull_extent, inverse_transform
from engine.synth.raster import simulate
from engine.voxels.carve import carve


def opencv_level(m01, f):
    """The reference: OpenCV's area average of the 0/255 mask, hand where it is 128 or more."""
    h, w = m01.shape
    small = cv2.resize(
        m01[: h // f * f, : w // f * f] * np.uint8(255), (w // f, h // f), interpolation=cv2.INTER_AREA
    )
    return (small >= 128).astype(np.uint8)


def whole_image_box(m01):
    """The reference hand box: the 1/4 image over the whole mask (prepare's rule, computed naively)."""
    h, w = m01.shape
    x, y, bw, bh = cv2.boundingRect(opencv_level(m01, 4))
    if bw == 0:
        return cv2.boundingRect(m01)
    x0, y0 = max((x - 1) * 4, 0), max((y - 1) * 4, 0)
    x1, y1 = min((x + bw + 1) * 4, w), min((y + bh + 1) * 4, h)
    return x0, y0, x1 - x0, y1 - y0


@pytest.mark.parametrize("f", [2, 4, 8])
def test_block_mask_is_opencvs_area_threshold(f):
    rng = np.random.default_rng(f)
    for _ in range(40):
        h, w = f * int(rng.integers(1, 30)), f * int(rng.integers(1, 30))
        m = (rng.random((h, w)) < rng.random()).astype(np.uint8)
        if rng.random() < 0.3:  # exactly half-covered blocks: the rounding case
            m[:] = 0
            m[:, : w // 2] = 1
        out = np.empty((h // f, w // f), np.uint8)
        block_mask(m, 0, 0, f, out)
        assert np.array_equal(out, opencv_level(m, f))
        # a sub-window at a block offset: the same blocks
        if h >= 2 * f and w >= 2 * f:
            sub = np.empty((h // f - 1, w // f - 1), np.uint8)
            block_mask(m, f, f, f, sub)
            assert np.array_equal(sub, opencv_level(m, f)[1:, 1:])


def test_hand_box_is_the_whole_image_rule():
    rng = np.random.default_rng(5)
    for _ in range(60):
        h, w = int(rng.integers(8, 120)), int(rng.integers(8, 160))
        m = np.zeros((h, w), np.uint8)
        if rng.random() < 0.9:
            y, x = int(rng.integers(0, h - 2)), int(rng.integers(0, w - 2))
            m[y : y + int(rng.integers(1, h - y)), x : x + int(rng.integers(1, w - x))] = 1
        for _ in range(int(rng.integers(0, 4))):  # speckle, anywhere (also in the last partial block)
            m[int(rng.integers(0, h)), int(rng.integers(0, w))] = 1
        assert _hand_box(m) == whole_image_box(m)


@pytest.fixture(scope="module")
def scene():
    rig = load_rig()
    surface = build_surface(rig)
    cams = make_layout("sphere", 4, 500.0, 320, 240)
    q = rig.zero_pose()
    masks = simulate(rig, q, cams, surface=surface)
    return rig, surface, cams, masks, carve(masks, cams, level=6)


def test_pyramid_cache_gives_the_same_levels_and_fills_in_the_missing_ones(scene):
    rig, surface, cams, masks, hull = scene
    bool_masks = [m > 0 for m in masks]
    centre = hull.centers().mean(axis=0)
    fresh = prepare_silhouettes(bool_masks, cams, centre, (4, 2, 1))
    cache = {}
    a = prepare_silhouettes(bool_masks, cams, centre, (1,), cache=cache)
    b = prepare_silhouettes(bool_masks, cams, centre, (2, 1), cache=cache)
    assert b[1] is a[1]  # taken from the cache, not prepared again
    assert list(b) == [2, 1]
    for f, lv in b.items():
        for k, v in lv.items():
            assert np.array_equal(v, fresh[f][k]), (f, k)
    other = prepare_silhouettes(bool_masks, cams, centre + 50.0, (1,), cache=cache)
    assert other[1] is not a[1]  # another centre (another hull) is another level
    assert not np.array_equal(other[1]["mm_per_px"], a[1]["mm_per_px"])


def test_prepared_ahead_is_what_the_fit_prepares_and_the_fit_takes_it(scene, monkeypatch):
    """The tracker's read-ahead prepares a frame's levels before its fit (prepare_ahead): the same
    arrays as the fit's own set-up, and a fit given them prepares nothing more."""
    from engine.solvers.lm import fit as F

    rig, surface, cams, masks, hull = scene
    q0 = rig.zero_pose()
    q0[rig.dof_names.index("global.tx")] = 1.0
    own = LMFit(hull, rig, init=q0, surface=surface, masks=masks, cameras=cams, tracking_iters={2: 1, 1: 2})
    ahead = prepare_ahead(masks, cams, hull, (2, 1))
    assert {k for k in ahead if k != "boxes"} == {(f, hull_extent(hull)[0].tobytes()) for f in (2, 1)}
    for f in (2, 1):
        lv = ahead[(f, hull_extent(hull)[0].tobytes())]
        assert lv.keys() == own._levels[f].keys()
        for k, v in lv.items():
            mine = own._levels[f][k]
            assert np.array_equal(v, mine) and np.asarray(v).dtype == np.asarray(mine).dtype

    def counted(masks, cameras, centre, factors, cache=None):
        out = prepare_silhouettes(masks, cameras, centre, factors, cache=cache)
        calls.append(factors)
        return out

    calls = []
    monkeypatch.setattr(F, "prepare_silhouettes", counted)
    kw = dict(init=q0, surface=surface, masks=masks, cameras=cams, tracking_iters={2: 1, 1: 2})
    taken = LMFit(hull, rig, prepared=ahead, **kw)
    for f in (2, 1):
        assert all(taken._levels[f][k] is v for k, v in ahead[(f, hull_extent(hull)[0].tobytes())].items())
    assert calls == [(2, 1)] and len(ahead) == 3  # asked, found in the cache, nothing added
    while own.step():
        pass
    while taken.step():
        pass
    assert np.array_equal(own.result().pose, taken.result().pose)


def test_prepare_ahead_leaves_refused_masks_to_the_fit(scene):
    rig, surface, cams, masks, hull = scene
    empty = [m.copy() for m in masks]
    empty[2][:] = 0  # a camera without the hand: the fit's own error, not the read-ahead's
    cache = {"kept": 1}
    assert prepare_ahead(empty, cams, hull, (1,), cache) is cache and cache == {"kept": 1}
    assert prepare_ahead(masks[:3], cams, hull, (1,)) == {}  # one mask short


def test_hull_extent_and_inverse_match_numpy(scene):
    rig, surface, cams, masks, hull = scene
    centre, bounds = hull_extent(hull)
    np.testing.assert_allclose(centre, hull.centers().mean(axis=0), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(bounds, hull.bounds_mm())
    rng = np.random.default_rng(0)
    for _ in range(20):
        M = np.eye(4)
        M[:3, :3] = rng.normal(size=(3, 3)) + 2 * np.eye(3)
        M[:3, 3] = rng.normal(size=3) * 100
        np.testing.assert_allclose(inverse_transform(M), np.linalg.inv(M), rtol=1e-10, atol=1e-10)
    P = np.eye(4)
    P[3, 0] = 0.5  # not affine: the general inverse
    np.testing.assert_allclose(inverse_transform(P), np.linalg.inv(P))


def test_history_off_keeps_the_result_but_not_the_iterates(scene):
    rig, surface, cams, masks, hull = scene
    q0 = rig.zero_pose()
    q0[rig.dof_names.index("index.mp.flex")] = 10.0
    q0[rig.dof_names.index("global.tx")] = 1.0
    res = []
    for history in (True, False):
        job = LMFit(hull, rig, init=q0, surface=surface, masks=masks, cameras=cams, history=history)
        while job.step():
            pass
        res.append(job.result())
    full, last = res
    assert np.array_equal(full.pose, last.pose) and full.cost == last.cost and full.lost == last.lost
    assert len(full.history["angles"]) == full.iterations + 1 and len(last.history["angles"]) == 1
    assert np.array_equal(last.history["angles"][0], full.history["angles"][-1])
    assert last.history["outside"][0] == full.history["outside"][-1]
    assert last.outside_fraction == full.outside_fraction
