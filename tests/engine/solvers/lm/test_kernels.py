"""The LM kernels use the engine's one projection: their level pixels and Jacobian against
Camera.project (engine.cameras.projection) on random distorted cameras, the near-plane rule, and
the result's hull bookkeeping against Hull.contains."""

import numpy as np
import pytest

from engine.cameras.camera import make_camera, make_layout
from engine.cameras.projection import NEAR_MM
from engine.model.kinematics import forward
from engine.model.rig import load_rig
from engine.model.surface import build_surface, posed_vertices
from engine.solvers import fit
from engine.solvers.lm import kernels_objective as K
from engine.synth.poses import random_rotation
from engine.synth.raster import simulate
from engine.voxels.carve import carve

#: Pyramid factors of the LM's levels (inv_f = 1 / factor).
INV_F = (1.0, 0.5, 0.25)


def distorted_camera(rng):
    """A camera with a random pose, intrinsics and OpenCV-typical (non-zero) distortion."""
    f = rng.uniform(300.0, 1500.0)
    w, h = int(rng.integers(320, 1280)), int(rng.integers(240, 960))
    K_ = [
        [f, 0, rng.uniform(0.4, 0.6) * w],
        [0, f * rng.uniform(0.95, 1.05), rng.uniform(0.4, 0.6) * h],
        [0, 0, 1],
    ]
    dist = [
        rng.uniform(-0.35, 0.15),
        rng.uniform(-0.08, 0.08),
        rng.uniform(-2e-3, 2e-3),
        rng.uniform(-2e-3, 2e-3),
        rng.uniform(-0.02, 0.02),
    ]
    return make_camera("c", w, h, K_, random_rotation(rng), rng.uniform(-80.0, 80.0, 3), dist)


def world_points(rng, cam, n):
    """(n, 3) world points mm: most in the view cone (depth 2..900 mm), some about the near plane
    (depth -3..3 mm) and some behind the camera."""
    z = np.concatenate([rng.uniform(2.0, 900.0, n - n // 4), rng.uniform(-3.0, 3.0, n // 8)])
    z = np.concatenate([z, rng.uniform(-500.0, -1.0, n - len(z))])
    pc = np.column_stack([rng.uniform(-0.7, 0.7, n) * np.abs(z), rng.uniform(-0.7, 0.7, n) * np.abs(z), z])
    return (pc - cam.t) @ cam.R  # camera -> world: R^T (pc - t)


def intr_of(cam):
    return np.array([cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]])


def kernel_uv(cam, pts, inv_f, jac=False):
    """Level pixels (n, 2) (NaN where not projectable), ok (n,) and, with ``jac``, P (n, 2, 3)."""
    intr = intr_of(cam)
    uv, P = np.zeros(2), np.zeros((2, 3))
    out, ok, Ps = np.full((len(pts), 2), np.nan), np.zeros(len(pts), bool), np.zeros((len(pts), 2, 3))
    if not jac:  # the cost's projection: _project_model, every point a front-facing push vertex
        pts = np.ascontiguousarray(pts, np.float64)
        normals = np.ascontiguousarray(cam.center - pts)
        K._project_model(
            pts, normals, 1, cam.R[None], cam.t[None], intr[None], cam.dist[None], NEAR_MM,
            cam.center[None], inv_f, np.full((1, 2), 8, np.int64), np.zeros((1, 2)), 0.0, 0, out, ok,
            np.empty(len(pts), np.int64),
        )  # fmt: skip
        out[~ok] = np.nan
        return out, ok, Ps
    for i, p in enumerate(pts):
        ok[i] = K._project_jac(cam.R, cam.t, intr, cam.dist, NEAR_MM, inv_f, p[0], p[1], p[2], uv, P)
        Ps[i] = P
        if ok[i]:
            out[i] = uv
    return out, ok, Ps


@pytest.mark.parametrize("seed", range(5))
def test_level_pixels_are_camera_project_moved_to_the_level(seed):
    rng = np.random.default_rng(100 + seed)
    cam = distorted_camera(rng)
    assert cam.has_distortion
    pts = world_points(rng, cam, 400)
    full = cam.project(pts)  # full-resolution pixels, NaN at or behind the near plane
    seen = np.isfinite(full[:, 0])
    assert 0 < (~seen).sum() < len(pts)  # both sides of the near plane are exercised
    for inv_f in INV_F:
        want = (full + 0.5) * inv_f - 0.5  # a full-resolution pixel centre on the level
        for jac in (False, True):
            got, ok, _ = kernel_uv(cam, pts, inv_f, jac)
            assert np.array_equal(ok, seen)
            assert np.array_equal(got, want, equal_nan=True)  # bit for bit


@pytest.mark.parametrize("seed", range(3))
def test_projection_jacobian_matches_finite_differences_of_camera_project(seed):
    rng = np.random.default_rng(200 + seed)
    cam = distorted_camera(rng)
    pts = world_points(rng, cam, 200)
    depth = (pts @ cam.R.T + cam.t)[:, 2]
    pts = pts[depth > 20.0]  # central differences must not straddle the near plane
    inv_f = 0.5
    _, ok, P = kernel_uv(cam, pts, inv_f, jac=True)
    assert ok.all()
    h = 1e-3  # mm
    for a in range(3):
        d = np.zeros(3)
        d[a] = h
        fd = (cam.project(pts + d) - cam.project(pts - d)) * inv_f / (2 * h)
        np.testing.assert_allclose(P[:, :, a], fd, rtol=1e-5, atol=1e-6)


def test_near_plane_is_the_engines_rule():
    # a camera at the origin looking down +z: the depth is the point's z exactly
    cam = make_camera(
        "c",
        640,
        480,
        [[500, 0, 320], [0, 500, 240], [0, 0, 1]],
        np.eye(3),
        np.zeros(3),
        [-0.2, 0.05, 1e-3, -1e-3, 0.01],
    )
    zs = np.array([NEAR_MM, np.nextafter(NEAR_MM, 2.0), np.nextafter(NEAR_MM, 0.0), 0.0, -4.0, 3.0])
    pts = np.column_stack([np.full(6, 0.2), np.full(6, -0.1), zs])
    seen = np.isfinite(cam.project(pts)[:, 0])
    assert seen.tolist() == [False, True, False, False, False, True]
    for jac in (False, True):
        _, ok, _ = kernel_uv(cam, pts, 1.0, jac)
        assert np.array_equal(ok, seen)


def test_rows_and_cost_honour_the_near_argument():
    # the near plane travels as an argument: a plane beyond every vertex leaves no silhouette rows
    from engine.solvers.lm.fit import LMFit

    rig = load_rig()
    surf = build_surface(rig)
    cams = make_layout("sphere", 4, 500.0, 320, 240)
    q = rig.pose_vector({"index.mp.flex": 30.0})
    masks = simulate(rig, q, cams, surf)
    job = LMFit(carve(masks, cams, level=6), rig, init=q, surface=surf, masks=masks, cameras=cams)
    st = job.stages[-1]  # full resolution
    v, n, cols = job._geometry(tracking_shift(rig, q), 1.0)[1:4]
    data = list(job._silhouette_data(job._levels[st.factor]))
    assert data[4] == NEAR_MM  # after Rc, tc, intr, dist
    R = job._rows

    def rows_and_cost():
        K.silhouette_rows(
            v,
            n,
            job._vlink,
            1,
            job._chain,
            job._nchain,
            *cols,
            *data,
            True,
            R["r"],
            R["k"],
            R["cols"],
            R["J"],
            R["id"],
            R["n"],
        )
        return int(R["n"].sum()), K.silhouette_cost(v, n, 1, *data, 1.0, 1.0, st.cauchy, st.cauchy_push)

    rows, cost = rows_and_cost()
    assert rows > 0 and cost > 0.0
    data[4] = 1e6  # mm: every vertex is nearer than this to every camera
    assert rows_and_cost() == (0, 0.0)


def test_rows_without_jacobian_are_the_rows_values():
    """``jacobian=False`` (the LM's last trial step of a stage) writes the same rows, bit for bit,
    with no columns, so the normal equations give the same cost and a zero JtJ and g."""
    from engine.solvers.lm.fit import LMFit

    rig = load_rig()
    surf = build_surface(rig)
    cams = make_layout("sphere", 6, 500.0, 320, 240)
    c = cams[2]  # the distorted projection too
    cams[2] = make_camera(c.name, c.width, c.height, c.K, c.R, c.t, dist=[-0.2, 0.05, 1e-3, -2e-3, 0.0])
    q = rig.pose_vector({"index.mp.flex": 30.0, "middle.pip.flex": 50.0})
    masks = simulate(rig, q, cams, surf)
    job = LMFit(carve(masks, cams, level=6), rig, init=q, surface=surf, masks=masks, cameras=cams)
    st = job.stages[-1]
    q2 = tracking_shift(rig, q)
    full = job._normal_equations(q2, 1.0, st)
    rows = {k: job._rows[k].copy() for k in ("r", "k", "id", "n")}
    assert rows["n"].sum() > 100 and np.abs(full[2]).max() > 0
    job._rows_key = job._rows_spare = None  # forget the rows held (Objective._rows_at): evaluate again
    values = job._normal_equations(q2, 1.0, st, jacobian=False)
    R = job._rows
    np.testing.assert_array_equal(R["n"], rows["n"])
    for c, n in enumerate(rows["n"]):
        for k in ("r", "k", "id"):
            np.testing.assert_array_equal(R[k][c, :n], rows[k][c, :n])
        assert (R["cols"][c, :n, 0] == -1).all()
    assert values[0] == full[0]
    pr, pj = job._prior_terms(q2)
    np.testing.assert_allclose(values[2], pj.T @ pr if len(pr) else 0.0, atol=1e-12)


def tracking_shift(rig, q):
    """``q`` with the hand moved 6 mm along x, so that the silhouette rows are not all zero."""
    q = q.copy()
    q[rig.dof_index("global.tx")] += 6.0
    return q


def test_result_bookkeeping_is_hull_contains():
    rig = load_rig()
    surf = build_surface(rig)
    cams = make_layout("sphere", 6, 500.0, 320, 240)
    q = rig.pose_vector({"index.mp.flex": 40.0, "thumb.cm.flex": 20.0})
    # a 600 mm root cube: voxel edges that are not powers of two, where (p - g0) * (1 / h) and
    # (p - g0) / h can round to different cells
    hull = carve(simulate(rig, q, cams, surf), cams, level=7, root_edge_mm=600.0)
    res = fit(hull, rig, init=q, solver="lm", surface=surf, max_iter=3)
    for qh, out in zip(res.history["angles"], res.history["outside"]):
        inside = hull.contains(posed_vertices(surf, forward(rig, qh)))
        assert out == int((~inside).sum())
    assert res.outside_fraction == pytest.approx(1.0 - inside.mean(), abs=1e-15)


@pytest.mark.parametrize("distorted", [False, True])
def test_project_model_is_the_engines_projection(distorted):
    """``_project_model`` writes world_to_pixel out term by term: the same pixels bit for bit
    (moved to the pyramid level), and exactly the outline / front-facing vertices of its rule."""
    from engine.cameras.projection import project_points

    rng = np.random.default_rng(5)
    cams = make_layout("sphere", 4, 500.0, 320, 240)
    if distorted:
        cams = [
            make_camera(c.name, c.width, c.height, c.K, c.R, c.t, dist=[-0.25, 0.08, 2e-3, -1e-3, 0.01])
            for c in cams
        ]
    verts = rng.normal(0.0, 60.0, (3000, 3))
    verts[:5] = cams[0].center + 5.0 * cams[0].R[2]  # 5 mm in front of camera 0: not projectable
    normals = rng.normal(size=(3000, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    Rc = np.array([c.R for c in cams])
    tc = np.array([c.t for c in cams])
    intr = np.array([[c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]] for c in cams])
    dist = np.array([c.dist for c in cams])
    centre = np.array([c.center for c in cams])
    inv_f, near, oc = 0.5, 10.0, 0.35
    f_size = np.full((4, 2), 60, np.int64)
    f_org = np.zeros((4, 2))
    puv = np.full((3000, 2), np.nan)
    ok = np.zeros(3000, np.bool_)
    oidx = np.empty(3000, np.int64)
    for c, cam in enumerate(cams):
        no = K._project_model(
            verts, normals, 3, Rc, tc, intr, dist, near, centre, inv_f, f_size, f_org, oc, c, puv, ok, oidx
        )[0]
        e = verts - cam.center
        d = (normals * e).sum(1)
        outline = d * d < oc * oc * (e * e).sum(1)
        want_proj = outline | ((np.arange(3000) % 3 == 0) & (d <= 0.0))
        depth = (verts @ cam.R.T + cam.t)[:, 2]
        np.testing.assert_array_equal(ok, want_proj & (depth > near))
        np.testing.assert_array_equal(oidx[:no], np.flatnonzero(outline & (depth > near)))
        px = project_points(verts[ok], cam.R, cam.t, cam.K, cam.dist)
        np.testing.assert_array_equal(puv[ok], (px + 0.5) * inv_f - 0.5)
        if c == 0:
            assert not ok[:5].any()
