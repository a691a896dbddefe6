"""The two-sided LM solver (engine/solvers/lm): Jacobians, accuracy against the torque fit, limits,
determinism, hand size, refusals."""

import numba
import numpy as np
import pytest

from engine.bench.accuracy import tracking_init
from engine.cameras.camera import make_layout
from engine.errors import HandHullError
from engine.model.kinematics import forward_nb
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_keypoints
from engine.solvers import fit, make_fit, run_to_end
from engine.solvers.lm.fit import LMFit
from engine.synth.poses import make_pose
from engine.synth.raster import simulate
from engine.voxels.carve import carve

RIG = load_rig()
SURF = build_surface(RIG)
CAMS = make_layout("sphere", 8, 500.0, 640, 480)
FINGER = RIG.dof_link != 0


def _scene(cls, index, level=7, rig=RIG, surf=SURF, seed=0):
    q = make_pose(rig, cls, index, seed=seed, surface=surf)
    masks = simulate(rig, q, CAMS, surf)
    return q, masks, carve(masks, CAMS, level=level)


#: Columns checked: the 6 global ones, one DOF of every kind of finger joint, the scale if any.
FD_COLUMNS = [0, 1, 2, 3, 4, 5] + [
    RIG.dof_index(n)
    for n in (
        "thumb.cm.flex",
        "thumb.cm.abd",
        "thumb.mp.abd",
        "index.mp.flex",
        "index.mp.abd",
        "middle.pip.flex",
        "ring.cm.flex",
        "little.dip.flex",
    )
]


def _fd_check(job, q, s=1.0, factor=1, h=1e-4):
    """Analytic columns against central differences, rows matched by what they measure."""
    r0, _, J, ids = job.residuals(q, s, factor=factor)
    key0 = {tuple(i): n for n, i in enumerate(ids)}
    bad = total = 0
    for k in FD_COLUMNS + list(range(RIG.n_dofs, job.P)):
        d = np.zeros(job.P)
        d[k] = h
        qp, sp = job.apply_step(q, s, d)
        qm, sm = job.apply_step(q, s, -d)
        if k < RIG.n_dofs and FINGER[k] and (qp[k] - qm[k]) < 1.5 * h:
            continue  # on a limit: the clamped step is one-sided
        rp, _, _, ip = job.residuals(qp, sp, factor=factor)
        rm, _, _, im = job.residuals(qm, sm, factor=factor)
        kp = {tuple(i): n for n, i in enumerate(ip)}
        km = {tuple(i): n for n, i in enumerate(im)}
        for key, n in key0.items():
            if key in kp and key in km:
                fd = (rp[kp[key]] - rm[km[key]]) / (2 * h)
                total += 1
                bad += abs(fd - J[n, k]) > 1e-3 * (1.0 + abs(J[n, k]))
    return bad, total


@pytest.mark.parametrize("cls,index", [("random", 0), ("pinch", 1)])
def test_silhouette_jacobian_matches_finite_differences(cls, index):
    q, masks, hull = _scene(cls, index, level=6)
    job = LMFit(hull, RIG, init=q, surface=SURF, masks=masks, cameras=CAMS, estimate_scale=True)
    bad, total = _fd_check(job, q, s=1.02, factor=2)
    assert total > 3000
    assert bad <= 0.005 * total  # bilinear kinks of the distance field at pixel edges only


def test_hull_jacobian_matches_finite_differences():
    q, _, hull = _scene("random", 2, level=7)
    job = LMFit(hull, RIG, init=q, surface=SURF)
    assert job.mode == "hull"
    bad, total = _fd_check(job, q)
    assert total > 2000
    assert bad <= 0.005 * total


#: A start farther from the truth than a frame-to-frame motion (tracking_init's default is 3 deg,
#: 3 deg, 2 mm): its finger median error is 4-5 deg, three times what the fits below reach.
FAR = dict(deg=8.0, rot_deg=6.0, mm=5.0)


def test_lm_beats_torque_on_exact_silhouettes():
    errs = {"start": [], "lm": [], "torque": []}
    for i in range(3):
        q, masks, hull = _scene("random", 10 + i, level=7)
        q0 = tracking_init(RIG, q, np.random.default_rng([10 + i, 0]), **FAR)
        lm = fit(hull, RIG, init=q0, solver="lm", surface=SURF, masks=masks, cameras=CAMS)
        tq = fit(hull, RIG, init=q0, solver="torque", surface=SURF)
        errs["start"].append(np.abs(q0 - q)[FINGER])
        errs["lm"].append(np.abs(lm.pose - q)[FINGER])
        errs["torque"].append(np.abs(tq.pose - q)[FINGER])
    med = {k: float(np.median(np.concatenate(v))) for k, v in errs.items()}
    # pooled finger medians measured on random poses 10-21 in groups of three: start 4.3-5.2 deg,
    # lm 0.62-1.13 (0.13-0.27 of the start), torque 3.5-5.1 (0.75-1.04 of it); here 4.9 / 0.62 / 5.1
    assert med["start"] > 4.0  # the start really is far
    assert med["lm"] < 0.4 * med["start"] and med["lm"] < 2.0
    assert med["lm"] < 0.5 * med["torque"]


def test_from_rest_recovers_an_open_hand():
    q, masks, hull = _scene("open", 0, level=7)
    res = fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)
    assert res.solver == "lm"
    assert np.median(np.abs(res.pose - q)[FINGER]) < 2.0


def test_limits_never_exceeded():
    q = RIG.pose_vector(
        {
            "index.pip.flex": 110.0,
            "middle.mp.flex": 90.0,
            "little.mp.abd": -40.0,
            "ring.dip.flex": 90.0,
            "global.ty": 90.0,
        }
    )
    masks = simulate(RIG, q, CAMS, SURF)
    hull = carve(masks, CAMS, level=6)
    q0 = tracking_init(RIG, q, np.random.default_rng(3), deg=8.0)
    job = make_fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS)
    res = run_to_end(job)
    for row in res.history["angles"]:
        RIG.check_limits(row)
    RIG.check_limits(res.pose)


@pytest.mark.parametrize("start", ["track", "rest"])
def test_deterministic_across_thread_counts(start):
    # the row kernel runs the cameras in parallel and the search scores candidates in parallel
    if numba.config.NUMBA_NUM_THREADS < 2:  # one thread against one thread would prove nothing
        pytest.skip("NUMBA_NUM_THREADS is 1 here: tests/engine/tracking/test_track_threads.py forces 2")
    q, masks, hull = _scene("pinch", 0, level=6)
    q0 = tracking_init(RIG, q, np.random.default_rng(5)) if start == "track" else None
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        a = fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS)
        numba.set_num_threads(2)
        b = fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS)
    finally:
        numba.set_num_threads(old)
    assert np.array_equal(a.pose, b.pose)
    assert a.iterations == b.iterations and a.cost == b.cost


def test_steppable_job_and_history():
    q, masks, hull = _scene("spread", 0, level=6)
    job = make_fit(
        hull,
        RIG,
        init=tracking_init(RIG, q, np.random.default_rng(0)),
        surface=SURF,
        masks=masks,
        cameras=CAMS,
    )
    assert isinstance(job, LMFit) and job.progress == 0.0
    steps = 0
    while job.step():
        steps += 1
        assert 0.0 <= job.progress <= 1.0
    res = job.result()
    assert job.progress == 1.0 and not job.step()
    assert res.iterations >= steps
    assert res.history["angles"].shape == (len(res.history["outside"]), RIG.n_dofs)
    assert res.history["ratio"].shape[1] == len(res.joint_names)
    assert 0.0 <= res.outside_fraction < 0.05
    assert np.isfinite(res.cost) and res.stats()["solver"] == "lm"


@pytest.mark.parametrize("length", [170.0, 200.0])
def test_hand_size_estimated_from_rest(length):
    # the global search with the scale free (its short fits once indexed the free mask by the
    # DOFs alone and raised IndexError): size and pose found together from the rest pose
    rig = load_rig(hand_length_mm=length)
    surf = build_surface(rig)
    q = make_pose(rig, "open", 3, surface=surf)
    masks = simulate(rig, q, CAMS, surf)
    hull = carve(masks, CAMS, level=8)
    res = fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS, estimate_scale=True)
    assert abs(res.hand_length_mm - length) < 2.0
    assert np.median(np.abs(res.pose - q)[FINGER]) < 1.0


@pytest.mark.parametrize("length", [170.0, 205.0])
def test_hand_size_estimation(length):
    rig = load_rig(hand_length_mm=length)
    surf = build_surface(rig)
    q = make_pose(rig, "open", 3, surface=surf)
    masks = simulate(rig, q, CAMS, surf)
    hull = carve(masks, CAMS, level=7)
    q0 = tracking_init(RIG, q, np.random.default_rng(1))
    res = fit(
        hull,
        RIG,
        init=q0,
        surface=SURF,
        masks=masks,
        cameras=CAMS,
        estimate_scale=True,
        tracking_iters={4: 6, 2: 10, 1: 10},
    )
    assert abs(res.hand_length_mm - length) < 3.0
    fixed = fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS)
    assert fixed.hand_length_mm == RIG.hand_length_mm
    assert np.median(np.abs(res.pose - q)[FINGER]) <= np.median(np.abs(fixed.pose - q)[FINGER]) + 0.5


def test_hull_only_objective_tracks():
    # the hull-only fallback (no masks): the weaker path, phantom volume lets fingers hide, but it
    # must still bring the hand to the hull from a far start
    from engine.bench.accuracy import fit_metrics

    start, end = [], []
    for i in (4, 5):
        q, masks, hull = _scene("random", i, level=8)
        q0 = tracking_init(RIG, q, np.random.default_rng([i, 0]), **FAR)
        res = fit(hull, RIG, init=q0, surface=SURF)
        assert res.solver == "lm" and res.outside_fraction < 0.05  # measured 0.005-0.013
        m0 = fit_metrics(RIG, SURF, q, q0, masks, CAMS)
        m = fit_metrics(RIG, SURF, q, res.pose, masks, CAMS)
        # measured on random poses 4-19 from such starts: MPJPE 1.2-7.1 mm, 0.09-0.47 of the
        # start's 9.8-19 mm; silhouette IoU from 0.61-0.74 up to 0.88-0.975 (gains of 0.17-0.35)
        assert m["kp_err"].mean() < 0.6 * m0["kp_err"].mean() and m["kp_err"].mean() < 8.0
        assert m["iou"] > m0["iou"] + 0.1
        start.append(m0["angle_err"])
        end.append(m["angle_err"])
    # the fingers: pooled finger median 1.4 deg against the start's 5.1 here; pooled over four
    # poses at a time (4-19) 0.35-0.85 of the start, 1.8-3.6 deg: the fallback's weak point
    med0, med = np.median(np.concatenate(start)), np.median(np.concatenate(end))
    assert med < 0.9 * med0 and med < 3.0


def test_bad_input_refused():
    q, masks, hull = _scene("open", 1, level=5)
    empty = carve([np.zeros_like(m) for m in masks], CAMS, level=5)
    with pytest.raises(HandHullError, match="empty"):
        fit(empty, RIG, solver="lm")
    with pytest.raises(HandHullError, match="shape"):
        fit(hull, RIG, init=np.zeros(5))
    with pytest.raises(HandHullError, match="outside its range"):
        fit(hull, RIG, init=np.full(RIG.n_dofs, 500.0))
    with pytest.raises(HandHullError, match="both masks and cameras"):
        fit(hull, RIG, masks=masks)
    with pytest.raises(HandHullError, match="masks for"):
        fit(hull, RIG, masks=masks[:3], cameras=CAMS)
    with pytest.raises(HandHullError, match="search"):
        fit(hull, RIG, search="sometimes")
    with pytest.raises(HandHullError, match="prior_pose"):
        fit(hull, RIG, init=q, prior_pose=np.full(RIG.n_dofs, np.nan), prior_weight=1.0)
    with pytest.raises(HandHullError, match="max_iter"):
        fit(hull, RIG, max_iter=0)
    with pytest.raises(HandHullError, match="unknown solver"):
        fit(hull, RIG, solver="simplex")


def test_priors_pull_towards_their_targets():
    q, masks, hull = _scene("fist", 0, level=6)
    q0 = tracking_init(RIG, q, np.random.default_rng(4))
    strong = fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS, prior_pose=q0, prior_weight=1e4)
    free = fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS)
    assert np.abs(strong.pose - q0)[FINGER].max() < np.abs(free.pose - q0)[FINGER].max()
    dip = fit(hull, RIG, init=q0, surface=SURF, masks=masks, cameras=CAMS, dip_prior=1e4)
    k, p = RIG.dof_index("index.dip.flex"), RIG.dof_index("index.pip.flex")
    assert abs(dip.pose[k] - 2 / 3 * dip.pose[p]) < abs(free.pose[k] - 2 / 3 * free.pose[p]) + 1e-6
    assert abs(dip.pose[k] - 2 / 3 * dip.pose[p]) < 1.0


def test_cost_kernel_matches_the_rows():
    # the search's Jacobian-free score is the same objective as the LM's rows, at every stage
    from engine.solvers.lm import kernels_objective as K

    q, masks, hull = _scene("pinch", 2, level=7)
    job = LMFit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS, search="always", max_iter=1)
    for qq in (q, tracking_init(RIG, q, np.random.default_rng(7), deg=15.0, mm=8.0)):
        for st in [job._search_stage, *job.stages]:
            rows = job._normal_equations(qq, 1.0, st)[0]
            assert job._pose_cost(qq, st) == pytest.approx(rows, rel=1e-9)
    # the batched candidate scores: the same cost, rotation by rotation
    st = job._search_stage
    v, n = job._geometry(q, 1.0)[1:3]
    sub = slice(None, None, 11)
    vs, ns = np.ascontiguousarray(v[sub]), np.ascontiguousarray(n[sub])
    cm, centre = vs.mean(axis=0), vs.mean(axis=0) + np.array([3.0, -2.0, 1.0])
    rots = np.ascontiguousarray([np.eye(3), np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])])
    out = np.empty(len(rots))
    data = job._silhouette_data(job._levels[st.factor])
    K.score_rotations(vs, ns, cm, centre, rots, *data, 1.0, 1.0, st.cauchy, st.cauchy_push, out)
    for A, o in zip(rots, out):
        alone = K.silhouette_cost(
            np.ascontiguousarray((vs - cm) @ A.T + centre),
            np.ascontiguousarray(ns @ A.T),
            1,
            *data,
            1.0,
            1.0,
            st.cauchy,
            st.cauchy_push,
        )
        assert o == pytest.approx(alone, rel=1e-12)
    assert out[0] < out[1] and out[0] < out[2]  # turned away from the truth costs more


def test_contour_normals_match_opencv():
    import cv2

    from engine.solvers.lm.prepare import _smoothed_gradient

    rng = np.random.default_rng(0)
    img = (rng.random((40, 57)) > 0.6).astype(np.uint8)
    sm = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.0)
    gx, gy = cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=3)
    iy, ix = np.mgrid[0:40, 0:57]
    g = _smoothed_gradient(img, ix.ravel(), iy.ravel())  # borders included
    assert np.allclose(g[:, 0], gx.ravel(), atol=1e-5) and np.allclose(g[:, 1], gy.ravel(), atol=1e-5)


@pytest.mark.parametrize("cls,index", [("spread", 0), ("thumb_across", 0), ("pinch", 1)])
def test_from_rest_finds_poses_far_from_every_start(cls, index):
    # classes whose fingers none of the search's starts has: found by the finger search
    q, masks, hull = _scene(cls, index, level=8)
    res = fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS)
    kp = np.linalg.norm(
        posed_keypoints(SURF, forward_nb(RIG, res.pose)) - posed_keypoints(SURF, forward_nb(RIG, q)), axis=1
    )
    assert kp.mean() < 3.0 and np.median(np.abs(res.pose - q)[FINGER]) < 2.0


def test_search_gate_only_saves_time(monkeypatch):
    from engine.solvers.lm import config

    q, masks, hull = _scene("open", 1, level=8)
    gated = run_to_end(make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS))
    monkeypatch.setattr(config, "SEARCH_GATE", 0.0)  # never satisfied: every candidate is tried
    full = run_to_end(make_fit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS))
    assert gated.iterations < full.iterations / 2
    for r in (gated, full):
        assert np.median(np.abs(r.pose - q)[FINGER]) < 2.0


def test_finger_search_moves():
    from engine.solvers.lm.search import digit_pairs, digit_shapes

    shapes = digit_shapes(RIG)
    digits = [RIG.dof_names[d[0]].split(".")[0] for d, _ in shapes]
    assert digits == ["thumb", "index", "middle", "ring", "little"]
    rest_kp = posed_keypoints(SURF, forward_nb(RIG, RIG.zero_pose()))
    names = SURF.keypoint_names
    for (dofs, table), digit in zip(shapes, digits):
        assert [RIG.dof_names[k] for k in dofs] == [n for n in RIG.dof_names if n.startswith(digit + ".")]
        # every hypothesis is a shape of this digit within its limits, no two alike, rest among them
        assert table.shape == (len(table), len(dofs)) and len(table) >= 8
        assert np.all(table >= RIG.dof_min[dofs]) and np.all(table <= RIG.dof_max[dofs])
        assert len(np.unique(table, axis=0)) == len(table) and (~table.any(axis=1)).sum() == 1
        flex = [i for i, k in enumerate(dofs) if RIG.dof_names[k].endswith(".flex")]
        # the grid spans the flexions: from straight to at least 2/3 of each one it moves
        moved = [i for i in flex if table[:, i].any()]
        assert len(moved) >= 3 and all(table[:, i].min() == 0.0 for i in moved)
        assert all(table[:, i].max() >= 2 / 3 * RIG.dof_max[dofs[i]] for i in moved)
        # and the fingertip over the digit's reach: no two hypotheses within 8 mm of each other
        # (the coarse Cauchy scale is 12 mm; measured at least 10.6 mm apart), the tips spread over
        # at least 40 mm across (abduction) and 0.8 of the digit's length along and palmar (flexion;
        # measured 1.0-1.5 of it)
        tips = []
        for row in table:
            q = RIG.zero_pose()
            q[dofs] = row
            tips.append(posed_keypoints(SURF, forward_nb(RIG, q))[names.index(f"{digit}.tip")])
        tips = np.array(tips)
        gaps = np.linalg.norm(tips[:, None] - tips[None], axis=2)[np.triu_indices(len(tips), 1)]
        base = rest_kp[names.index(f"{digit}.prox.head")]
        length = np.linalg.norm(rest_kp[names.index(f"{digit}.tip")] - base)
        span = np.ptp(tips, axis=0)
        assert gaps.min() > 8.0 and span[0] > 40.0 and min(span[1], span[2]) > 0.8 * length, (digit, span)
        if digit != "thumb":  # abducted both ways: towards the thumb and away
            abd = [i for i, k in enumerate(dofs) if RIG.dof_names[k].endswith(".abd")]
            assert table[:, abd].min() < 0.0 < table[:, abd].max()
    # the swaps: neighbouring fingers in order, the same joints' flexions exchanged, both
    # fingers' abductions reset (two fingers that took each other's place, undone in one move)
    pairs = digit_pairs(RIG)
    assert [(RIG.dof_names[a[0]].split(".")[0], RIG.dof_names[b[0]].split(".")[0]) for a, b, _ in pairs] == [
        ("index", "middle"),
        ("middle", "ring"),
        ("ring", "little"),
    ]
    for a, b, abd in pairs:
        fa, fb = RIG.dof_names[a[0]].split(".")[0], RIG.dof_names[b[0]].split(".")[0]
        joints = ["cm.flex", "mp.flex", "pip.flex", "dip.flex"]
        assert [RIG.dof_names[k] for k in a] == [f"{fa}.{j}" for j in joints]
        assert [RIG.dof_names[k] for k in b] == [f"{fb}.{j}" for j in joints]
        assert sorted(RIG.dof_names[k] for k in abd) == sorted([f"{fa}.mp.abd", f"{fb}.mp.abd"])


def test_hand_box_ignores_speckle():
    # a lone noise pixel far from the hand must not stretch the crops to the whole image
    import cv2

    from engine.solvers.lm.prepare import _hand_box

    q, masks, _ = _scene("fist", 0, level=5)
    m8 = (np.asarray(masks[0]) > 0).astype(np.uint8)
    x, y, w, h = cv2.boundingRect(m8)
    noisy = m8.copy()
    noisy[2, 3] = noisy[470, 630] = 1
    bx, by, bw, bh = _hand_box(noisy)
    assert bx <= x and by <= y and bx + bw >= x + w and by + bh >= y + h  # the hand is inside
    assert bw <= w + 16 and bh <= h + 16  # and the box is the hand's, not the image's


def test_a_pyramid_from_eighth_resolution_runs():
    # factor 8 is allowed but has no contour budget of its own: it takes CONTOUR_POINTS_OTHER
    from engine.solvers.lm import config

    q, masks, hull = _scene("open", 2, level=6)
    job = LMFit(hull, RIG, surface=SURF, masks=masks, cameras=CAMS, pyramid=(8, 4, 2, 1), max_iter=4)
    assert job._search_stage.factor == 8 and 8 in job._levels
    per_camera = np.diff(job._levels[8]["c_off"])
    assert (per_camera > 0).all() and (per_camera <= config.CONTOUR_POINTS_OTHER).all()
    res = run_to_end(job)
    assert res.iterations == 4 and np.isfinite(res.pose).all() and np.isfinite(res.cost)
