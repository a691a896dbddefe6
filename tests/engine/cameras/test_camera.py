"""Cameras: OpenCV projection (against cv2), cameras.json round trip, layouts, refusals."""

import json

import cv2
import numpy as np
import pytest

from engine.cameras.camera import line_directions, load_cameras, make_camera, make_layout, save_cameras
from engine.errors import CameraError


def _camera(dist=None):
    rng = np.random.default_rng(3)
    rvec = rng.normal(size=3) * 0.3
    R, _ = cv2.Rodrigues(rvec)
    K = [[800.0, 0, 319.5], [0, 780.0, 241.0], [0, 0, 1]]
    return make_camera("c1", 640, 480, K, R, [10.0, -20.0, 600.0], dist)


@pytest.mark.parametrize("dist", [None, [-0.2, 0.05, 0.001, -0.002, 0.01]])
def test_projection_matches_opencv(dist):
    cam = _camera(dist)
    pts = np.random.default_rng(4).uniform(-100, 100, size=(200, 3))
    mine = cam.project(pts)
    rvec, _ = cv2.Rodrigues(cam.R)
    ref, _ = cv2.projectPoints(pts, rvec, cam.t, cam.K, cam.dist)
    assert np.abs(mine - ref[:, 0]).max() < 1e-6


def test_points_behind_the_camera_project_to_nan():
    cam = _camera()
    behind = cam.center - 50.0 * cam.R[2]  # 50 mm behind, on the optical axis
    front = cam.center + 50.0 * cam.R[2]
    uv = cam.project(np.array([behind, front]))
    assert np.isnan(uv[0]).all()
    assert np.allclose(uv[1], cam.K[:2, 2])


def test_json_round_trip(tmp_path):
    cams = make_layout("sphere", 6, 450, 320, 240) + [_camera([0.1, 0, 0, 0, 0])]
    p = tmp_path / "cameras.json"
    save_cameras(p, cams)
    back = load_cameras(p)
    assert [c.name for c in back] == [c.name for c in cams]
    for a, b in zip(cams, back):
        for f in ("K", "R", "t", "dist"):
            assert np.array_equal(getattr(a, f), getattr(b, f))
        assert (a.width, a.height) == (b.width, b.height)
    assert json.loads(p.read_text())["units"] == "mm"


@pytest.mark.parametrize("kind", ["sphere", "ring"])
@pytest.mark.parametrize("count", [3, 4, 6, 8, 12])
def test_layouts_aim_at_the_target_and_have_no_opposing_pairs(kind, count):
    target = np.array([0.0, 95.0, 0.0])
    cams = make_layout(kind, count, 500.0, 640, 480, target=target)
    assert len({c.name for c in cams}) == count
    dirs = []
    for c in cams:
        assert np.linalg.norm(c.center - target) == pytest.approx(500.0)
        uv = c.project(target[None])[0]
        assert np.allclose(uv, [319.5, 239.5], atol=1e-6)  # target at the image centre
        dirs.append((c.center - target) / 500.0)
    dirs = np.array(dirs)
    dots = dirs @ dirs.T
    np.fill_diagonal(dots, 0)
    assert dots.min() > -0.99  # no two cameras opposite (within 8 deg)


#: Best known packings of n lines through the origin in R^3: the largest possible smallest angle
#: between two of them, degrees (Conway, Hardin and Sloane, "Packing lines, planes, etc.",
#: Experimental Mathematics 5, 1996; Sloane's table of Grassmannian packings G(3, 1)). Optimal
#: for n = 3 (an orthonormal basis), 4 (the cube's diagonals) and 6 (the icosahedron's), where
#: the Welch-Rankin bound below is met; for 5 and 7-12 the best known (7: the cube's axes and
#: diagonals, arccos(1/sqrt(3))). Checked here by a multistart SLSQP max-min solve, which
#: reproduced every entry to 1e-4 deg.
BEST_LINE_PACKING_DEG = {
    3: 90.0,
    4: 70.5288,
    5: 63.4349,
    6: 63.4349,
    7: 54.7356,
    8: 49.6399,
    9: 47.9821,
    10: 46.6746,
    11: 44.4031,
    12: 41.8820,
}
#: Share of the best packing's smallest angle a sphere layout must reach. line_directions
#: minimises a smooth repulsion energy, whose minimum is not the max-min packing: over 10 to 1000
#: iterations it reaches 0.855-0.989 of the best for n = 3..12 (0.887-0.989 at its default 300),
#: while its Fibonacci start alone reaches 0.63-0.82 and the best of 20,000 uniformly random
#: layouts 0.67-0.98 (median 0.20-0.41). 0.85 passes every converged repulsion and fails the
#: start without it.
MIN_SHARE_OF_BEST_PACKING = 0.85


def _smallest_line_angle_deg(d):
    ang = np.degrees(np.arccos(np.clip(np.abs(d @ d.T), 0, 1)))
    np.fill_diagonal(ang, 180)
    return float(ang.min())


def test_the_packing_table_respects_the_welch_rankin_bound():
    # n unit vectors in R^3 have max |d_i . d_j| >= sqrt((n - 3) / (3 (n - 1))): no packing beats it
    for n, best in BEST_LINE_PACKING_DEG.items():
        bound = np.degrees(np.arccos(np.sqrt((n - 3) / (3 * (n - 1)))))
        assert best <= bound + 1e-4, n
        if n in (3, 4, 6):
            assert best == pytest.approx(bound, abs=1e-4), n  # met: these are optimal
    axes_and_diagonals = np.vstack([np.eye(3), np.array([[1, 1, 1], [1, 1, -1], [1, -1, 1], [-1, 1, 1]])])
    axes_and_diagonals = axes_and_diagonals / np.linalg.norm(axes_and_diagonals, axis=1, keepdims=True)
    assert _smallest_line_angle_deg(axes_and_diagonals) == pytest.approx(BEST_LINE_PACKING_DEG[7], abs=1e-4)


@pytest.mark.parametrize("n", sorted(BEST_LINE_PACKING_DEG))
def test_sphere_lines_are_well_spread(n):
    d = line_directions(n)
    assert d.shape == (n, 3) and np.allclose(np.linalg.norm(d, axis=1), 1)
    got = _smallest_line_angle_deg(d)
    best = BEST_LINE_PACKING_DEG[n]
    assert got <= best + 1e-3, (n, got)  # above the best packing would mean a wrong table or metric
    assert got >= MIN_SHARE_OF_BEST_PACKING * best, (n, got, best)
    # far better than chance: above the 99.9th percentile of uniformly random layouts
    r = np.random.default_rng(n).normal(size=(4000, n, 3))
    r /= np.linalg.norm(r, axis=2, keepdims=True)
    c = np.abs(np.einsum("kij,klj->kil", r, r))
    c[:, np.arange(n), np.arange(n)] = 0
    random_deg = np.degrees(np.arccos(c.max(axis=(1, 2))))
    assert got > np.percentile(random_deg, 99.9), (n, got)


def _write(tmp_path, cams):
    p = tmp_path / "c.json"
    p.write_text(json.dumps({"units": "mm", "cameras": cams}))
    return p


def _good():
    return {
        "name": "a",
        "width": 64,
        "height": 48,
        "K": [[50, 0, 32], [0, 50, 24], [0, 0, 1]],
        "R": np.eye(3).tolist(),
        "t": [0, 0, 500],
        "dist": [0, 0, 0, 0, 0],
    }


@pytest.mark.parametrize(
    "change, message",
    [
        ({"K": [[float("nan"), 0, 32], [0, 50, 24], [0, 0, 1]]}, "K contains NaN"),
        ({"R": [[1, 0, 0], [0, 1, 0], [0, 0, float("nan")]]}, "R contains NaN"),
        ({"t": [0, float("nan"), 500]}, "t contains NaN"),
        ({"R": [[2, 0, 0], [0, 1, 0], [0, 0, 1]]}, "not a rotation"),
        ({"K": [[50, 1, 32], [0, 50, 24], [0, 0, 1]]}, "no skew"),
        ({"width": 0}, r"width must be an integer 1\.\.16384 px"),
        ({"width": 20000}, r"width must be an integer 1\.\.16384 px"),
        ({"width": 16000, "height": 16000}, "over 64 Mpx"),
        ({"name": ".."}, "not '.' or '..'"),
        ({"name": "."}, "not '.' or '..'"),
        ({"K": [[1e300, 0, 32], [0, 50, 24], [0, 0, 1]]}, r"focal lengths .* must be 1\.\.1e\+06 px"),
        ({"K": [[0.5, 0, 32], [0, 50, 24], [0, 0, 1]]}, "focal lengths"),
        ({"K": [[50, 0, 1e5], [0, 50, 24], [0, 0, 1]]}, "principal point"),
        ({"t": [0, 0, 2e6]}, "translation t is beyond"),
        ({"dist": [1001, 0, 0, 0, 0]}, "distortion .* out of range"),
        ({"dist": [0, 0, 1.5, 0, 0]}, "distortion .* out of range"),
        ({"t": [0, 0]}, r"t has shape \(2,\)"),
        ({"dist": [0.1, 0.2]}, "dist needs 4 or 5"),
        ({"name": "a/b"}, "name"),
        ({"focal_mm": 35}, "unknown field 'focal_mm'"),
        ({"lens": 35}, "lens must be 'pinhole' or 'fisheye'"),
    ],
)
def test_bad_cameras_are_refused(tmp_path, change, message):
    cam = _good()
    cam.update(change)
    with pytest.raises(CameraError, match=message):
        load_cameras(_write(tmp_path, [cam]))


def test_bad_camera_files(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        load_cameras(tmp_path / "none.json")
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(CameraError, match="not valid JSON"):
        load_cameras(tmp_path / "x.json")
    with pytest.raises(CameraError, match="duplicate camera name"):
        load_cameras(_write(tmp_path, [_good(), _good()]))
    with pytest.raises(CameraError, match="no cameras"):
        load_cameras(_write(tmp_path, []))
    with pytest.raises(CameraError, match="lacks K"):
        cam = _good()
        del cam["K"]
        load_cameras(_write(tmp_path, [cam]))
