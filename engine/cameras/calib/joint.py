"""Glue between :func:`engine.cameras.calib.calibrate`'s dictionaries (poses as (R, t) pairs,
intrinsics as 9-vectors) and the sparse joint bundle adjustment of :mod:`.sparse`. Units mm, px.
"""

from __future__ import annotations

import math

import numpy as np

from .bundle import _compose, _project
from .quality import outlier_pairs
from .sparse import CAUCHY_PX, MAX_ITERATIONS, TANGENTIAL, JointProblem, solve_joint

#: Indices of the distortion among a camera's 15 parameters: k1, k2, p1, p2 and k3.
DISTORTION = (4, 5, 6, 7)
K3 = 8
#: Significance level of the test that keeps a camera's tangential terms p1, p2
#: (:meth:`.sparse.JointProblem.tangential_statistics`): below the chi-square's quantile
#: ``-2 ln(alpha)`` (23.0; two degrees of freedom) they are held at 0 in the final pass. Why a
#: test: p1, p2 trade against the principal point (2 px of cx at f = 1100 px turn a camera
#: 0.1 deg), so a lens that does not need them pays for them in noise; a decentred one shows it
#: far above the limit. Why 1e-5 and not the textbook 1e-3: the statistic assumes independent
#: corner errors, and a detected board's errors are correlated within a view. On the training
#: rigs (``bench calib`` renders, seeds 3 and 7, 6 and 4 cameras) the 16 radial lenses' statistics
#: averaged 3.4 against a chi-square's 2: inflated 1.7 times; a false keep in at most 1 % of
#: 6-camera rigs asks 1.7 x 12.8 = 21.7, so 1e-5. Measured then: radial lenses 0.4-18.4 (seed 0
#: included), the decentred lens of tests/engine/cameras/test_calib.py (p 2e-3 at f = 293 px)
#: 69-86, p of 1.5-2e-3 on the benchmark's cameras 31-192 (projected corners, 0.15 px of noise).
#: Smaller terms, about 1e-3 or 1 px at the image corners, may go unseen on a rig like this:
#: ``--keep-tangential`` keeps them free.
TANGENTIAL_ALPHA = 1e-5


def free_mask(intrinsics=True, distortion=True, k3=False, pose=True, tangential=True):
    """(15,) bool: which of a camera's parameters the joint solve moves."""
    m = np.zeros(15, dtype=bool)
    m[:4] = intrinsics
    m[list(DISTORTION)] = intrinsics and distortion
    m[list(TANGENTIAL)] = intrinsics and distortion and tangential
    m[K3] = intrinsics and distortion and k3
    m[9:] = pose
    return m


def joint_refine(
    cams,
    obs,
    cam_pose,
    view_pose,
    intr,
    anchor,
    refine_intrinsics=True,
    distortion=True,
    k3=False,
    loss_px=CAUCHY_PX,
    tangential=True,
    tangential_alpha=TANGENTIAL_ALPHA,
    iterations=MAX_ITERATIONS,
    progress=None,
):
    """One joint solve of every camera (intrinsics, distortion, pose) and every board pose.

    Parameters
    ----------
    cams : list of str
    obs : {(camera, view): ((n, 3) board mm, (n, 2) px)}
    cam_pose : {camera: (R, t)} world -> camera; view_pose : {view: (R, t)} board -> world
    intr : {camera: (9,) [fx, fy, cx, cy, k1, k2, p1, p2, k3]}
    anchor : ("board", view) or ("camera", name): the gauge, held fixed.
    progress : callable(stage, i, n) or None
        After each solver iteration: stage ``"joint"`` in the first solve, ``"final"`` in the
        second, ``i`` of the cap ``n`` (:mod:`.progress`); an exception it raises (a cancel)
        stops the solve.
    tangential_alpha : float or None
        Significance level of the test of each camera's p1, p2 (:data:`TANGENTIAL_ALPHA`); None
        keeps them free in every camera.

    Views that disagree with the rest (:func:`.quality.outlier_pairs`) are down-weighted by the
    Cauchy loss; if there are any, a second solve from the first's result leaves them out (a
    loss whose influence only falls as 1/r still lets 24 corners 5 px off pull one way together).
    The lens model is chosen per camera after the first solve too: p1, p2 whose Wald statistic
    falls below ``-2 ln(tangential_alpha)`` are not significantly non-zero, and the second solve
    holds them at 0.

    Returns
    -------
    cam_pose, view_pose, intr (as given, refined), residuals {(camera, view): (n, 2) px} (of
    every pair, the left-out ones too), weights {(camera, view): (n,)} (the robust loss's weight
    of each corner at the end), iterations done, tangential {camera: (statistic, kept)} (the
    first solve's Wald statistic of p1, p2, NaN where they were held from the start; whether
    they stayed free).
    """
    free = {}
    for c in cams:
        pose = not (anchor[0] == "camera" and c == anchor[1])
        free[c] = free_mask(refine_intrinsics, distortion, k3, pose, tangential)
    state = (cam_pose, view_pose, intr)
    state, residuals, weights, done, z = _solve(
        cams,
        obs,
        state,
        free,
        anchor,
        loss_px,
        iterations,
        _stage(progress, "joint"),
        tangential_alpha is not None,
    )
    drop = []
    if tangential_alpha is not None:
        limit = -2.0 * math.log(tangential_alpha)
        drop = [c for c in cams if np.isfinite(z[c]) and z[c] < limit]
    for c in drop:  # the model without p1, p2 for the cameras whose corners do not ask for them
        free[c] = free[c].copy()
        free[c][list(TANGENTIAL)] = False
        state[2][c] = state[2][c].copy()
        state[2][c][list(TANGENTIAL)] = 0.0
    tan = {c: (float(z[c]), bool(free[c][TANGENTIAL[0]])) for c in cams}
    bad = [k for k in outlier_pairs(residuals) if k[1] != anchor[1] or anchor[0] != "board"]
    if bad or drop:  # outliers down-weighted so far: the final pass leaves them out
        kept = {k: o for k, o in obs.items() if k not in bad}
        state2, res2, w2, more, _ = _solve(
            cams, kept, state, free, anchor, loss_px, iterations, _stage(progress, "final"), False
        )
        cp, vp, it = state2
        vp = {**state[1], **vp}  # a view seen by its outlier camera alone keeps its pose
        for k in bad:
            r = _project(obs[k][0], *_compose(cp[k[0]], vp[k[1]]), it[k[0]]) - obs[k][1]
            res2[k] = r
            w2[k] = 1.0 / (1.0 + np.sum(r**2, axis=1) / loss_px**2)
        state, residuals, weights, done = (cp, vp, it), res2, w2, done + more
    return (*state, residuals, weights, done, tan)


def _stage(progress, stage):
    """:func:`.sparse.solve_joint`'s ``progress(i, n, cost)`` as ``progress(stage, i, n)``."""
    return None if progress is None else (lambda i, n, _cost: progress(stage, i, n))


def _solve(cams, obs, state, free, anchor, loss_px, iterations, progress, statistics=True):
    cam_pose, view_pose, intr = state
    views = sorted({k[1] for k in obs} | ({anchor[1]} if anchor[0] == "board" else set()))
    views = [v for v in views if v in view_pose]
    fixed_view = anchor[1] if anchor[0] == "board" else None
    problem = JointProblem(cams, views, obs, free, fixed_view, loss_px)
    params = (
        np.array([intr[c] for c in cams], dtype=np.float64),
        np.array([cam_pose[c][0] for c in cams], dtype=np.float64),
        np.array([cam_pose[c][1] for c in cams], dtype=np.float64),
        np.array([view_pose[v][0] for v in views], dtype=np.float64),
        np.array([view_pose[v][1] for v in views], dtype=np.float64),
    )
    params, done = solve_joint(problem, params, iterations, progress)
    z = problem.tangential_statistics(params) if statistics else np.full(len(cams), np.nan)
    it, Rc, tc, Rv, tv = params
    res = problem.project(params)
    w, _ = problem.weights(res)
    residuals, weights = {}, {}
    for p, k in enumerate(problem.keys):
        n = int(problem.valid[p].sum())
        residuals[k] = res[p, :n]
        weights[k] = w[p, :n]
    cam_out = {c: (_orthonormal(Rc[i]), tc[i]) for i, c in enumerate(cams)}
    view_out = {v: (_orthonormal(Rv[i]), tv[i]) for i, v in enumerate(views)}
    intr_out = {c: it[i] for i, c in enumerate(cams)}
    return (cam_out, view_out, intr_out), residuals, weights, done, {c: z[i] for i, c in enumerate(cams)}


def _orthonormal(R):
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt
