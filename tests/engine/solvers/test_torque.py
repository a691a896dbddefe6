"""The paper's torque fitting: single-joint recovery, inclusion at convergence, limits, determinism,
refusals, and the Table 1 experiment as a regression check."""

import json

import numba
import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.cli import main
from engine.errors import HandHullError, PoseError
from engine.model.kinematics import forward
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_vertices
from engine.solvers import fit, make_fit
from engine.solvers.base import joint_sets
from engine.synth.raster import simulate
from engine.voxels.carve import carve

RIG = load_rig()
SURF = build_surface(RIG)
CAMS = make_layout("sphere", 8, 500.0, 640, 480)


def _hull(dofs, level, cams=CAMS):
    q = RIG.pose_vector(dofs)
    return q, carve(simulate(RIG, q, cams, SURF), cams, level=level)


@pytest.mark.parametrize(
    "dof, value", [("index.mp.flex", 40.0), ("ring.mp.abd", -15.0), ("thumb.cm.abd", 30.0)]
)
def test_single_joint_bend_is_recovered_at_level_9(dof, value):
    q, hull = _hull({dof: value}, level=9)
    res = fit(hull, RIG, solver="torque", surface=SURF)
    k = RIG.dof_index(dof)
    assert abs(res.pose[k] - value) <= 2.0, res.pose[k]
    finger = RIG.dof_link != 0
    assert np.abs(res.pose - q)[finger].max() <= 3.0
    assert np.abs(res.pose - q)[:6].max() <= 2.0


@pytest.mark.parametrize(
    "dofs",
    [
        {"index.mp.flex": 40.0, "middle.mp.flex": 30.0, "ring.mp.flex": 20.0},
        {"thumb.cm.flex": 20.0, "index.mp.abd": 10.0},
    ],
)
def test_converged_fit_lies_inside_and_never_leaves_the_limits(dofs):
    q, hull = _hull(dofs, level=8)
    res = fit(hull, RIG, solver="torque", surface=SURF)
    assert res.converged
    inside = hull.contains(posed_vertices(SURF, forward(RIG, res.pose)))
    assert inside.mean() >= 0.99 and res.outside_fraction == pytest.approx(1 - inside.mean())
    angles = res.history["angles"]
    assert angles.shape == (res.iterations + 1, RIG.n_dofs)
    assert (angles >= RIG.dof_min - 1e-9).all() and (angles <= RIG.dof_max + 1e-9).all()
    assert res.history["ratio"].shape == (res.iterations + 1, len(res.joint_names))
    assert res.history["outside"][-1] == int(round(res.outside_fraction * SURF.n_vertices))


def test_an_index_bent_beyond_its_limit_stops_at_the_limit():
    # a hull of MP flexion 90 (the limit) fitted from rest: the DOF may reach 90 but never pass it
    q, hull = _hull({"index.mp.flex": 90.0}, level=7)
    res = fit(hull, RIG, solver="torque", surface=SURF, step_deg=4.0)
    k = RIG.dof_index("index.mp.flex")
    assert res.history["angles"][:, k].max() <= 90.0
    assert res.pose[k] > 70.0


def test_steppable_object_reports_progress_and_matches_fit():
    q, hull = _hull({"index.mp.flex": 30.0}, level=7)
    job = make_fit(hull, RIG, solver="torque", surface=SURF)
    seen = []
    while job.step():
        seen.append(job.progress)
    assert job.progress == 1.0 and all(0 <= p < 1 for p in seen) and seen == sorted(seen)
    assert np.array_equal(job.result().pose, fit(hull, RIG, solver="torque", surface=SURF).pose)


def test_same_input_same_result_whatever_the_thread_count():
    if numba.config.NUMBA_NUM_THREADS < 2:  # one thread against one thread would prove nothing
        pytest.skip("NUMBA_NUM_THREADS is 1 here: tests/engine/tracking/test_track_threads.py forces 2")
    cams = make_layout("sphere", 6, 500.0, 320, 240)
    q = RIG.pose_vector({"middle.mp.flex": 35.0, "thumb.cm.flex": 20.0})
    masks = simulate(RIG, q, cams, SURF)
    results = []
    before = numba.get_num_threads()
    try:
        for threads in (1, 2, 1):
            numba.set_num_threads(threads)
            hull = carve(masks, cams, level=8)
            results.append((hull.ijk.copy(), fit(hull, RIG, solver="torque", surface=SURF)))
    finally:
        numba.set_num_threads(before)
    for ijk, res in results[1:]:
        assert np.array_equal(ijk, results[0][0])
        assert np.array_equal(res.pose, results[0][1].pose)
        assert res.iterations == results[0][1].iterations


def test_adaptive_steps_halve_on_oscillation():
    # the index MP at 37.5 deg, fitted in 2 deg steps: the fixed steps must stop on the 2 deg grid
    # (36 or 38), the adaptive ones halve at every reversal and get closer
    q, hull = _hull({"index.mp.flex": 37.5}, level=8)
    k = RIG.dof_index("index.mp.flex")
    runs = {}
    for adaptive in (False, True):
        job = make_fit(hull, RIG, solver="torque", surface=SURF, step_deg=2.0, adaptive=adaptive)
        while job.step():
            pass
        res = job.result()
        assert res.iterations > 10  # it did fit
        d = np.diff(res.history["angles"][:, k])
        runs[adaptive] = (res, np.abs(d[d != 0]), float(job.step_size[k]))
    fixed, fixed_steps, fixed_last = runs[False]
    adaptive, steps, last = runs[True]
    # fixed: every move of the DOF is one whole step, and it ends on the grid
    assert len(fixed_steps) > 10 and np.all(fixed_steps == 2.0) and fixed_last == 2.0
    assert fixed.pose[k] % 2.0 == 0.0 and abs(fixed.pose[k] - 37.5) >= 0.5
    # adaptive: the moves are 2 / 2^n, never growing again, and they did halve (measured for
    # targets 33.3-41 deg at levels 7 and 8: the last step was 1 deg in five cases, finer in three)
    n = np.log2(2.0 / steps)
    assert np.allclose(n, np.round(n)) and np.all(np.diff(steps) <= 0)
    assert steps[0] == 2.0 and last <= 1.0 and last <= steps.min()
    # closer than the fixed run: measured 0.5 here (it stops at 37, on the halved grid; 0.0 on the
    # tighter hull before the carver's 1 px empty test of issue 15), 0.0-0.5 for the other
    # targets, and the fixed run 1.5 (it stops at 36)
    assert abs(adaptive.pose[k] - 37.5) <= 0.5 < abs(fixed.pose[k] - 37.5)


def test_empty_hull_bad_init_and_frame_mismatch_are_refused():
    cams = CAMS[:4]
    blank = [np.zeros((c.height, c.width), np.uint8) for c in cams]
    empty = carve(blank, cams, level=6)
    with pytest.raises(HandHullError, match="voxel model is empty"):
        fit(empty, RIG, solver="torque")
    q, hull = _hull({"index.mp.flex": 20.0}, level=6)
    bad = RIG.zero_pose()
    bad[RIG.dof_index("index.pip.flex")] = 150.0
    with pytest.raises(PoseError, match="index.pip.flex"):
        fit(hull, RIG, init=bad, solver="torque")
    far = RIG.zero_pose()
    far[RIG.dof_index("global.tx")] = 1500.0
    with pytest.raises(HandHullError, match="same world frame"):
        fit(hull, RIG, init=far, solver="torque")
    with pytest.raises(HandHullError, match="unknown solver"):
        fit(hull, RIG, solver="simplex")


def test_joint_sets_are_derived_from_the_rig():
    sets = joint_sets(RIG, SURF)
    assert sets.names[0] == "global" and "index.mp" in sets.names and "thumb.ip" in sets.names
    j = sets.names.index("index.mp")
    on = {RIG.link_names[i] for i in np.unique(SURF.link[sets.related[j]])}
    assert on == {"index.prox", "index.mid", "index.dist"}


def test_table1_reproduces_the_papers_fine_level_result():
    from engine.bench.table1 import run_table1

    _, rows = run_table1(levels=(6, 9))
    for level in (6, 9):
        assert abs(rows[level]["MP-2"] - 50.0) <= 2.0
        assert abs(rows[level]["MP-1"]) <= 1.0 and abs(rows[level]["PIP"]) <= 3.0
    _, rows3 = run_table1(levels=(6,), cameras=3)
    assert abs(rows3[6]["MP-2"] - 50.0) > 10.0  # the phantom finger of three cameras


def test_fit_command_writes_a_pose_with_statistics(tmp_path):
    from engine.cameras.camera import save_cameras
    from engine.capture.masks import save_masks
    from engine.model.pose import load_pose

    cams = make_layout("sphere", 6, 500.0, 320, 240)
    q = RIG.pose_vector({"index.mp.flex": 30.0})
    save_cameras(tmp_path / "cameras.json", cams)
    save_masks(tmp_path / "masks", cams, simulate(RIG, q, cams, SURF))
    out = tmp_path / "estimate.json"
    assert (
        main(
            [
                "fit",
                "--cameras",
                str(tmp_path / "cameras.json"),
                "--masks",
                str(tmp_path / "masks"),
                "--level",
                "7",
                "--solver",
                "torque",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    est = load_pose(out, RIG)
    assert abs(est[RIG.dof_index("index.mp.flex")] - 30.0) <= 4.0
    stats = json.loads(out.read_text())["stats"]
    assert stats["solver"] == "torque" and stats["level"] == 7 and stats["voxels"] > 0


def test_window_nearest_matches_the_exact_distance_field():
    from engine.solvers.torque_kernels import WINDOW_CELLS, _nearest_in_window

    _, hull = _hull({"index.mp.flex": 30.0}, level=7)
    g0, occ = hull.occupancy_grid()
    rng = np.random.default_rng(9)
    c = hull.centers()
    pts = c[rng.integers(0, len(c), 400)] + rng.normal(0, 6.0, (400, 3))
    near = np.empty_like(pts)
    found = np.empty(len(pts), np.bool_)
    _nearest_in_window(pts, g0, hull.voxel_size_mm, occ, WINDOW_CELLS, near, found)
    assert found.mean() > 0.9
    d_window = np.linalg.norm(near[found] - pts[found], axis=1)
    # brute force over every occupied cube: the closest point of each, the nearest of those
    lo = hull.origin_mm + hull.ijk * hull.voxel_size_mm
    for p, d in zip(pts[found][:40], d_window[:40]):
        q = np.clip(p, lo, lo + hull.voxel_size_mm)
        assert d == pytest.approx(np.linalg.norm(q - p, axis=1).min(), abs=1e-9)
    # the hull's distance field is exact for most points and never below the truth
    d_field = hull.distance(pts[found])
    assert (d_window <= d_field + 1e-9).all() and np.isclose(d_window, d_field).mean() > 0.9


def _torques_with_hull_contains(job, frames, verts, outside, active):
    """Twin of the torque kernel with every probe tested by ``Hull.contains`` (module doc of
    engine.solvers.torque, step 3), in the kernel's order of operations."""
    from engine.model.kinematics import dof_axes_nb

    rig = job.rig
    axes, pivots = dof_axes_nb(rig, job.q, frames, job.base)
    reach = np.radians(job.search_deg)
    up = np.minimum(np.radians(rig.dof_max - job.q), reach)
    down = np.minimum(np.radians(job.q - rig.dof_min), reach)
    probe = np.radians(job.probe_deg)
    cs, sn = job._cos_m, job._sin_m
    out = np.zeros(rig.n_dofs)
    for k in np.flatnonzero(active):
        a, p = axes[k], pivots[k]
        n_up = min(int(up[k] / probe), len(cs) - 1)
        n_down = min(int(down[k] / probe), len(cs) - 1)
        s = 0.0
        for v in np.flatnonzero(outside):
            if not job._desc[rig.dof_link[k], job._vlink[v]]:
                continue
            r = verts[v] - p
            ra = r[0] * a[0] + r[1] * a[1] + r[2] * a[2]
            c = p + ra * a
            u = r - ra * a
            rho = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            if rho < 1e-9:
                continue
            w = np.array([a[1] * u[2] - a[2] * u[1], a[2] * u[0] - a[0] * u[2], a[0] * u[1] - a[1] * u[0]])
            m = np.arange(1, max(n_up, n_down) + 1)[:, None]
            hit_up = job.hull.contains(c + cs[m] * u + sn[m] * w) & (m[:, 0] <= n_up)
            hit_down = job.hull.contains(c + cs[m] * u - sn[m] * w) & (m[:, 0] <= n_down)
            hits = np.flatnonzero(hit_up | hit_down)
            if len(hits):
                s += rho if hit_up[hits[0]] else -rho
        out[k] = s
    return out


def test_containment_is_hull_contains():
    from engine.solvers.torque import TorqueFit
    from engine.voxels.contain import contains_serial

    q = RIG.pose_vector({"index.mp.flex": 40.0, "middle.mp.flex": 30.0, "thumb.cm.flex": 20.0})
    # a 600 mm root cube: voxel edges that are not powers of two, where (p - g0) * (1 / h) and
    # (p - g0) / h round to different cells on some cell faces
    hull = carve(simulate(RIG, q, CAMS, SURF), CAMS, level=7, root_edge_mm=600.0)
    job = TorqueFit(hull, RIG, surface=SURF)
    frames, verts, inside = job._evaluate()
    assert 0 < (~inside).sum() < len(inside)
    assert np.array_equal(inside, hull.contains(verts))
    # points on cell faces, as the float lattice g0 + k h gives them, and a float step either side
    g0, h, occ = job._grid
    rng = np.random.default_rng(4)
    k = np.column_stack([rng.integers(0, n + 1, 20000) for n in occ.shape])
    face = g0 + k * h
    face = np.concatenate([face, np.nextafter(face, np.inf), np.nextafter(face, -np.inf)])
    assert (np.floor((face - g0) * (1.0 / h)) != np.floor((face - g0) / h)).any()  # the case exists
    mine = np.empty(len(face), np.bool_)
    contains_serial(face, g0, h, occ, mine)
    assert np.array_equal(mine, hull.contains(face))
    # the circle probes of the joint torques
    active = job.finger.copy()
    torque = job._torques(frames, verts, ~inside, active)
    assert np.count_nonzero(torque) >= 3
    twin = _torques_with_hull_contains(job, frames, verts, ~inside, active)
    np.testing.assert_allclose(torque, twin, rtol=1e-12, atol=1e-9)


def test_history_counts_match_a_direct_count_and_do_not_depend_on_vertex_order():
    """The per-iteration history (outside counts, each joint's share of related vertices inside)
    equals a direct count from the recorded containment, and stays the same when the surface's
    vertices are listed in another order (the per-link counts read link order)."""
    q, hull = _hull({"index.mp.flex": 30.0, "ring.pip.flex": 25.0}, level=7)
    job = make_fit(hull, RIG, solver="torque", surface=SURF)
    while job.step():
        pass
    ins = np.array(job._hist_inside)
    related = joint_sets(RIG, SURF).related  # (joints, vertices)
    hist = job.result().history
    assert ins.shape[0] == job.iteration + 1 and ins.any(axis=1).all() and not ins.all()
    np.testing.assert_array_equal(hist["outside"], (~ins).sum(axis=1))
    np.testing.assert_allclose(
        hist["ratio"], (ins[:, None, :] & related).sum(2) / related.sum(1), rtol=0, atol=1e-15
    )
    perm = np.random.default_rng(5).permutation(SURF.n_vertices)
    job._vlink = job._vlink[perm]
    job._hist_inside = [row[perm] for row in job._hist_inside]
    job._hand = job._hand[perm]
    shuffled = job._history()
    np.testing.assert_array_equal(shuffled["outside"], hist["outside"])
    np.testing.assert_array_equal(shuffled["ratio"], hist["ratio"])


def _same_fit(a, b):
    """Two results of one fit agree bit for bit: pose, iterations, histories, stop reasons."""
    assert a.pose.tobytes() == b.pose.tobytes()
    assert (a.iterations, a.converged, a.lost, a.stop_reasons) == (
        b.iterations,
        b.converged,
        b.lost,
        b.stop_reasons,
    )
    assert a.outside_fraction == b.outside_fraction
    for key in ("outside", "ratio", "angles"):
        assert a.history[key].tobytes() == b.history[key].tobytes(), key


def test_compiled_iteration_matches_the_python_one():
    """The compiled iteration (torque_iteration) gives the fit of the Python it replaced
    (tests/helpers/torque_reference.py), bit for bit: the paper's default (focused joints, fixed
    steps), adaptive steps, interleaved stages and simultaneous joints, from rest and from an
    offset start (the global stage moves the wrist, the palm arch and then the fingers), an
    iteration cap, and a rig with the forearm (its arm cut is applied after the compiled call)."""
    from engine.bench.table1 import TARGET, paper_layout
    from engine.solvers import run_to_end
    from engine.solvers.torque import TorqueFit
    from tests.helpers.torque_reference import PythonTorqueFit

    cams = paper_layout(3)
    hulls = {
        level: carve(simulate(RIG, RIG.pose_vector(TARGET), cams, SURF), cams, level=level)
        for level in (6, 7)
    }
    off = RIG.zero_pose()
    off[0] += 6.0  # mm
    off[4] += 4.0  # deg
    off[RIG.dof_index("index.mp.abd")] = 5.0
    cases = [
        (6, None, {}),
        (7, None, {}),
        (6, off, {}),
        (6, off, {"adaptive": True}),
        (7, off, {"schedule": "interleaved"}),
        (6, None, {"joint_order": "simultaneous"}),
        (
            7,
            off,
            {"adaptive": True, "schedule": "interleaved", "step_deg": 2.0, "step_mm": 1.5, "max_iter": 40},
        ),
    ]
    moved_global = 0
    for level, init, options in cases:
        ours = run_to_end(TorqueFit(hulls[level], RIG, init=init, surface=SURF, **options))
        ref = run_to_end(PythonTorqueFit(hulls[level], RIG, init=init, surface=SURF, **options))
        _same_fit(ours, ref)
        assert ours.iterations > 10
        moved_global += not np.array_equal(
            ours.history["angles"][:, :6],
            ours.history["angles"][:1, :6].repeat(len(ours.history["angles"]), 0),
        )
    assert moved_global >= 3  # the offset starts did run the global stage
    arm = load_rig(forearm=True)
    arm_surf = build_surface(arm)
    q = arm.pose_vector({"index.mp.flex": 30.0, "wrist.flex": 20.0})
    cams = make_layout("sphere", 6, 500.0, 320, 240)
    hull = carve(simulate(arm, q, cams, arm_surf), cams, level=7)
    job = TorqueFit(hull, arm, surface=arm_surf)
    ours = run_to_end(job)
    assert job._arm_cut.beyond(*job._cache[:2]).sum() > 100  # the cut matters (281 here)
    _same_fit(ours, run_to_end(PythonTorqueFit(hull, arm, surface=arm_surf)))
    assert ours.iterations > 10
