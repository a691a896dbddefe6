"""Calibration of fisheye cameras (OpenCV's fisheye model, :mod:`engine.cameras.fisheye`).

Units mm and px; frames as in :mod:`engine.cameras.calib`. (1) Per camera ``cv2.fisheye.calibrate``
(fx, fy, cx, cy and k1..k4, no skew) on its board views, with one round of outlier-corner
rejection (the pinhole calibration's rule and code, :func:`.percam.drop_outlier_corners`).
(2) The board pose of every view from that calibration. (3) A breadth-first walk over views seen
by two cameras chains the poses into every camera's pose in the world frame (the pinhole
calibration's :func:`.solve._chain_all`, with its checks of the input and its world anchor).
(4) A joint refinement of every camera pose, board pose and (by default) every camera's
intrinsics: Levenberg-Marquardt on the pixel residuals through the fisheye model, Huber-weighted
(:data:`HUBER_PX`), numeric Jacobians per observation, each step solved by the Schur complement
over the board poses (dense over the cameras' unknowns, 6 x 6 blocks per board pose); at most
:data:`MAX_VIEWS` views a camera are kept (spread evenly over the view ids).
"""

from __future__ import annotations

import cv2
import numpy as np

from ...errors import CalibrationError
from ...model.rotations import rotation_vector
from ..camera import make_camera
from ..fisheye import project_fisheye
from .percam import drop_outlier_corners
from .solve import _anchor, _chain_all, _check_detections, check_counts

#: Residuals over this are down-weighted (Huber), px: well above refined-corner noise.
HUBER_PX = 1.0
#: Views a camera keeps (the refinement's cost grows with the views: numeric Jacobians).
MAX_VIEWS = 300
#: Levenberg-Marquardt iterations of the joint refinement.
ITERATIONS = 30
_FLAGS = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-10)


def fisheye_intrinsics(name, op, ip, size):
    """``cv2.fisheye.calibrate`` of one camera -> (K (3, 3), D (4,)); views as lists of (n, 1, 3)
    and (n, 1, 2) float arrays."""
    K, D, _, _ = _calibrate(name, op, ip, size)
    return K, D


def _calibrate(name, op, ip, size):
    op = [np.asarray(o, np.float64).reshape(-1, 1, 3) for o in op]
    ip = [np.asarray(i, np.float64).reshape(-1, 1, 2) for i in ip]
    try:
        _, K, D, rv, tv = cv2.fisheye.calibrate(
            op, ip, tuple(size), None, None, flags=_FLAGS, criteria=_CRITERIA
        )
    except cv2.error as e:
        raise CalibrationError(
            f"camera {name!r}: OpenCV could not calibrate the fisheye ({e.err}); add views with the "
            "board tilted in different directions and reaching the image corners"
        ) from None
    if not (np.isfinite(K).all() and np.isfinite(D).all()):
        raise CalibrationError(f"camera {name!r}: fisheye calibration diverged (NaN); add varied views")
    return K, D.ravel(), rv, tv


def _per_camera(name, views, size, obj, min_views, min_corners):
    """(K, D, {view: (R, t) board -> camera}, {view: Detection kept}, rms px, dropped views)."""
    views = dict(views)
    dropped = []
    for rnd in range(2):
        keys = sorted(views)
        if len(keys) < min_views:
            raise CalibrationError(
                f"camera {name!r}: the board was found in only {len(keys)} usable views; a fisheye needs "
                f"at least {min_views}: capture more, tilted, reaching the image corners"
            )
        K, D, rv, tv = _calibrate(
            name, [obj[views[k].ids] for k in keys], [views[k].corners for k in keys], size
        )
        poses, errs = {}, {}
        for k, r, t in zip(keys, rv, tv):
            R = cv2.Rodrigues(r)[0]
            t = np.asarray(t, np.float64).ravel()
            poses[k] = (R, t)
            uv = project_fisheye(obj[views[k].ids], R, t, K, D)
            errs[k] = np.linalg.norm(uv - views[k].corners, axis=1)
        all_err = np.concatenate(list(errs.values()))
        rms = float(np.sqrt(np.mean(all_err**2)))
        if rnd == 1:
            break
        views, gone, changed = drop_outlier_corners(views, errs, min_corners)
        dropped += gone
        if not changed:
            break
    return K, D, {k: poses[k] for k in views}, views, rms, sorted(dropped)


def _refine(obs, cam_pose, view_pose, intr, anchor, refine_intrinsics=True):
    """Joint LM over camera and board poses, and the intrinsics unless fixed -> (cam_pose,
    view_pose, intr, residuals per camera (n, 2) px)."""
    cams = sorted(cam_pose)
    views = sorted(view_pose)
    state = {("c", c): cam_pose[c] for c in cams} | {("v", v): view_pose[v] for v in views}
    state |= {("i", c): np.r_[intr[c][0][[0, 1, 0, 1], [0, 1, 2, 2]], intr[c][1]] for c in cams}
    fixed = ("c" if anchor[0] == "camera" else "v", anchor[1])  # the world's anchor
    side = [k for k in state if k[0] == "c" and k != fixed]  # camera-side unknowns, then views
    if refine_intrinsics:
        side += [("i", c) for c in cams]
    size = {k: 8 if k[0] == "i" else 6 for k in side}
    start, Pc = {}, 0
    for k in side:
        start[k], Pc = Pc, Pc + size[k]
    free_v = [v for v in views if ("v", v) != fixed]
    vidx = {v: n for n, v in enumerate(free_v)}
    nv = len(free_v)

    def moved(key, value, d):
        if key[0] == "i":
            return value + d
        R, t = value
        return rotation_vector(d[:3]) @ R, t + d[3:]

    def project(st, c, v):
        Rc, tc = st[("c", c)]
        Rv, tv = st[("v", v)]
        i = st[("i", c)]
        K = np.array([[i[0], 0, i[2]], [0, i[1], i[3]], [0, 0, 1.0]])
        return (project_fisheye(obs[(c, v)][0], Rc @ Rv, Rc @ tv + tc, K, i[4:]) - obs[(c, v)][1]).ravel()

    def residuals(st):
        return {k: project(st, *k) for k in obs}

    def cost(res):
        e = np.linalg.norm(np.concatenate(list(res.values())).reshape(-1, 2), axis=1)
        return float(np.sum(np.where(e <= HUBER_PX, e**2, 2 * HUBER_PX * e - HUBER_PX**2)))

    lam, h = 1e-3, 1e-7
    res = residuals(state)
    cur = cost(res)
    for _ in range(ITERATIONS):
        # normal equations in blocks: cameras (dense), cameras x views, views (6 x 6 each)
        Acc, gc = np.zeros((Pc, Pc)), np.zeros(Pc)
        Acv, Avv, gv = np.zeros((Pc, nv, 6)), np.zeros((nv, 6, 6)), np.zeros((nv, 6))
        for (c, v), r in res.items():
            e = np.linalg.norm(r.reshape(-1, 2), axis=1)
            w = np.repeat(np.where(e <= HUBER_PX, 1.0, HUBER_PX / np.maximum(e, 1e-12)), 2)
            blocks = []
            for key in (("c", c), ("i", c), ("v", v)):
                if key not in start and not (key[0] == "v" and key[1] in vidx):
                    continue
                n = 8 if key[0] == "i" else 6
                J = np.empty((len(r), n))
                for j in range(n):
                    d = np.zeros(n)
                    d[j] = h * (abs(state[key][j]) + 1.0) if key[0] == "i" else h
                    trial = dict(state)
                    trial[key] = moved(key, state[key], d)
                    J[:, j] = (project(trial, c, v) - r) / d[j]
                blocks.append((key, J))
            wJ = [(key, w[:, None] * J) for key, J in blocks]
            for (ka, Ja), (_, WJa) in zip(blocks, wJ):
                if ka[0] == "v":
                    k = vidx[ka[1]]
                    gv[k] += WJa.T @ r
                    Avv[k] += Ja.T @ WJa
                    continue
                a = start[ka]
                gc[a : a + Ja.shape[1]] += WJa.T @ r
                for kb, Jb in blocks:
                    if kb[0] == "v":
                        Acv[a : a + Ja.shape[1], vidx[kb[1]]] += WJa.T @ Jb
                    else:
                        b = start[kb]
                        Acc[a : a + Ja.shape[1], b : b + Jb.shape[1]] += WJa.T @ Jb
        done = False
        while True:
            try:  # Levenberg-Marquardt step by the Schur complement over the board poses
                Vd = Avv + lam * (Avv * np.eye(6) + 1e-9 * np.eye(6))
                Vinv = np.linalg.inv(Vd)
                W = np.einsum("pvi,vij->pvj", Acv, Vinv)
                S = Acc + lam * np.diag(np.diag(Acc) + 1e-9) - np.einsum("pvj,qvj->pq", W, Acv)
                dc = np.linalg.solve(S, -gc + np.einsum("pvj,vj->p", W, gv)) if Pc else np.zeros(0)
                dv = np.einsum("vij,vj->vi", Vinv, -gv - np.einsum("pvi,p->vi", Acv, dc))
            except np.linalg.LinAlgError:
                dc = None
            if dc is not None:
                trial = dict(state)
                for k in side:
                    trial[k] = moved(k, state[k], dc[start[k] : start[k] + size[k]])
                for v, n in vidx.items():
                    trial[("v", v)] = moved(("v", v), state[("v", v)], dv[n])
                tres = residuals(trial)
                tcost = cost(tres)
                if tcost < cur:
                    done = cur - tcost < 1e-10 * max(cur, 1e-12)
                    state, res, cur, lam = trial, tres, tcost, max(lam / 3, 1e-9)
                    break
            lam *= 4
            if lam > 1e8:
                done = True
                break
        if done:
            break
    by_cam = {c: np.concatenate([res[k].reshape(-1, 2) for k in res if k[0] == c]) for c in cams}
    out_intr = {}
    for c in cams:
        i = state[("i", c)]
        out_intr[c] = (np.array([[i[0], 0, i[2]], [0, i[1], i[3]], [0, 0, 1.0]]), i[4:].copy())
    return {c: state[("c", c)] for c in cams}, {v: state[("v", v)] for v in views}, out_intr, by_cam


def calibrate_fisheye(
    detections,
    sizes,
    board,
    world="board",
    world_view=None,
    min_corners=6,
    min_views=3,
    refine_intrinsics=True,
):
    """Fisheye cameras from ChArUco views (module doc) -> :class:`CalibrationResult`.

    Parameters as :func:`engine.cameras.calib.calibrate` (``world``, ``world_view``,
    ``min_corners``, ``min_views``); ``refine_intrinsics=False`` keeps each camera's own
    calibration in the joint refinement. The cameras come back with ``lens="fisheye"``."""
    from .report import CalibrationResult, CameraReport

    check_counts(min_corners, min_views)
    _check_detections(detections, sizes, board)
    obj = board.object_points()
    cams = sorted(detections)
    intr, poses, kept, reports = {}, {}, {}, {}
    for c in cams:
        good = {v: d for v, d in detections[c].items() if len(d.ids) >= min_corners}
        if len(good) > MAX_VIEWS:
            keys = sorted(good)
            good = {keys[i]: good[keys[i]] for i in np.linspace(0, len(keys) - 1, MAX_VIEWS).astype(int)}
        K, D, poses[c], kept[c], rms, dropped = _per_camera(c, good, sizes[c], obj, min_views, min_corners)
        intr[c] = (K, D)
        reports[c] = CameraReport(
            name=c,
            images=len(detections[c]),
            views=len(kept[c]),
            corners=int(sum(len(d.ids) for d in kept[c].values())),
            rms_px=rms,
            dropped=dropped,
        )
    anchor = _anchor(world, world_view, cams, {c: set(poses[c]) for c in cams})
    cam_pose, view_pose = _chain_all(cams, poses, anchor)
    obs = {
        (c, v): (obj[kept[c][v].ids], kept[c][v].corners)
        for c in cams
        for v in sorted(poses[c])
        if v in view_pose
    }
    cam_pose, view_pose, intr, by_cam = _refine(obs, cam_pose, view_pose, intr, anchor, refine_intrinsics)
    out = []
    for c in cams:
        K, D = intr[c]
        R, t = cam_pose[c]
        U, _, Vt = np.linalg.svd(R)
        Kc = [[K[0, 0], 0.0, K[0, 2]], [0.0, K[1, 1], K[1, 2]], [0.0, 0.0, 1.0]]
        out.append(
            make_camera(c, int(sizes[c][0]), int(sizes[c][1]), Kc, U @ Vt, t, lens="fisheye", fisheye_dist=D)
        )
        reports[c].joint_rms_px = float(np.sqrt(np.mean(np.sum(by_cam[c] ** 2, axis=1))))
    allr = np.concatenate([by_cam[c] for c in cams])
    return CalibrationResult(
        out,
        [reports[c] for c in cams],
        f"{anchor[0]}:{anchor[1]}",
        view_pose,
        float(np.sqrt(np.mean(np.sum(allr**2, axis=1)))),
    )
