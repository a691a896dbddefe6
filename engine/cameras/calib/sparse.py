"""The joint bundle adjustment of a calibration: every camera's intrinsics and distortion, every
camera pose and every board pose at once, by Levenberg-Marquardt on the corners' reprojection
errors (px) under a Cauchy loss, with analytic Jacobians and the board poses eliminated by a
Schur complement. numpy only (scipy is not in Blender); the small factorisations are its own
Cholesky, so the result does not depend on the BLAS thread count.

Parameters. A camera has 15: ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]`` (OpenCV's model) and its
pose increment ``[w (3), dt (3)]`` (world -> camera: ``R <- exp(w) R``, ``t <- t + dt``); a board
pose (board -> world) has 6, the same increment. A boolean mask per camera fixes parameters
(k3 unless asked, the distortion with ``--no-distortion``, the whole pose of the world camera);
the gauge is fixed by holding the world camera's pose or the world board pose (its 6 are
dropped). The board's printed size fixes the scale.

Robust loss. Cauchy, ``rho(s) = c^2 log(1 + s / c^2)`` of each corner's squared error ``s``
(px^2), ``c`` = :data:`CAUCHY_PX`, solved by reweighting (each corner weighted by
``1 / (1 + s / c^2)``). Why Cauchy and not Huber: the errors that matter are whole wrong views (a
frame from another moment, a board that moved during a rolling shutter, a corner on the wrong
saddle) several px off; Huber still lets them pull linearly, Cauchy's influence falls off as
1/r. Its non-convexity is harmless here: the per-camera calibration starts the solve well inside
the basin, and good corners (0.05-0.2 px) keep a weight of 0.85-1.

Sparsity. Every corner involves one camera and one board pose, so the normal equations are
``[[U, W], [W^T, V]]`` with ``U`` block-diagonal per camera (15 x 15), ``V`` block-diagonal per
board pose (6 x 6) and ``W`` one 15 x 6 block per (camera, view) pair. Eliminating the board
poses leaves the reduced camera system ``S = U - W V^-1 W^T`` (15 n_cameras square, dense),
solved by Cholesky; the board poses follow by back-substitution. Cost per iteration: linear in the
corners, quadratic in the cameras.
"""

from __future__ import annotations

import numpy as np

#: Scale of the Cauchy loss, px: detection noise is 0.05-0.2 px; a corner 0.5 px off weighs 0.5.
CAUCHY_PX = 0.5
#: Levenberg-Marquardt iteration cap, first damping, and the relative cost change that stops it.
MAX_ITERATIONS = 100
LAMBDA0 = 1e-4
TOLERANCE = 1e-10
N_CAM = 15
#: Indices of the tangential terms p1, p2 among a camera's parameters (the lens model is chosen
#: per camera by their significance: :meth:`JointProblem.tangential_statistics`).
TANGENTIAL = (6, 7)


def rodrigues(w):
    """(n, 3) rotation vectors -> (n, 3, 3) rotation matrices."""
    w = np.asarray(w, dtype=np.float64)
    th = np.linalg.norm(w, axis=1)
    small = th < 1e-12
    k = w / np.where(small, 1.0, th)[:, None]
    K = np.zeros((len(w), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], (1 - np.cos(th))[:, None, None]
    R = np.eye(3) + s * K + c * (K @ K)
    R[small] = np.eye(3) + _skew(w[small])
    return R


def _skew(v):
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return S


class JointProblem:
    """The corners of every (camera, view) pair, laid out as (pairs, slots) arrays.

    Parameters
    ----------
    cams : list of str
    views : list of str
        Every board pose solved for.
    obs : {(camera, view): ((n, 3) float64 board-frame mm, (n, 2) float64 px)}
    free : {camera: (15,) bool}
        Which of the camera's parameters move (intrinsics then pose).
    fixed_view : str or None
        The world board pose, held (else the gauge comes from a camera's fixed pose in ``free``).
    loss_px : float
        Cauchy scale, px.
    """

    def __init__(self, cams, views, obs, free, fixed_view=None, loss_px=CAUCHY_PX):
        self.cams, self.views = list(cams), list(views)
        ci = {c: i for i, c in enumerate(self.cams)}
        vi = {v: i for i, v in enumerate(self.views)}
        keys = sorted(obs, key=lambda k: (vi[k[1]], ci[k[0]]))
        self.keys = keys
        m = max(len(obs[k][0]) for k in keys)
        P = len(keys)
        self.pair_cam = np.array([ci[k[0]] for k in keys], dtype=np.int64)
        self.pair_view = np.array([vi[k[1]] for k in keys], dtype=np.int64)
        self.X = np.zeros((P, m, 3))
        self.uv = np.zeros((P, m, 2))
        self.valid = np.zeros((P, m), dtype=bool)
        for p, k in enumerate(keys):
            o, img = obs[k]
            self.X[p, : len(o)], self.uv[p, : len(o)], self.valid[p, : len(o)] = o, img, True
        self.cam_mask = np.array([np.asarray(free[c], dtype=bool) for c in self.cams], dtype=np.float64)
        self.view_mask = np.ones((len(self.views), 6))
        if fixed_view is not None:
            self.view_mask[vi[fixed_view]] = 0.0
        self.loss_px = float(loss_px)

    # -- residuals and Jacobians ------------------------------------------------------------------

    def project(self, params, jacobians=False):
        """Residuals (P, m, 2) px (0 at empty slots) and, if asked, their Jacobians J_cam
        (P, m, 2, 15) and J_view (P, m, 2, 6)."""
        intr, Rc, tc, Rv, tv = params
        c, v = self.pair_cam, self.pair_view
        Xv = np.einsum("pij,pmj->pmi", Rv[v], self.X)
        Xw = Xv + tv[v][:, None]
        Xr = np.einsum("pij,pmj->pmi", Rc[c], Xw)
        Xc = Xr + tc[c][:, None]
        z = np.where(Xc[..., 2] > 1e-6, Xc[..., 2], 1e-6)
        x, y = Xc[..., 0] / z, Xc[..., 1] / z
        fx, fy, cx, cy, k1, k2, p1, p2, k3 = (intr[c, j][:, None] for j in range(9))
        r2 = x * x + y * y
        rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        res = np.stack([fx * xd + cx, fy * yd + cy], -1) - self.uv
        res[~self.valid] = 0.0
        if not jacobians:
            return res
        drad = k1 + r2 * (2 * k2 + 3 * k3 * r2)  # d rad / d r2
        Jd = np.empty(x.shape + (2, 2))
        Jd[..., 0, 0] = rad + 2 * x * x * drad + 2 * p1 * y + 6 * p2 * x
        Jd[..., 0, 1] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        Jd[..., 1, 0] = 2 * x * y * drad + 2 * p1 * x + 2 * p2 * y
        Jd[..., 1, 1] = rad + 2 * y * y * drad + 6 * p1 * y + 2 * p2 * x
        Jd[..., 0, :] *= fx[..., None]
        Jd[..., 1, :] *= fy[..., None]
        Jp = np.zeros(x.shape + (2, 3))
        Jp[..., 0, 0] = Jp[..., 1, 1] = 1 / z
        Jp[..., 0, 2], Jp[..., 1, 2] = -x / z, -y / z
        A = Jd @ Jp  # d pixel / d Xc, (P, m, 2, 3)
        Jc = np.zeros(x.shape + (2, N_CAM))
        Jc[..., 0, 0], Jc[..., 1, 1] = xd, yd
        Jc[..., 0, 2] = Jc[..., 1, 3] = 1.0
        for j, (gx, gy) in enumerate(
            (
                (x * r2, y * r2),
                (x * r2 * r2, y * r2 * r2),
                (2 * x * y, r2 + 2 * y * y),
                (r2 + 2 * x * x, 2 * x * y),
            )
        ):
            Jc[..., 0, 4 + j], Jc[..., 1, 4 + j] = fx * gx, fy * gy
        r6 = r2 * r2 * r2
        Jc[..., 0, 8], Jc[..., 1, 8] = fx * x * r6, fy * y * r6
        Jc[..., 9:12] = -A @ _skew(Xr)  # exp(w) R X: d/dw = -[R X]x
        Jc[..., 12:15] = A
        B = A @ Rc[c][:, None]  # d pixel / d Xw
        Jv = np.concatenate([-B @ _skew(Xv), B], axis=-1)
        Jc *= self.cam_mask[c][:, None, None, :]
        Jv *= self.view_mask[v][:, None, None, :]
        Jc[~self.valid] = 0.0
        Jv[~self.valid] = 0.0
        return res, Jc, Jv

    def weights(self, res):
        """Cauchy weights (P, m) and the total robust cost of residuals (P, m, 2)."""
        s = np.sum(res**2, axis=-1) / self.loss_px**2
        return 1.0 / (1.0 + s), float(self.loss_px**2 * np.sum(np.log1p(s)))

    def cost(self, params):
        return self.weights(self.project(params))[1]

    # -- the normal equations -----------------------------------------------------------------

    def normal_equations(self, params):
        """Blocks of the reweighted normal equations: U (nc, 15, 15), V (nv, 6, 6),
        W (P, 15, 6), g_cam (nc, 15), g_view (nv, 6) (gradients of half the weighted squares),
        and the cost."""
        res, Jc, Jv = self.project(params, jacobians=True)
        w, cost = self.weights(res)
        P, m = w.shape
        wr = np.repeat(w, 2, axis=1)  # (P, 2m): the weight of both coordinates
        Jc = Jc.reshape(P, 2 * m, N_CAM)
        Jv = Jv.reshape(P, 2 * m, 6)
        r = res.reshape(P, 2 * m)
        wJc = Jc * wr[..., None]
        wJv = Jv * wr[..., None]
        nc, nv = len(self.cams), len(self.views)
        U = np.zeros((nc, N_CAM, N_CAM))
        np.add.at(U, self.pair_cam, np.einsum("pki,pkj->pij", wJc, Jc))
        V = np.zeros((nv, 6, 6))
        np.add.at(V, self.pair_view, np.einsum("pki,pkj->pij", wJv, Jv))
        W = np.einsum("pki,pkj->pij", wJc, Jv)
        gc = np.zeros((nc, N_CAM))
        np.add.at(gc, self.pair_cam, np.einsum("pki,pk->pi", wJc, r))
        gv = np.zeros((nv, 6))
        np.add.at(gv, self.pair_view, np.einsum("pki,pk->pi", wJv, r))
        return U, V, W, gc, gv, cost

    def reduced_system(self, blocks, lam):
        """The damped reduced camera system: ``S`` (15 nc, 15 nc), its right-hand side
        (nc, 15) and the damped board blocks' inverses (nv, 6, 6)."""
        U, V, W, gc, gv, _ = blocks
        nc, nv = len(self.cams), len(self.views)
        U = _damp(U, lam)
        V = _damp(V, lam)
        Vi = spd_inverse(V)
        Y = W @ Vi[self.pair_view]  # (P, 15, 6)
        Wf = np.zeros((nv, nc, N_CAM, 6))
        Yf = np.zeros((nv, nc, N_CAM, 6))
        Wf[self.pair_view, self.pair_cam] = W
        Yf[self.pair_view, self.pair_cam] = Y
        S = -np.einsum("vaik,vbjk->aibj", Yf, Wf).reshape(nc * N_CAM, nc * N_CAM)
        for a in range(nc):
            S[a * N_CAM : (a + 1) * N_CAM, a * N_CAM : (a + 1) * N_CAM] += U[a]
        rhs = -gc + np.einsum("vaik,vk->ai", Yf, gv)
        return 0.5 * (S + S.T), rhs, Vi

    def schur_step(self, blocks, lam):
        """The damped Gauss-Newton step ``(H + lam diag(H)) d = -g`` by the Schur complement over
        the board poses -> (d_cam (nc, 15), d_view (nv, 6))."""
        nc, nv = len(self.cams), len(self.views)
        W, gv = blocks[2], blocks[4]
        S, rhs, Vi = self.reduced_system(blocks, lam)
        dc = cholesky_solve(S, rhs.ravel())
        if dc is None:  # not positive definite (cannot happen with damping, but never crash)
            dc = np.linalg.lstsq(S, rhs.ravel(), rcond=None)[0]
        dc = dc.reshape(nc, N_CAM)
        back = np.zeros((nv, 6))
        np.add.at(back, self.pair_view, np.einsum("pij,pi->pj", W, dc[self.pair_cam]))
        dv = np.einsum("vij,vj->vi", Vi, -gv - back)
        return dc * self.cam_mask, dv * self.view_mask

    # -- the lens model ------------------------------------------------------------------------

    def tangential_statistics(self, params):
        """The Wald statistic of each camera's (p1, p2) at a solution: (nc,) float64, NaN where
        they are held (or the system is singular).

        ``z = p^T C^-1 p / s^2``, with ``C`` the (p1, p2) block of the inverse reduced camera
        system (undamped: the board poses and every other
        parameter re-optimised, so ``z s^2`` is the rise of the weighted squares when p1 = p2 = 0
        is imposed, to second order) and ``s^2`` the weighted squares per degree of freedom.
        Under p1 = p2 = 0 it follows a chi-square of 2 degrees of freedom.
        """
        nc = len(self.cams)
        out = np.full(nc, np.nan)
        free = self.cam_mask[:, TANGENTIAL[0]] > 0
        if not free.any():
            return out
        S, _, _ = self.reduced_system(self.normal_equations(params), 0.0)
        idx = np.array([a * N_CAM + j for a in np.nonzero(free)[0] for j in TANGENTIAL])
        E = np.zeros((len(S), len(idx)))
        E[idx, np.arange(len(idx))] = 1.0
        X = cholesky_solve(S, E)
        if X is None:
            return out
        C = X[idx]
        res = self.project(params)
        w, _ = self.weights(res)
        w = w * self.valid
        dof = 2.0 * np.sum(w) - np.sum(self.cam_mask) - np.sum(self.view_mask)
        s2 = float(np.sum(w * np.sum(res**2, axis=-1))) / max(dof, 1.0)
        for k, a in enumerate(np.nonzero(free)[0]):
            (c11, c12), (c21, c22) = C[2 * k : 2 * k + 2, 2 * k : 2 * k + 2]
            p1, p2 = params[0][a, TANGENTIAL[0]], params[0][a, TANGENTIAL[1]]
            det = c11 * c22 - c12 * c21
            if det > 0 and s2 > 0:
                out[a] = (c22 * p1 * p1 - (c12 + c21) * p1 * p2 + c11 * p2 * p2) / det / s2
        return out

    # -- parameters -----------------------------------------------------------------------------

    @staticmethod
    def apply(params, dc, dv):
        """Parameters moved by a step (new arrays; the old ones untouched)."""
        intr, Rc, tc, Rv, tv = params
        return (
            intr + dc[:, :9],
            rodrigues(dc[:, 9:12]) @ Rc,
            tc + dc[:, 12:15],
            rodrigues(dv[:, :3]) @ Rv,
            tv + dv[:, 3:6],
        )


def spd_inverse(V):
    """Inverses of symmetric positive definite matrices (n, k, k) by a batched Cholesky
    factorisation in plain numpy (:func:`cholesky_solve` says why not LAPACK's)."""
    k = V.shape[1]
    L = np.zeros_like(V)
    for j in range(k):
        d = V[:, j, j] - np.sum(L[:, j, :j] ** 2, axis=1)
        L[:, j, j] = np.sqrt(np.maximum(d, 1e-300))
        off = V[:, j + 1 :, j] - np.einsum("nik,nk->ni", L[:, j + 1 :, :j], L[:, j, :j])
        L[:, j + 1 :, j] = off / L[:, j, j][:, None]
    Li = np.zeros_like(V)  # L^-1, lower triangular, by forward substitution
    for i in range(k):
        Li[:, i, i] = 1.0 / L[:, i, i]
        for j in range(i):
            Li[:, i, j] = -np.sum(L[:, i, j:i] * Li[:, j:i, j], axis=1) / L[:, i, i]
    return np.einsum("nki,nkj->nij", Li, Li)


def cholesky_solve(A, b):
    """Solve ``A x = b`` for a symmetric positive definite ``A`` ((n, n), n ~ 100; ``b`` (n,) or
    (n, k)) by a Cholesky factorisation in plain numpy, in a fixed order of operations: LAPACK's
    through a threaded BLAS rounds differently with the thread count, and the solve must not.
    None if ``A`` is not positive definite."""
    n = len(A)
    L = np.zeros_like(A)
    for j in range(n):
        d = A[j, j] - np.sum(L[j, :j] ** 2)
        if not d > 0:
            return None
        L[j, j] = np.sqrt(d)
        L[j + 1 :, j] = (A[j + 1 :, j] - np.sum(L[j + 1 :, :j] * L[j, :j], axis=1)) / L[j, j]
    b = np.asarray(b, dtype=np.float64)
    B = b.reshape(n, -1)
    y = np.zeros_like(B)
    for i in range(n):
        y[i] = (B[i] - np.sum(L[i, :i, None] * y[:i], axis=0)) / L[i, i]
    x = np.zeros_like(B)
    for i in range(n - 1, -1, -1):
        x[i] = (y[i] - np.sum(L[i + 1 :, i, None] * x[i + 1 :], axis=0)) / L[i, i]
    return x.reshape(b.shape)


def _damp(H, lam):
    d = np.diagonal(H, axis1=1, axis2=2)
    out = H.copy()
    idx = np.arange(H.shape[1])
    out[:, idx, idx] += lam * d + np.where(d > 0, 1e-12 * (1 + d), 1.0)
    return out


def solve_joint(problem, params, iterations=MAX_ITERATIONS, progress=None):
    """Levenberg-Marquardt on :class:`JointProblem` from ``params`` -> (params, iterations done).

    ``params`` = (intrinsics (nc, 9), R_cam (nc, 3, 3), t_cam (nc, 3), R_view (nv, 3, 3),
    t_view (nv, 3)). ``progress(i, iterations, cost)`` is called after every iteration.
    """
    lam = LAMBDA0
    blocks = problem.normal_equations(params)
    cost = blocks[-1]
    done = 0
    for done in range(1, iterations + 1):
        accepted = False
        for _try in range(12):
            dc, dv = problem.schur_step(blocks, lam)
            trial = problem.apply(params, dc, dv)
            c2 = problem.cost(trial)
            if np.isfinite(c2) and c2 < cost:
                accepted = True
                break
            lam *= 10.0
        if progress is not None:
            progress(done, iterations, min(cost, c2) if accepted else cost)
        if not accepted:
            break
        rel = (cost - c2) / max(cost, 1e-300)
        params, cost = trial, c2
        lam = max(lam / 3.0, 1e-12)
        if rel < TOLERANCE:
            break
        blocks = problem.normal_equations(params)
    return params, done
