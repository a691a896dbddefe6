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
from .bundle import _bundle, _compose, _project
from .joint import TANGENTIAL_ALPHA, joint_refine
from .percam import DEFAULT_INIT_VIEWS, _intrinsics, _pose_views, _spans
from .progress import checkpoint
from .quality import camera_quality, shared_counts
from .report import CalibrationResult, CameraReport
from .select import select_views
from .sparse import CAUCHY_PX

#: Fewest ChArUco corners for a view to count: 6 points pin a planar pose with some redundancy.
DEFAULT_MIN_CORNERS = 6
#: Fewest views per camera for intrinsics: 3 tilted views fix fx, fy, cx, cy and the distortion.
DEFAULT_MIN_VIEWS = 3


def _check_detections(detections, sizes, board):
    """Refuse detections :func:`calibrate` (and :mod:`.fisheye`) cannot use: no cameras, a camera
    without an image size, corners not (n, 2) finite, corner ids off the board."""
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


def _pose_inv(R, t):
    return R.T, -R.T @ t


def _chain(cams, poses, world):
    """Breadth-first first guess from each camera's board poses ``poses`` {cam: {view: (R, t)
    board -> camera}} and the world anchor ``world`` (("camera", name) or ("board", view)):
    {cam: (R, t) world->cam}, {view: (R, t) board->world} of those linked to it. Shared by the
    pinhole and the fisheye calibration (:mod:`.fisheye`)."""
    cam_pose, view_pose = {}, {}
    if world[0] == "camera":
        cam_pose[world[1]] = (np.eye(3), np.zeros(3))
    else:
        view_pose[world[1]] = (np.eye(3), np.zeros(3))
    changed = True
    while changed:
        changed = False
        for c in cams:
            for v in sorted(poses[c]):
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


def _chain_all(cams, poses, anchor):
    """:func:`_chain`, refusing a camera it cannot link to the world (:class:`CalibrationError`)."""
    cam_pose, view_pose = _chain(cams, poses, anchor)
    lost = [c for c in cams if c not in cam_pose]
    if lost:
        raise CalibrationError(
            f"camera {lost[0]!r} never sees the board in a view shared with the cameras linked to the "
            f"world ({', '.join(c for c in cams if c in cam_pose)}): capture views where the board is "
            "seen by it and at least one other camera at the same moment"
        )
    return cam_pose, view_pose


#: Refinements of :func:`calibrate`: the sparse joint bundle adjustment (default, :mod:`.sparse`),
#: the dense refinement of before (``"dense"``, :mod:`.bundle`: extrinsics and board poses, the
#: intrinsics too with ``refine_intrinsics``; kept as the benchmark's baseline), or none
#: (``"init"``: per-camera intrinsics and chained poses).
METHODS = ("joint", "dense", "init")
#: Views per camera the view selection keeps (:mod:`.select`): intrinsics stop improving long
#: before (the benchmark's cameras see 9-21), and per-camera calibrateCamera grows with them.
DEFAULT_MAX_VIEWS = 60


def calibrate(
    detections,
    sizes,
    board: Board,
    world: str = "board",
    world_view: str | None = None,
    min_corners: int = DEFAULT_MIN_CORNERS,
    min_views: int = DEFAULT_MIN_VIEWS,
    fix_k3: bool = True,
    fix_tangential: bool = False,
    zero_distortion: bool = False,
    refine_intrinsics: bool = True,
    method: str = "joint",
    max_views: int | None = DEFAULT_MAX_VIEWS,
    init_views: int | None = DEFAULT_INIT_VIEWS,
    loss_px: float = CAUCHY_PX,
    tangential_alpha: float | None = TANGENTIAL_ALPHA,
    progress=None,
    cancel=None,
) -> CalibrationResult:
    """Intrinsics per camera, then every camera in one world frame, then one joint solve.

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
    fix_tangential : bool
        Keep p1 = p2 = 0 in every camera (well-centred lenses): they trade against the principal
        point. By default each camera keeps them only if its corners ask for them.
    tangential_alpha : float or None
        Significance level of that test (:data:`.joint.TANGENTIAL_ALPHA`: after a first joint
        solve, p1, p2 not significantly non-zero are held at 0); None keeps them free everywhere.
    zero_distortion : bool
        Assume distortion-free cameras (undistorted or synthetic images).
    refine_intrinsics : bool
        Refine intrinsics and distortion in the joint solve (default); False keeps each camera's
        own calibration and refines poses only.
    method : {"joint", "dense", "init"}
        See :data:`METHODS`.
    max_views : int or None
        Views per camera chosen for coverage (:mod:`.select`); None uses every view.
    init_views : int or None
        Of those, how many (again chosen for coverage) calibrate each camera on its own; the
        others get their board pose from that calibration (:mod:`.percam`). None: all of them.
    loss_px : float
        Scale of the joint solve's Cauchy loss, px (:mod:`.sparse`).
    progress : callable or None
        ``progress(stage, done, total)`` after each camera (``"intrinsics"``), each iteration of
        the joint solve's first and second pass (``"joint"``, ``"final"``; ``total`` is the cap,
        a pass may stop sooner) and at the end (``"done"``): :mod:`.progress`.
        :class:`.progress.SolveProgress` turns these into one rising fraction of the whole solve.
    cancel : callable or None
        ``cancel() -> bool`` (e.g. ``threading.Event().is_set``), asked at each of those points;
        True stops the solve there with :class:`engine.errors.Cancelled` (within one camera or
        one solver iteration).

    Returns
    -------
    CalibrationResult
    """
    check_counts(min_corners, min_views)
    for name, n in (("max_views", max_views), ("init_views", init_views)):
        if n is not None:
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
                raise CalibrationError(f"{name} must be a positive integer or None, got {n!r}")
            if n < min_views:
                raise CalibrationError(f"{name} ({n}) must be at least min_views ({min_views})")
    if method not in METHODS:
        raise CalibrationError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not (isinstance(loss_px, (int, float)) and np.isfinite(loss_px) and loss_px > 0):
        raise CalibrationError(f"loss scale must be a positive number of px, got {loss_px!r}")
    if tangential_alpha is not None and not (
        isinstance(tangential_alpha, (int, float)) and 0 < tangential_alpha < 1
    ):
        raise CalibrationError(
            "the tangential terms' significance level must be between 0 and 1 (or None), "
            f"got {tangential_alpha!r}"
        )
    _check_detections(detections, sizes, board)
    tick = checkpoint(progress, cancel)
    obj = board.object_points()
    flags = (cv2.CALIB_FIX_K3 if fix_k3 else 0) | (cv2.CALIB_ZERO_TANGENT_DIST if fix_tangential else 0)
    if zero_distortion:
        flags |= cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    cams = sorted(detections)
    good = {}
    for c in cams:
        good[c] = {
            v: d for v, d in detections[c].items() if len(d.ids) >= min_corners and _spans(obj[d.ids], board)
        }
        if not good[c]:
            best = max((len(d.ids) for d in detections[c].values()), default=0)
            if best >= min_corners:
                raise CalibrationError(
                    f"camera {c!r}: in every view with {min_corners} corners or more they lie all on "
                    "one line of the board, which leaves its pose undetermined; capture views with "
                    "more of the board in the picture"
                )
            raise CalibrationError(
                f"camera {c!r}: the board was not found in any of its {len(detections[c])} views (at most "
                f"{best} corners seen, {min_corners} needed); check that --board matches the printed "
                "board (squares, dictionary), and that the board is in focus, evenly lit and fills a "
                "good part of the frame"
            )
    chosen = select_views(good, sizes, obj, max_views)
    first = select_views({c: {v: good[c][v] for v in chosen[c]} for c in cams}, sizes, obj, init_views)
    reports, K, dist, poses, kept = {}, {}, {}, {}, {}
    for n, c in enumerate(cams):
        views = {v: good[c][v] for v in first[c]}
        K[c], dist[c], poses[c], kept[c], rms, dropped = _intrinsics(
            c, views, sizes[c], obj, flags, min_views, min_corners
        )
        rest = {v: good[c][v] for v in chosen[c] if v not in views}
        more, more_kept, more_dropped = _pose_views(rest, K[c], dist[c], obj, min_corners)
        poses[c].update(more)
        kept[c].update(more_kept)
        dropped = sorted(dropped + more_dropped)
        reports[c] = CameraReport(
            c,
            len(detections[c]),
            len(kept[c]),
            int(sum(len(d.ids) for d in kept[c].values())),
            rms,
            dropped=dropped,
        )
        reports[c].usable = len(good[c])
        if tick is not None:
            tick("intrinsics", n + 1, len(cams))
    views_by_cam = {c: set(poses[c]) for c in cams}
    anchor = _anchor(world, world_view, cams, views_by_cam)
    cam_pose, view_pose = _chain_all(cams, poses, anchor)
    obs = {}
    for c in cams:
        for v in sorted(views_by_cam[c]):
            if v in view_pose:
                d = kept[c][v]
                obs[(c, v)] = (obj[d.ids], d.corners)
    intr = {c: np.concatenate([[K[c][0, 0], K[c][1, 1], K[c][0, 2], K[c][1, 2]], dist[c]]) for c in cams}
    iterations = 0
    if method == "joint":
        cam_pose, view_pose, intr, res, weights, iterations, tangential = joint_refine(
            cams,
            obs,
            cam_pose,
            view_pose,
            intr,
            anchor,
            refine_intrinsics=refine_intrinsics,
            distortion=not zero_distortion,
            k3=not fix_k3,
            tangential=not fix_tangential,
            tangential_alpha=tangential_alpha,
            loss_px=loss_px,
            progress=tick,
        )
        for c in cams:
            reports[c].tangential = {"statistic": tangential[c][0], "kept": tangential[c][1]}
    else:
        if method == "dense":
            cam_pose, view_pose, intr, _ = _bundle(
                cams,
                obs,
                cam_pose,
                view_pose,
                intr,
                anchor,
                refine_intrinsics and not zero_distortion,
                fix_k3,
            )
        res = {
            k: _project(o, *_compose(cam_pose[k[0]], view_pose[k[1]]), intr[k[0]]) - i
            for k, (o, i) in obs.items()
        }
        weights = {k: np.ones(len(r)) for k, r in res.items()}
    out = _result(
        cams, sizes, intr, cam_pose, view_pose, obs, res, weights, reports, anchor, method, iterations
    )
    if tick is not None:
        tick("done", 1, 1)
    return out


def _anchor(world, world_view, cams, views_by_cam):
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
        return ("board", world_view)
    if isinstance(world, str) and world.startswith("camera:"):
        name = world.split(":", 1)[1]
        if name not in cams:
            raise CalibrationError(f"world camera {name!r} is not one of {', '.join(cams)}")
        return ("camera", name)
    raise CalibrationError(f"world must be 'board' or 'camera:<name>', got {world!r}")


def _result(cams, sizes, intr, cam_pose, view_pose, obs, res, weights, reports, anchor, method, iterations):
    """The cameras, and every camera's report from the final residuals (:mod:`.quality`)."""
    out, warnings = [], []
    shared = shared_counts(cams, obs)
    for c in cams:
        i = intr[c]
        Kc = [[i[0], 0, i[2]], [0, i[1], i[3]], [0, 0, 1]]
        R, t = cam_pose[c]
        U, _, Vt = np.linalg.svd(R)  # re-orthonormalise after the refinement's increments
        out.append(make_camera(c, int(sizes[c][0]), int(sizes[c][1]), Kc, U @ Vt, t, i[4:9]))
        mine = [k for k in obs if k[0] == c]
        fields, warn = camera_quality(
            c,
            sizes[c],
            Kc,
            U @ Vt,
            {k: res[k] for k in mine},
            {k: weights[k] for k in mine},
            {k: obs[k] for k in mine},
            view_pose,
            shared[c],
        )
        reports[c].joint_rms_px = fields.pop("rms_px")
        reports[c].quality = fields
        warnings += warn
    allr = np.concatenate([r for r in res.values()]).reshape(-1, 2)
    return CalibrationResult(
        out,
        [reports[c] for c in cams],
        f"{anchor[0]}:{anchor[1]}",
        view_pose,
        float(np.sqrt(np.mean(np.sum(allr**2, axis=1)))),
        warnings=warnings,
        method=method,
        iterations=iterations,
    )


def change_world(cameras, R, t) -> list:
    """Cameras re-expressed in a new world: ``X_old = R @ X_new + t`` ((3, 3), (3,) mm)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    return [make_camera(c.name, c.width, c.height, c.K, c.R @ R, c.R @ t + c.t, c.dist) for c in cameras]
