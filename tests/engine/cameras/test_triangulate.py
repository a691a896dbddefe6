"""Triangulation: exact pixels give the exact point (with and without lens distortion), a wrong
view is rejected by its reprojection error, weights and missing views behave."""

import numpy as np
import pytest

from engine.cameras.camera import make_camera, make_layout
from engine.cameras.projection import distort_points
from engine.cameras.triangulate import THRESHOLD_PX, dlt, triangulate, undistort_normalised
from engine.errors import HandHullError


@pytest.fixture(scope="module")
def cams():
    return make_layout("sphere", 8, 500.0, 640, 480)


def _distorted(cams):
    d = np.array([-0.12, 0.05, 0.001, -0.0015, -0.01])
    return [
        make_camera(c.name, c.width, c.height, c.K, c.R, c.t, d * (1 + 0.1 * k)) for k, c in enumerate(cams)
    ]


def _points(n=30, seed=0):
    rng = np.random.default_rng(seed)
    return np.array([0.0, 95.0, 0.0]) + rng.uniform(-90, 90, (n, 3))


@pytest.mark.parametrize("distorted", [False, True])
def test_exact_pixels_give_the_exact_point(cams, distorted):
    cams = _distorted(cams) if distorted else cams
    for X in _points():
        uv = np.array([c.project(X[None])[0] for c in cams])
        got, inl, err = triangulate(uv, cams)
        assert np.allclose(got, X, atol=1e-6), (got, X)
        assert inl.all() and err.max() < 1e-6
        # any two views suffice
        got2, inl2, _ = triangulate(uv[[2, 5]], [cams[2], cams[5]])
        assert np.allclose(got2, X, atol=1e-6) and inl2.all()


def test_undistortion_inverts_the_distortion(cams):
    cam = _distorted(cams)[3]
    rng = np.random.default_rng(1)
    xn = rng.uniform(-0.35, 0.35, (50, 2))
    xd, yd = distort_points(xn[:, 0], xn[:, 1], cam.dist)
    uv = np.column_stack([cam.K[0, 0] * xd + cam.K[0, 2], cam.K[1, 1] * yd + cam.K[1, 2]])
    assert np.allclose(undistort_normalised(uv, cam), xn, atol=1e-10)


def test_a_wrong_view_is_rejected(cams):
    rng = np.random.default_rng(2)
    for X in _points(10, seed=3):
        uv = np.array([c.project(X[None])[0] for c in cams])
        noisy = uv + rng.normal(0, 1.0, uv.shape)  # a detector's pixel noise
        bad = rng.choice(8, 2, replace=False)
        noisy[bad] += rng.choice([-1, 1], (2, 2)) * rng.uniform(40, 80, (2, 2))  # two wrong fingers
        got, inl, err = triangulate(noisy, cams)
        assert not inl[bad].any() and inl.sum() == 6
        assert np.linalg.norm(got - X) < 1.5  # mm: pixel noise only
        assert (err[bad] > THRESHOLD_PX).all()
        # without the rejection the wrong views pull the point away
        assert np.linalg.norm(dlt(_normalised(noisy, cams), cams) - X) > 2 * np.linalg.norm(got - X)


def _normalised(uv, cams):
    return np.array([undistort_normalised(p, c)[0] for p, c in zip(uv, cams)])


def test_weights_and_missing_views(cams):
    X = _points(1, seed=4)[0]
    uv = np.array([c.project(X[None])[0] for c in cams])
    wrong = uv.copy()
    wrong[0] += 5.0  # within the threshold: an inlier, but given no weight
    w = np.ones(8)
    w[0] = 0.0
    got, inl, _ = triangulate(wrong, cams, w)
    assert np.allclose(got, X, atol=1e-6) and not inl[0]
    # weighted: a down-weighted view moves the point less than an equally weighted one
    w_low = np.ones(8)
    w_low[0] = 0.05
    d_low = np.linalg.norm(triangulate(wrong, cams, w_low)[0] - X)
    d_one = np.linalg.norm(triangulate(wrong, cams)[0] - X)
    assert 0 < d_low < d_one
    # NaN pixels are missing views; fewer than two views give no point
    gone = uv.copy()
    gone[1:] = np.nan
    got, inl, err = triangulate(gone, cams)
    assert np.isnan(got).all() and not inl.any() and np.isinf(err).all()
    gone[4] = uv[4]
    got, inl, _ = triangulate(gone, cams)
    assert np.allclose(got, X, atol=1e-6) and inl.sum() == 2 and inl[0] and inl[4]


def test_bad_input_is_refused(cams):
    uv = np.zeros((8, 2))
    with pytest.raises(HandHullError, match=r"\(8, 2\)"):
        triangulate(uv[:5], cams)
    with pytest.raises(HandHullError, match="weights"):
        triangulate(uv, cams, weights=-np.ones(8))
    with pytest.raises(HandHullError, match="threshold"):
        triangulate(uv, cams, threshold_px=0.0)
