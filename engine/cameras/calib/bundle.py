"""The dense refinement of a calibration, the default before the sparse joint solve of
:mod:`.sparse` and kept as its baseline (``calibrate(method="dense")``, ``bench calib``):
Levenberg-Marquardt on every corner's reprojection residual (px), Huber-weighted, with
block-wise numeric Jacobians and the whole normal matrix solved densely.

Poses are (R (3, 3), t (3,) mm) pairs; camera poses map world -> camera, board poses board ->
world. Intrinsics are the vector ``[fx, fy, cx, cy, k1, k2, p1, p2, k3]`` (OpenCV's model).
"""

from __future__ import annotations

import cv2
import numpy as np

#: Huber threshold of the joint refinement, px: residuals beyond it count linearly.
HUBER_PX = 1.0


def _rodrigues(v):
    return cv2.Rodrigues(np.asarray(v, dtype=np.float64).reshape(3, 1))[0]


def _project(obj, R, t, intr):
    """(n, 3) points through pose (R, t) and intrinsics [fx, fy, cx, cy, k1, k2, p1, p2, k3] -> (n, 2)."""
    pc = obj @ R.T + t
    z = np.where(pc[:, 2] > 1e-9, pc[:, 2], 1e-9)
    x, y = pc[:, 0] / z, pc[:, 1] / z
    k1, k2, p1, p2, k3 = intr[4:9]
    r2 = x * x + y * y
    rad = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([intr[0] * xd + intr[2], intr[1] * yd + intr[3]])


def _compose(cp, vp):
    """Board -> camera of a camera pose (world -> camera) and a board pose (board -> world)."""
    return cp[0] @ vp[0], cp[0] @ vp[1] + cp[1]


def _apply(pose, delta):
    R, t = pose
    return _rodrigues(delta[:3]) @ R, t + delta[3:6]


def _bundle(cams, obs, cam_pose, view_pose, intr, world, refine_intrinsics, fix_k3, iterations=50):
    """Joint Levenberg-Marquardt refinement; returns (cam_pose, view_pose, intr, residuals by cam)."""
    views = sorted(view_pose)
    free_cams = [c for c in cams if not (world[0] == "camera" and c == world[1])]
    free_views = [v for v in views if not (world[0] == "board" and v == world[1])]
    n_intr = (8 if fix_k3 else 9) if refine_intrinsics else 0
    col = {}
    n = 0
    for c in free_cams:
        col[("c", c)] = n
        n += 6
    for v in free_views:
        col[("v", v)] = n
        n += 6
    for c in cams:
        if n_intr:
            col[("i", c)] = n
            n += n_intr

    def pair_res(c, v, cp, vp, ic):
        o, img = obs[(c, v)]
        return (_project(o, *_compose(cp, vp), ic) - img).ravel()

    def all_res(cp, vp, it):
        return {k: pair_res(k[0], k[1], cp[k[0]], vp[k[1]], it[k[0]]) for k in obs}

    lam = 1e-3
    res = all_res(cam_pose, view_pose, intr)
    for _ in range(iterations):
        r_all = np.concatenate([res[k] for k in obs])
        a = np.abs(r_all)
        w_all = np.where(a <= HUBER_PX, 1.0, HUBER_PX / np.maximum(a, 1e-12))
        cost = float(np.sum(w_all * r_all**2))
        H = np.zeros((n, n))
        g = np.zeros(n)
        pos = 0
        for k in obs:
            c, v = k
            r = res[k]
            w = w_all[pos : pos + len(r)]
            pos += len(r)
            blocks = []
            if ("c", c) in col:
                blocks.append(("c", col[("c", c)], 6))
            if ("v", v) in col:
                blocks.append(("v", col[("v", v)], 6))
            if n_intr:
                blocks.append(("i", col[("i", c)], n_intr))
            J = np.zeros((len(r), n))
            for kind, start, size in blocks:
                for j in range(size):
                    h = 1e-6 if kind != "i" else 1e-6 * max(1.0, abs(intr[c][j]))
                    d = np.zeros(size)
                    d[j] = h
                    cp, vp, ic = cam_pose[c], view_pose[v], intr[c]
                    if kind == "c":
                        cp = _apply(cp, d)
                    elif kind == "v":
                        vp = _apply(vp, d)
                    else:
                        ic = ic.copy()
                        ic[:n_intr] += d
                    J[:, start + j] = (pair_res(c, v, cp, vp, ic) - r) / h
            Jw = J * w[:, None]
            H += Jw.T @ J
            g += Jw.T @ r
        improved = False
        for _try in range(10):
            A = H + lam * np.diag(np.maximum(np.diag(H), 1e-9))
            try:
                step = -np.linalg.solve(A, g)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            cp2 = {
                c: (
                    _apply(cam_pose[c], step[col[("c", c)] : col[("c", c)] + 6])
                    if ("c", c) in col
                    else cam_pose[c]
                )
                for c in cams
            }
            vp2 = {
                v: (
                    _apply(view_pose[v], step[col[("v", v)] : col[("v", v)] + 6])
                    if ("v", v) in col
                    else view_pose[v]
                )
                for v in views
            }
            it2 = {}
            for c in cams:
                ic = intr[c].copy()
                if n_intr:
                    ic[:n_intr] += step[col[("i", c)] : col[("i", c)] + n_intr]
                it2[c] = ic
            res2 = all_res(cp2, vp2, it2)
            r2 = np.concatenate([res2[k] for k in obs])
            a2 = np.abs(r2)
            cost2 = float(np.sum(np.where(a2 <= HUBER_PX, r2**2, 2 * HUBER_PX * a2 - HUBER_PX**2)))
            cost1 = float(np.sum(np.where(a <= HUBER_PX, r_all**2, 2 * HUBER_PX * a - HUBER_PX**2)))
            if cost2 < cost1:
                cam_pose, view_pose, intr, res = cp2, vp2, it2, res2
                lam = max(lam / 3, 1e-9)
                improved = True
                break
            lam *= 10
        if not improved or np.abs(step).max() < 1e-10 or cost < 1e-18:
            break
    by_cam = {c: np.concatenate([res[k] for k in obs if k[0] == c]) for c in cams}
    return cam_pose, view_pose, intr, by_cam
