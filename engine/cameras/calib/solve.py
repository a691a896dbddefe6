"""Calibration: intrinsics per camera (``cv2.calibrateCamera`` with outlier rejection), the
first guess of every pose by chaining through shared views, the joint refinement, and the
change of world frame. Units mm and px; frames as in :mod:`engine.cameras.calib`.
"""

from __future__ import annotations

import cv2
import numpy as np

from ...errors import CalibrationError
from ..camera import make_camera
from .board import Board
from .bundle import _bundle, _rodrigues
from .detect import Detection
from .report import CalibrationResult, CameraReport

#: Fewest ChArUco corners for a view to count: 6 points pin a planar pose with some redundancy.
DEFAULT_MIN_CORNERS = 6
#: Fewest views per camera for intrinsics: 3 tilted views fix fx, fy, cx, cy and the distortion.
DEFAULT_MIN_VIEWS = 3
#: A corner whose error exceeds this many times the camera's median error is an outlier ...
OUTLIER_FACTOR = 4.0
#: ... if it also exceeds this, px (refined corners on sharp images are good to ~0.05-0.1 px).
OUTLIER_MIN_PX = 0.3
#: Rounds of outlier rejection and recalibration per camera.
OUTLIER_ROUNDS = 4


def _check_detections(detections, sizes, board):
    if not isinstance(detections, dict) or not detections:
        raise CalibrationError("no cameras to calibrate")
    for cam, views in detections.items():
        if cam not in sizes:
            raise CalibrationError(f"camera {cam!r}: image size unknown")
        for view, d in views.items():
            if d.corners.shape != (len(d.ids), 2) or not np.isfinite(d.corners).all():
                raise CalibrationError(
                    f"camera {cam!r} view {view}: corners must be (n, 2) finite pixels "
                    "(NaN or a shape mismatch in the detections)"
                )
            if len(d.ids) and (d.ids.min() < 0 or d.ids.max() >= board.n_corners):
                raise CalibrationError(
                    f"camera {cam!r} view {view}: corner id outside the board's "
                    f"0..{board.n_corners - 1}; is --board the printed board?"
                )


def check_counts(min_corners, min_views, every: int = 1) -> None:
    """Refuse counts that cannot be met: a view needs at least 4 corners (a homography), a camera
    at least 1 view, ``every`` is a positive step (raises :class:`CalibrationError`)."""
    for name, v, lo in (("min_corners", min_corners, 4), ("min_views", min_views, 1), ("every", every, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise CalibrationError(f"{name} must be an integer >= {lo}, got {v!r}")


def _intrinsics(name, views, size, obj, flags, min_views, min_corners):
    """calibrateCamera on one camera's views, rejecting outlier corners and views.

    Rounds of: calibrate; drop corners whose reprojection error exceeds
    max(:data:`OUTLIER_MIN_PX`, :data:`OUTLIER_FACTOR` x the camera's median error) (a
    foreshortened corner the refinement moved to the wrong saddle); drop views left with fewer
    than ``min_corners``; until nothing changes (at most :data:`OUTLIER_ROUNDS`).

    Returns
    -------
    (K, dist (5,), {view: (R, t) board -> camera}, {view: Detection kept}, rms px, [dropped views])
    """
    views = dict(views)
    dropped = []
    for _round in range(OUTLIER_ROUNDS):
        keys = sorted(views)
        if len(keys) < min_views:
            raise CalibrationError(
                f"camera {name!r}: the board was found in only {len(keys)} usable views; intrinsics need "
                f"at least {min_views}: capture more views with the board filling much of the frame, tilted "
                "in different directions (up to about 50 degrees)"
            )
        op = [obj[views[k].ids].astype(np.float32).reshape(-1, 1, 3) for k in keys]
        ip = [views[k].corners.astype(np.float32).reshape(-1, 1, 2) for k in keys]
        try:
            rms, K, dist, rv, tv = cv2.calibrateCamera(op, ip, size, None, None, flags=flags)
        except cv2.error as e:
            raise CalibrationError(
                f"camera {name!r}: OpenCV could not calibrate ({e.err}); the views may "
                "all show the board at the same angle: add tilted views"
            ) from None
        poses, errs = {}, {}
        for k, o, i, r, t in zip(keys, op, ip, rv, tv):
            proj, _ = cv2.projectPoints(o, r, t, K, dist)
            errs[k] = np.linalg.norm((proj - i).reshape(-1, 2), axis=1)
            poses[k] = (_rodrigues(r), np.asarray(t, dtype=np.float64).ravel())
        thr = max(OUTLIER_MIN_PX, OUTLIER_FACTOR * float(np.median(np.concatenate(list(errs.values())))))
        changed = False
        for k in keys:
            keep = errs[k] <= thr
            if keep.all():
                continue
            changed = True
            if keep.sum() < min_corners:
                del views[k]
                dropped.append(k)
            else:
                views[k] = Detection(views[k].ids[keep], views[k].corners[keep])
        if not changed:
            break
    if not np.isfinite(K).all() or not np.isfinite(dist).all():
        raise CalibrationError(f"camera {name!r}: calibration diverged (NaN); add views at varied tilts")
    poses = {k: poses[k] for k in views}
    return K, dist.ravel()[:5], poses, views, float(rms), sorted(dropped)


def _pose_inv(R, t):
    return R.T, -R.T @ t


def _chain(cams, views_by_cam, poses, world):
    """Breadth-first first guess: {cam: (R, t) world->cam}, {view: (R, t) board->world}."""
    cam_pose, view_pose = {}, {}
    if world[0] == "camera":
        cam_pose[world[1]] = (np.eye(3), np.zeros(3))
    else:
        view_pose[world[1]] = (np.eye(3), np.zeros(3))
    changed = True
    while changed:
        changed = False
        for c in cams:
            for v in sorted(views_by_cam[c]):
                Rcv, tcv = poses[c][v]  # board at v -> camera c
                if c in cam_pose and v not in view_pose:
                    Rc, tc = cam_pose[c]
                    Ri, ti = _pose_inv(Rc, tc)
                    view_pose[v] = (Ri @ Rcv, Ri @ tcv + ti)
                    changed = True
                elif v in view_pose and c not in cam_pose:
                    Rv, tv = view_pose[v]
                    Ri, ti = _pose_inv(Rv, tv)
                    cam_pose[c] = (Rcv @ Ri, Rcv @ ti + tcv)
                    changed = True
    return cam_pose, view_pose


def calibrate(
    detections,
    sizes,
    board: Board,
    world: str = "board",
    world_view: str | None = None,
    min_corners: int = DEFAULT_MIN_CORNERS,
    min_views: int = DEFAULT_MIN_VIEWS,
    fix_k3: bool = True,
    zero_distortion: bool = False,
    refine_intrinsics: bool = False,
) -> CalibrationResult:
    """Intrinsics per camera, then every camera in one world frame, refined jointly.

    Parameters
    ----------
    detections : {camera: {view_id: Detection}}
        From :func:`detect_folder` (or :func:`detect` per image).
    sizes : {camera: (width, height)}
    board : Board
    world : {"board", "camera:<name>"}
        World frame (the package doc); ``world_view`` picks the board's view (default: the earliest
        view seen by the most cameras).
    min_corners, min_views : int
        A view needs ``min_corners`` corners; a camera needs ``min_views`` such views.
    fix_k3 : bool
        Keep k3 = 0 (webcams and phones rarely need it; it overfits with few views).
    zero_distortion : bool
        Assume distortion-free cameras (undistorted or synthetic images).
    refine_intrinsics : bool
        Refine the intrinsics in the joint refinement too (default: fixed per camera).

    Returns
    -------
    CalibrationResult
    """
    check_counts(min_corners, min_views)
    _check_detections(detections, sizes, board)
    obj = board.object_points()
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    if zero_distortion:
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    cams = sorted(detections)
    reports, K, dist, poses, kept = {}, {}, {}, {}, {}
    for c in cams:
        good = {v: d for v, d in detections[c].items() if len(d.ids) >= min_corners}
        if not good:
            best = max((len(d.ids) for d in detections[c].values()), default=0)
            raise CalibrationError(
                f"camera {c!r}: the board was not found in any of its {len(detections[c])} views (at most "
                f"{best} corners seen, {min_corners} needed); check that --board matches the printed "
                "board (squares, dictionary), and that the board is in focus, evenly lit and fills a "
                "good part of the frame"
            )
        K[c], dist[c], poses[c], kept[c], rms, dropped = _intrinsics(
            c, good, sizes[c], obj, flags, min_views, min_corners
        )
        reports[c] = CameraReport(
            c,
            len(detections[c]),
            len(kept[c]),
            int(sum(len(d.ids) for d in kept[c].values())),
            rms,
            dropped=dropped,
        )
    views_by_cam = {c: set(poses[c]) for c in cams}
    if world == "board":
        all_views = sorted(set().union(*views_by_cam.values()))
        if world_view is None:
            world_view = max(
                all_views, key=lambda v: (sum(v in s for s in views_by_cam.values()), -all_views.index(v))
            )
        elif world_view not in all_views:
            raise CalibrationError(
                f"world view {world_view!r} is not a usable view of any camera; "
                f"usable views: {', '.join(all_views[:10])}"
            )
        anchor = ("board", world_view)
    elif isinstance(world, str) and world.startswith("camera:"):
        name = world.split(":", 1)[1]
        if name not in cams:
            raise CalibrationError(f"world camera {name!r} is not one of {', '.join(cams)}")
        anchor = ("camera", name)
    else:
        raise CalibrationError(f"world must be 'board' or 'camera:<name>', got {world!r}")
    cam_pose, view_pose = _chain(cams, views_by_cam, poses, anchor)
    lost = [c for c in cams if c not in cam_pose]
    if lost:
        raise CalibrationError(
            f"camera {lost[0]!r} never sees the board in a view shared with the cameras linked to the "
            f"world ({', '.join(c for c in cams if c in cam_pose)}): capture views where the board is "
            "seen by it and at least one other camera at the same moment"
        )
    obs = {}
    for c in cams:
        for v in sorted(views_by_cam[c]):
            if v in view_pose:
                d = kept[c][v]
                obs[(c, v)] = (obj[d.ids], d.corners)
    intr = {c: np.concatenate([[K[c][0, 0], K[c][1, 1], K[c][0, 2], K[c][1, 2]], dist[c]]) for c in cams}
    cam_pose, view_pose, intr, by_cam = _bundle(
        cams, obs, cam_pose, view_pose, intr, anchor, refine_intrinsics and not zero_distortion, fix_k3
    )
    out = []
    for c in cams:
        i = intr[c]
        Kc = [[i[0], 0, i[2]], [0, i[1], i[3]], [0, 0, 1]]
        R, t = cam_pose[c]
        U, _, Vt = np.linalg.svd(R)  # re-orthonormalise after the refinement's increments
        out.append(make_camera(c, int(sizes[c][0]), int(sizes[c][1]), Kc, U @ Vt, t, i[4:9]))
        r = by_cam[c].reshape(-1, 2)
        reports[c].joint_rms_px = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    allr = np.concatenate([by_cam[c] for c in cams]).reshape(-1, 2)
    return CalibrationResult(
        out,
        [reports[c] for c in cams],
        f"{anchor[0]}:{anchor[1]}",
        view_pose,
        float(np.sqrt(np.mean(np.sum(allr**2, axis=1)))),
    )


def change_world(cameras, R, t) -> list:
    """Cameras re-expressed in a new world: ``X_old = R @ X_new + t`` ((3, 3), (3,) mm)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    return [make_camera(c.name, c.width, c.height, c.K, c.R @ R, c.R @ t + c.t, c.dist) for c in cameras]
