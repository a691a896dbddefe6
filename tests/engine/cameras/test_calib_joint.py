"""The joint bundle adjustment of a calibration (engine/cameras/calib/sparse.py, joint.py), view
selection, the report and its warnings, and the refusal of bad boards and images.

Rigs: the benchmark's (engine/bench/calib_rig.py: 6 cameras of 1280x720 at 700 mm, barrel
distortion k1 -0.12..-0.02, k2 0.05, the 7x5 board of 30 mm squares in 30 poses) with the board's
corners projected and given Gaussian noise instead of rendered, which keeps these tests fast;
the CLI test renders the small 3-camera rig of test_calib.py.
"""

import json

import cv2
import numpy as np
import pytest

from engine.bench.calib import rig_errors
from engine.bench.calib_rig import board_poses, rig_cameras, synthetic_views
from engine.cameras import calib
from engine.cameras.calib import CalibrationError, Detection
from engine.cameras.calib.joint import TANGENTIAL_ALPHA, free_mask
from engine.cameras.calib.sparse import JointProblem, rodrigues, solve_joint
from engine.cameras.camera import make_camera
from engine.cli import main
from tests.engine.cameras.test_calib import MARGIN_MM, PX_PER_MM, synthetic_rig

#: Corner noise of the synthetic rigs, px (refined corners on real images: 0.05-0.2 px).
NOISE_PX = 0.15


@pytest.fixture(scope="module")
def board():
    return calib.make_board((7, 5), 30.0)


@pytest.fixture(scope="module")
def rig(board):
    cams = rig_cameras(6, seed=3)
    poses = board_poses(cams, board, seed=3)
    dets, sizes = synthetic_views(board, cams, poses, noise_px=NOISE_PX, seed=3)
    return cams, poses, dets, sizes


@pytest.fixture(scope="module")
def joint(board, rig):
    cams, _, dets, sizes = rig
    return calib.calibrate(dets, sizes, board)


# -- the solver against its dense twin ----------------------------------------------------------


def small_problem(anchor="view", seed=0):
    """2 cameras, 3 board poses, 12 corners each, random residuals (not a solved state)."""
    rng = np.random.default_rng(seed)
    obj = np.column_stack([rng.uniform(-90, 90, 12), rng.uniform(-60, 60, 12), np.zeros(12)])
    intr = np.array(
        [[1000, 1010, 640, 360, -0.1, 0.05, 1e-3, -1e-3, 0.01], [900, 905, 630, 350, -0.05, 0.02, 0, 0, 0]],
        float,
    )
    Rc, tc = rodrigues(rng.normal(0, 0.1, (2, 3))), np.array([[0, 0, 700], [10, 5, 650.0]])
    Rv, tv = rodrigues(rng.normal(0, 0.3, (3, 3))), rng.normal(0, 30, (3, 3))
    obs = {(c, v): (obj, rng.uniform(300, 900, (12, 2))) for c in "ab" for v in "012"}
    free = {c: np.ones(15, bool) for c in "ab"}
    if anchor == "camera":
        free["a"][9:] = False
    pr = JointProblem(list("ab"), list("012"), obs, free, fixed_view="0" if anchor == "view" else None)
    return pr, (intr, Rc, tc, Rv, tv)


def dense_jacobian(pr, params, nc=2, nv=3):
    """Central differences of the residuals in the solver's step coordinates, (2 P m, 15 nc + 6 nv)."""
    cols = []
    for block, n, size in (("c", nc, 15), ("v", nv, 6)):
        for a in range(n):
            for j in range(size):
                dc, dv = np.zeros((nc, 15)), np.zeros((nv, 6))
                h = 1e-6 * max(1.0, abs(params[0][a, j])) if block == "c" and j < 9 else 1e-7
                (dc if block == "c" else dv)[a, j] = h
                plus = pr.project(pr.apply(params, dc, dv)).ravel()
                minus = pr.project(pr.apply(params, -dc, -dv)).ravel()
                mask = pr.cam_mask[a, j] if block == "c" else pr.view_mask[a, j]
                cols.append((plus - minus) / (2 * h) * mask)
    return np.array(cols).T


@pytest.mark.parametrize("anchor", ["view", "camera"])
def test_schur_step_equals_dense_solve(anchor):
    pr, params = small_problem(anchor)
    J = dense_jacobian(pr, params)
    res, Jc, Jv = pr.project(params, jacobians=True)
    # the analytic Jacobian, assembled densely, against the differences
    Ja = np.zeros_like(J)
    for p in range(len(pr.keys)):
        rows = slice(p * 24, (p + 1) * 24)
        a, b = pr.pair_cam[p], pr.pair_view[p]
        Ja[rows, a * 15 : (a + 1) * 15] = Jc[p].reshape(24, 15)
        Ja[rows, 30 + b * 6 : 30 + (b + 1) * 6] = Jv[p].reshape(24, 6)
    assert np.abs(Ja - J).max() < 1e-5 * np.abs(J).max()
    # the same damped normal equations, assembled and solved densely (fixed parameters: identity)
    w = np.repeat(pr.weights(res)[0].ravel(), 2)
    H, g = Ja.T @ (w[:, None] * Ja), Ja.T @ (w * res.ravel())
    lam = 1e-3
    d = np.diag(H)
    delta = np.linalg.solve(H + np.diag(lam * d + np.where(d > 0, 1e-12 * (1 + d), 1.0)), -g)
    dc, dv = pr.schur_step(pr.normal_equations(params), lam)
    step = np.concatenate([dc.ravel(), dv.ravel()])
    assert np.abs(step - delta).max() < 1e-7 * np.abs(delta).max()
    fixed = np.concatenate([pr.cam_mask.ravel(), pr.view_mask.ravel()]) == 0
    assert fixed.sum() == 6 and np.all(step[fixed] == 0)  # the gauge: 6 parameters held


# -- accuracy against the truth ------------------------------------------------------------------


def test_joint_solve_beats_per_camera_calibration_on_a_distorted_rig(board, rig, joint):
    cams, _, dets, sizes = rig
    assert all(c.dist[0] < -0.01 and c.dist[1] == 0.05 for c in cams)  # barrel distortion
    alone = calib.calibrate(dets, sizes, board, method="init", init_views=None)
    e_alone, e_joint = rig_errors(cams, alone.cameras), rig_errors(cams, joint.cameras)
    worst_alone, worst_joint = e_alone.max(axis=0), e_joint.max(axis=0)
    # focal %, principal point % of width, centre mm, rotation deg (worst camera), measured
    # (seed 3): per camera 0.44, 0.38, 1.90 mm, 0.32 deg; joint 0.075, 0.24, 0.39 mm, 0.22 deg
    # (the rotation follows the principal point: 3 px off at f = 1100 px turn a camera 0.16 deg)
    assert np.all(worst_joint < 0.8 * worst_alone), (worst_alone, worst_joint)
    assert np.all(worst_joint[[0, 2]] < 0.25 * worst_alone[[0, 2]]), (worst_alone, worst_joint)
    assert np.all(worst_joint < [0.15, 0.35, 0.6, 0.3]), worst_joint
    assert joint.method == "joint" and 2 <= joint.iterations < 100
    # the joint solve also beats the old default (dense, intrinsics fixed per camera)
    old = calib.calibrate(dets, sizes, board, method="dense", refine_intrinsics=False)
    assert np.all(worst_joint[[0, 2, 3]] < rig_errors(cams, old.cameras).max(axis=0)[[0, 2, 3]])


def test_no_distortion_keeps_distortion_zero(board):
    cams = rig_cameras(4, distortion=False, seed=5)
    dets, sizes = synthetic_views(board, cams, board_poses(cams, board, seed=5), noise_px=NOISE_PX, seed=5)
    res = calib.calibrate(dets, sizes, board, zero_distortion=True)
    assert all(np.all(c.dist == 0) for c in res.cameras)
    # measured (seed 5, 4 cameras): 0.12 %, 0.12 % of the width, 0.84 mm, 0.09 deg
    assert np.all(rig_errors(cams, res.cameras).max(axis=0) < [0.2, 0.2, 1.2, 0.15])


def test_no_tangential_holds_p1_p2_and_frees_the_principal_point(board, rig, joint):
    cams, _, dets, sizes = rig
    res = calib.calibrate(dets, sizes, board, fix_tangential=True)
    free = calib.calibrate(dets, sizes, board, tangential_alpha=None)
    assert all(np.all(c.dist[2:] == 0) for c in res.cameras) and all(c.dist[2] != 0 for c in free.cameras)
    assert all(not r.tangential["kept"] and np.isnan(r.tangential["statistic"]) for r in res.reports)
    # the truth has no tangential distortion: without p1, p2 to trade against, the principal
    # point and so the rotations come out better (measured seed 3: 0.24 -> 0.05 %, 0.22 -> 0.03 deg)
    e_free, e_fixed = rig_errors(cams, free.cameras).max(0), rig_errors(cams, res.cameras).max(0)
    assert e_fixed[1] < 0.5 * e_free[1] and e_fixed[3] < 0.5 * e_free[3], (e_free, e_fixed)
    # the default finds that alone: no camera's p1, p2 are significant, the solve holds them at
    # 0 and ends where --no-tangential does
    assert all(not r.tangential["kept"] for r in joint.reports), [r.tangential for r in joint.reports]
    assert all(np.all(c.dist[2:] == 0) for c in joint.cameras)
    for a, b in zip(joint.cameras, res.cameras):
        assert np.allclose(a.K, b.K, atol=1e-3) and np.allclose(a.R, b.R, atol=1e-8)


#: Decentred lenses (p1, p2) of two of the mixed rig's cameras: 1.5-2.5 px at the image corners.
DECENTRED = {"cam02": (2e-3, -1.5e-3), "cam05": (-1.5e-3, -2e-3)}


def test_lens_model_per_camera_keeps_real_tangential_terms_only(board):
    """The benchmark's barrel rig with two decentred lenses: those two keep p1, p2 (and recover
    them), the four radial ones drop them, and dropping them beats keeping them everywhere."""
    base = rig_cameras(6, seed=1)
    cams = [
        make_camera(
            c.name, c.width, c.height, c.K, c.R, c.t, (*c.dist[:2], *DECENTRED.get(c.name, (0, 0)), 0)
        )
        for c in base
    ]
    dets, sizes = synthetic_views(board, cams, board_poses(cams, board, seed=1), noise_px=NOISE_PX, seed=1)
    res = calib.calibrate(dets, sizes, board)
    free = calib.calibrate(dets, sizes, board, tangential_alpha=None)
    limit = -2 * np.log(TANGENTIAL_ALPHA)
    radial = [i for i, c in enumerate(cams) if c.name not in DECENTRED]
    for i, (true, est, rep) in enumerate(zip(cams, res.cameras, res.reports)):
        z, kept = rep.tangential["statistic"], rep.tangential["kept"]
        if i in radial:
            # measured (6-camera rigs of seeds 0-6, 24 radial cameras): z 0.1-6.9
            assert z < limit and not kept and np.all(est.dist[2:4] == 0), (true.name, z)
        else:
            # measured (seeds 0-6): z 31-192 (here 159 and 50), |p - truth| up to 1.0e-3
            # (typically 3e-4)
            assert z > 1.5 * limit and kept, (true.name, z)
            assert np.abs(est.dist[2:4] - true.dist[2:4]).max() < 6e-4, (true.dist, est.dist)
            assert np.all(np.sign(est.dist[2:4]) == np.sign(true.dist[2:4]))
    # the radial cameras' rotations: measured (seeds 0-6) worst 0.017-0.056 deg here against
    # 0.10-0.16 deg with p1, p2 free everywhere
    rot, rot_free = rig_errors(cams, res.cameras)[radial, 3], rig_errors(cams, free.cameras)[radial, 3]
    assert rot.max() < 0.6 * rot_free.max() and rot.max() < 0.08, (rot, rot_free)
    assert "p1, p2 not significant, held at 0: cam01, cam03, cam04, cam06" in calib.format_report(res)
    out = json.loads(json.dumps(res.to_dict()))["cameras"]
    assert [c["tangential"]["kept"] for c in out] == [c.name in DECENTRED for c in cams]


def test_tangential_statistic_is_the_cost_of_dropping_p1_p2(board):
    """The Wald statistic of a camera's p1, p2 against the likelihood ratio it approximates:
    the rise of the squares when p1 = p2 = 0 is imposed and everything else re-solved, over
    the squares per degree of freedom (least squares here: a Cauchy scale far above the noise)."""
    cams = rig_cameras(4, seed=2)
    cams[1] = make_camera(
        *(getattr(cams[1], k) for k in ("name", "width", "height", "K", "R", "t")),
        (-0.05, 0.05, *DECENTRED["cam02"], 0),
    )
    poses = board_poses(cams, board, seed=2)
    dets, _ = synthetic_views(board, cams, poses, noise_px=NOISE_PX, seed=2)
    obj = board.object_points()
    names = [c.name for c in cams]
    views = sorted({v for d in dets.values() for v in d})
    obs = {(c, v): (obj[d.ids], d.corners) for c in names for v, d in dets[c].items()}
    free = {c: free_mask(pose=c != "cam01") for c in names}
    pr = JointProblem(names, views, obs, free, loss_px=1e6)
    start = (
        np.array([[c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2], *c.dist] for c in cams]),
        np.array([c.R for c in cams]),
        np.array([c.t for c in cams]),
        np.array([poses[int(v)][0] for v in views]),
        np.array([poses[int(v)][1] for v in views]),
    )
    params, _ = solve_joint(pr, start)
    z = pr.tangential_statistics(params)
    res = pr.project(params)
    s2 = np.sum(res**2) / (2 * pr.valid.sum() - pr.cam_mask.sum() - pr.view_mask.sum())
    for a in range(len(cams)):
        held = {c: m.copy() for c, m in free.items()}
        held[names[a]][[6, 7]] = False
        pr0 = JointProblem(names, views, obs, held, loss_px=1e6)
        p0 = (params[0].copy(), *params[1:])
        p0[0][a, 6:8] = 0.0
        p0, _ = solve_joint(pr0, p0)
        ratio = (pr0.cost(p0) - pr.cost(params)) / s2
        assert z[a] == pytest.approx(ratio, rel=0.02, abs=0.05), (a, z[a], ratio)
    # the decentred lens stands out (measured: 19.4 against 1.2-2.0; a rig of 4 cameras
    # seeing 30 board poses, fewer views each than the 6-camera rig above)
    assert z[1] > 5 * max(z[0], z[2], z[3]), z
    assert np.isnan(pr0.tangential_statistics(p0)[-1])  # held: no statistic


def test_gauge_world_camera_or_board_same_rig(board, rig, joint):
    cams, _, dets, sizes = rig
    by_cam = calib.calibrate(dets, sizes, board, world="camera:cam02")
    assert np.allclose(by_cam.cameras[1].R, np.eye(3), atol=1e-12) and np.allclose(by_cam.cameras[1].t, 0)
    view = joint.world.split(":")[1]
    assert np.allclose(joint.board_poses[view][0], np.eye(3)) and np.allclose(joint.board_poses[view][1], 0)
    # the same optimum in another gauge: moved into cam02's frame, the board-world rig is the
    # camera-world rig (the solve is gauge-invariant, so both converge to one answer)
    back = calib.change_world(joint.cameras, joint.cameras[1].R.T, joint.cameras[1].center)
    assert len(back) == len(cams)
    for a, b in zip(back, by_cam.cameras):
        assert np.allclose(a.R, b.R, atol=1e-7) and np.allclose(a.t, b.t, atol=1e-4)
        assert np.allclose(a.K, b.K, atol=1e-4) and np.allclose(a.dist, b.dist, atol=1e-8)


# -- the robust loss and the warnings ------------------------------------------------------------


def shared_view(dets, cam):
    """A view of ``cam`` that two other cameras see too."""
    return next(v for v in sorted(dets[cam]) if sum(v in dets[c] for c in dets) >= 3)


def test_outlier_view_is_down_weighted_and_warned(board, rig, joint):
    cams, _, dets, sizes = rig
    view = shared_view(dets, "cam02")
    d = dets["cam02"][view]
    moved = {**dets, "cam02": {**dets["cam02"], view: Detection(d.ids, d.corners + [4.0, -3.0])}}
    res = calib.calibrate(moved, sizes, board)
    rep = res.reports[1].quality
    assert rep["outlier_views"] == [view]
    assert rep["view_weight"][view] < 0.05 < 0.8 < min(w for v, w in rep["view_weight"].items() if v != view)
    outl = [w for w in res.warnings if w["kind"] == "outliers"]
    assert len(outl) == 1 and outl[0]["camera"] == "cam02" and view in outl[0]["message"]
    # down-weighted: the rig stays as good as without the bad view; least squares would not
    plain = calib.calibrate(moved, sizes, board, loss_px=1e6)
    e_clean, e_rob = rig_errors(cams, joint.cameras).max(0), rig_errors(cams, res.cameras).max(0)
    e_plain = rig_errors(cams, plain.cameras).max(0)
    assert np.all(e_rob < 1.3 * e_clean + [0.01, 0.01, 0.05, 0.005]), (e_clean, e_rob)
    assert e_plain[2] > 1.5 * e_rob[2] and e_plain[3] > 1.5 * e_rob[3], (e_plain, e_rob)


def test_report_contents_on_a_good_rig(board, rig, joint):
    cams, poses, dets, sizes = rig
    assert joint.warnings == []
    obj = board.object_points()
    for rep, cam in zip(joint.reports, joint.cameras):
        q = rep.quality
        # the percentiles of the errors recomputed from the result's cameras and board poses
        errs = []
        for v in q["view_rms_px"]:
            R, t = joint.board_poses[v]
            d = dets[cam.name][v]
            errs.append(np.linalg.norm(cam.project(obj[d.ids] @ R.T + t) - d.corners, axis=1))
        e = np.concatenate(errs)
        assert q["percentiles_px"]["p50"] == pytest.approx(np.percentile(e, 50), rel=1e-6)
        assert q["percentiles_px"]["p95"] == pytest.approx(np.percentile(e, 95), rel=1e-6)
        assert rep.joint_rms_px == pytest.approx(np.sqrt(np.mean(e**2)), rel=1e-6)
        assert rep.joint_rms_px == pytest.approx(NOISE_PX * np.sqrt(2), rel=0.25)  # 2-D noise
        p = [q["percentiles_px"][k] for k in ("p50", "p90", "p95", "p99", "max")]
        assert p == sorted(p)
        assert q["heat"].sum() == len(e) == rep.corners and q["heat"].shape == (9, 16)
        # the tilts seen, against the truth's board poses
        true_tilts = []
        for v in q["view_rms_px"]:
            n = cams[[c.name for c in cams].index(cam.name)].R @ poses[int(v)][0][:, 2]
            true_tilts.append(np.degrees(np.arccos(abs(n[2]))))
        assert q["tilt_deg"][0] == pytest.approx(min(true_tilts), abs=0.5)
        assert q["tilt_deg"][2] == pytest.approx(max(true_tilts), abs=0.5)
    out = json.loads(json.dumps(joint.to_dict()))  # JSON-clean
    assert {"percentiles_px", "heat_map", "board_tilt_deg", "shared_views", "outlier_views"} <= set(
        out["cameras"][0]
    )


def test_warnings_fire_on_a_rig_built_for_them(board, rig):
    cams, _, dets, sizes = rig
    cut = {c: dict(v) for c, v in dets.items()}
    # cam01 sees the board only near its image centre: corners within 25 % of the half-diagonal
    c1 = cams[0]
    centre, far = c1.K[:2, 2], np.hypot(640, 360)
    for v, d in list(cut["cam01"].items()):
        keep = np.linalg.norm(d.corners - centre, axis=1) < 0.25 * far
        if keep.sum() >= 8:
            cut["cam01"][v] = Detection(d.ids[keep], d.corners[keep])
        else:
            del cut["cam01"][v]
    # cam04 shares only 2 of its views: the other cameras lose the rest of its views
    mine = sorted(cut["cam04"])
    shared = [v for v in mine if any(v in cut[c] for c in cut if c != "cam04")]
    for v in shared[2:]:
        for c in cut:
            if c != "cam04":
                cut[c].pop(v, None)
    res = calib.calibrate(cut, sizes, board)
    kinds = {(w["camera"], w["kind"]) for w in res.warnings}
    assert kinds == {("cam01", "distortion"), ("cam04", "link")}, res.warnings
    assert res.reports[0].quality["reach"] < 0.3 and res.reports[3].quality["shared_views"] == 2
    assert "cam04" in calib.format_report(res) and "only 2 shared views" in calib.format_report(res)


# -- view selection ------------------------------------------------------------------------------


def test_view_selection_covers_the_image_and_angles(board):
    cams = rig_cameras(3, seed=2)
    dets, sizes = synthetic_views(board, cams, board_poses(cams, board, count=300, seed=2), seed=2)
    obj = board.object_points()
    chosen = calib.select_views(dets, sizes, obj, 20)
    rng = np.random.default_rng(0)
    for c in cams:
        got = chosen[c.name]
        assert len(got) == 20 and set(got) <= set(dets[c.name])

        # more of the image grid and more angle bins than 20 views drawn at random (median of 20 draws)
        def cover(views, c=c):
            cells = np.unique(
                np.concatenate([calib.select.cell_index(dets[c.name][v].corners, SIZE_HD) for v in views])
            )
            bins = {
                calib.select.angle_bin(
                    calib.select.board_normal(obj[dets[c.name][v].ids], dets[c.name][v].corners, SIZE_HD)
                )
                for v in views
            }
            return len(cells), len(bins)

        rand = np.array([cover(rng.choice(sorted(dets[c.name]), 20, replace=False)) for _ in range(20)])
        cells, bins = cover(got)
        assert cells >= np.median(rand[:, 0]) and bins > np.median(rand[:, 1]), (cells, bins, rand.mean(0))
    assert calib.select_views(dets, sizes, obj, None) == {c: sorted(v) for c, v in dets.items()}


SIZE_HD = (1280, 720)


# -- refusals ------------------------------------------------------------------------------------


def test_refuses_bad_settings(board, rig):
    _, _, dets, sizes = rig
    for kw, match in (
        ({"max_views": 2}, "max_views \\(2\\) must be at least min_views"),
        ({"init_views": 0}, "init_views must be a positive integer or None"),
        ({"method": "magic"}, "method must be one of joint, dense, init"),
        ({"loss_px": -1.0}, "loss scale must be a positive"),
        ({"tangential_alpha": 1.5}, "significance level must be between 0 and 1"),
        ({"tangential_alpha": 0}, "significance level must be between 0 and 1"),
    ):
        with pytest.raises(CalibrationError, match=match):
            calib.calibrate(dets, sizes, board, **kw)


def test_refuses_corners_on_one_line(board, rig):
    _, _, dets, sizes = rig
    line = {v: Detection(d.ids[d.ids < 6], d.corners[d.ids < 6]) for v, d in dets["cam03"].items()}
    assert all(len(d.ids) >= 6 for d in line.values())  # enough corners, but one row of the board
    with pytest.raises(CalibrationError, match="camera 'cam03'.*all on one line"):
        calib.calibrate({**dets, "cam03": line}, sizes, board)


@pytest.fixture(scope="module")
def small_rig(board):
    tex = cv2.GaussianBlur(calib.board_image(board, PX_PER_MM, MARGIN_MM), (0, 0), 3.0)
    return synthetic_rig(board, tex, seed=4)


def write_images(folder, images):
    for cam, views in images.items():
        (folder / cam).mkdir(parents=True, exist_ok=True)
        for view, img in views.items():
            cv2.imwrite(str(folder / cam / f"{view}.png"), img)


def run(tmp_path, *extra, board_json=None):
    return main(
        [
            "calib",
            "run",
            "--images",
            str(tmp_path / "imgs"),
            "--board",
            str(board_json or tmp_path / "board.json"),
        ]
        + ["--out", str(tmp_path / "cameras.json"), *extra]
    )


def test_refuses_bad_boards_and_images(tmp_path, board, small_rig, capsys):
    _, _, _, images = small_rig
    write_images(tmp_path / "imgs", images)
    # a board of another dictionary than the printed one: no corner found, one line, exit 2
    calib.write_board(tmp_path / "other.png", calib.make_board((7, 5), 30.0, dictionary="DICT_5X5_50"))
    assert run(tmp_path, board_json=tmp_path / "other.json") == 2
    err = capsys.readouterr().err
    assert "the board was not found in any of its" in err and "--board matches the printed board" in err
    assert err.count("\n") == 1 and not (tmp_path / "cameras.json").exists()
    calib.write_board(tmp_path / "board.png", board)
    # an image that is not one
    (tmp_path / "imgs" / "cam02" / "zzz.png").write_bytes(b"not a png")
    assert run(tmp_path) == 2
    assert "zzz.png is not a readable image" in capsys.readouterr().err
    (tmp_path / "imgs" / "cam02" / "zzz.png").unlink()
    # an image of another size among a camera's views
    cv2.imwrite(str(tmp_path / "imgs" / "cam03" / "zzz.png"), np.zeros((100, 100), np.uint8))
    assert run(tmp_path) == 2
    assert "camera 'cam03': view zzz is 100x100 but earlier views are 320x240" in capsys.readouterr().err
    (tmp_path / "imgs" / "cam03" / "zzz.png").unlink()
    for bad, match in ((["--max-views", "-1"], "--max-views must be 0"), (["--loss-px", "0"], "loss scale")):
        assert run(tmp_path, *bad) == 2
        assert match in capsys.readouterr().err
    assert not (tmp_path / "cameras.json").exists()


def test_cli_report_folder_and_progress(tmp_path, board, small_rig, capsys):
    cams, _, _, images = small_rig
    write_images(tmp_path / "imgs", images)
    calib.write_board(tmp_path / "board.png", board)
    assert run(tmp_path, "--world", "camera:cam01", "--report", str(tmp_path / "rep")) == 0
    out, err = capsys.readouterr()
    assert err == ""  # no bars when stderr is not a terminal
    rep = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert rep["method"] == "joint" and len(rep["cameras"]) == 3
    for c in cams:
        png = cv2.imread(str(tmp_path / "rep" / f"{c.name}.png"))
        assert png is not None and png.shape[1] > 2 * png.shape[0] > 400  # three panels side by side
    # the callbacks behind the bars
    seen = []
    dets, sizes = calib.detect_folder(tmp_path / "imgs", board, progress=lambda d, n: seen.append((d, n)))
    total = sum(len(v) for v in images.values())
    assert seen[-1] == (total, total) and [d for d, _ in seen] == list(range(1, total + 1))
    stages = []
    calib.calibrate(dets, sizes, board, progress=lambda s, d, n: stages.append((s, d, n)))
    assert [s for s in stages if s[0] == "intrinsics"] == [("intrinsics", k, 3) for k in (1, 2, 3)]
    assert stages[-1] == ("done", 1, 1) and max(d for s, d, _ in stages if s == "joint") >= 2


# -- the benchmark -------------------------------------------------------------------------------


def test_bench_rig_errors_are_after_a_rigid_alignment():
    cams = rig_cameras(4, seed=1)
    R = rodrigues(np.array([[0.2, -0.4, 0.3]]))[0]
    moved = calib.change_world(cams, R, np.array([50.0, -20.0, 300.0]))
    assert np.abs(rig_errors(cams, moved)).max() < 1e-9  # a rigid motion of the whole rig is free
    c = moved[2]
    K = c.K.copy()
    K[0, 0] *= 1.01
    K[0, 2] += 12.8
    off = [*moved[:2], type(c)(c.name, c.width, c.height, K, c.R, c.t + [0, 0, 2.0], c.dist), moved[3]]
    e = rig_errors(cams, off)
    assert e[2, 0] == pytest.approx(1.0) and e[2, 1] == pytest.approx(1.0)  # 12.8 px of 1280
    assert 0 < e[:, 2].max() < 2.0 and e[:, 3].max() < 1e-9  # the moved centre, shared by the fit


def test_bench_calib_scale_table(monkeypatch, capsys):
    from engine.bench import calib as bench_calib

    full = bench_calib.scale_rows
    monkeypatch.setattr(bench_calib, "scale_rows", lambda seed=0: full(n_views=150, small=40, seed=seed))
    assert main(["bench", "calib", "--part", "scale"]) == 0
    out = capsys.readouterr().out
    table = out[out.index("run  ") :].splitlines()[1:]  # the table, after the progress lines
    assert [line.split()[0] for line in table] == ["default:", "every", "of", "sparse", "old", "ratio"]
    assert all(float(line.split()[-1].rstrip("x")) > 0 for line in table)  # CPU seconds, the ratio


def test_joint_step_does_not_depend_on_the_blas_thread_count():
    """LAPACK through a threaded BLAS rounds differently with the thread count; the solve's own
    Cholesky factorisations do not (the step of one small problem, bit for bit, 1 and 2 threads)."""
    import os
    import subprocess
    import sys

    from tests.helpers import ROOT

    code = (
        "import hashlib, numpy as np; import tests.engine.cameras.test_calib_joint as T; "
        "pr, p = T.small_problem(); dc, dv = pr.schur_step(pr.normal_equations(p), 1e-3); "
        "print(hashlib.sha1(dc.tobytes() + dv.tobytes()).hexdigest())"
    )
    out = set()
    for n in ("1", "2"):
        env = {**os.environ, "OPENBLAS_NUM_THREADS": n, "OMP_NUM_THREADS": n, "MKL_NUM_THREADS": n}
        r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr[-2000:]
        out.add(r.stdout.strip())
    assert len(out) == 1
