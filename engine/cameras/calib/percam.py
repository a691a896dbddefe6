"""Per-camera calibration, the joint solve's start: ``cv2.calibrateCamera`` with outlier
rejection on a few views chosen for coverage, then the board pose of every other view by
``cv2.solvePnP`` with those intrinsics. Units mm and px; frames as in :mod:`engine.cameras.calib`.
"""

from __future__ import annotations

import cv2
import numpy as np

from ...errors import CalibrationError
from .bundle import _rodrigues
from .detect import Detection

#: A corner whose error exceeds this many times the camera's median error is an outlier ...
OUTLIER_FACTOR = 4.0
#: ... if it also exceeds this, px (refined corners on sharp images are good to ~0.05-0.1 px).
OUTLIER_MIN_PX = 0.3
#: Rounds of outlier rejection and recalibration per camera.
OUTLIER_ROUNDS = 4


#: Views per camera given to calibrateCamera (the rest get their pose by solvePnP): its cost
#: grows with the cube of the views (2.5 s for 70, minutes for 200), and the joint solve refines
#: the intrinsics on every view anyway.
DEFAULT_INIT_VIEWS = 20


def _spans(points, board) -> bool:
    """Whether corners (board frame, mm) span the plane: not all on one line, which leaves a
    board pose (and OpenCV's homography) undetermined. Their second principal extent must be a
    square's side or more."""
    p = points[:, :2] - points[:, :2].mean(axis=0)
    return bool(np.linalg.svd(p, compute_uv=False)[-1] / np.sqrt(len(p)) >= 0.25 * board.square_mm)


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
        views, gone, changed = drop_outlier_corners(views, errs, min_corners)
        dropped += gone
        if not changed:
            break
    if not np.isfinite(K).all() or not np.isfinite(dist).all():
        raise CalibrationError(f"camera {name!r}: calibration diverged (NaN); add views at varied tilts")
    poses = {k: poses[k] for k in views}
    return K, dist.ravel()[:5], poses, views, float(rms), sorted(dropped)


def _pose_views(views, K, dist, obj, min_corners):
    """Board poses of ``views`` ({view: Detection}) with known intrinsics by ``cv2.solvePnP``
    (IPPE, then Levenberg-Marquardt), dropping outlier corners as :func:`_intrinsics` does.

    Returns ({view: (R, t)}, {view: Detection kept}, [dropped views]).
    """
    poses, kept, dropped, errs = {}, {}, [], {}
    for v in sorted(views):
        d = views[v]
        o, i = obj[d.ids].astype(np.float64), d.corners.astype(np.float64)
        ok, rv, tv = cv2.solvePnP(o, i, K, dist, flags=cv2.SOLVEPNP_IPPE)
        if not ok:
            dropped.append(v)
            continue
        rv, tv = cv2.solvePnPRefineLM(o, i, K, dist, rv, tv)
        proj, _ = cv2.projectPoints(o, rv, tv, K, dist)
        errs[v] = np.linalg.norm(proj.reshape(-1, 2) - i, axis=1)
        poses[v] = (_rodrigues(rv), np.asarray(tv, dtype=np.float64).ravel())
    if not errs:
        return poses, kept, dropped
    kept, gone, _ = drop_outlier_corners({v: views[v] for v in errs}, errs, min_corners)
    return {v: poses[v] for v in kept}, kept, sorted(dropped + gone)


def drop_outlier_corners(views, errs, min_corners):
    """One round of the outlier rule (:func:`_intrinsics`; the fisheye calibration's too): the
    corners of ``views`` ({view: Detection}) whose error in ``errs`` ({view: (n,) px}, every
    view) exceeds max(:data:`OUTLIER_MIN_PX`, :data:`OUTLIER_FACTOR` x the median of them all)
    are dropped, and the views left with fewer than ``min_corners``.

    Returns ({view: Detection} kept (the same object where nothing was dropped from it),
    [dropped views], whether anything was dropped).
    """
    thr = max(OUTLIER_MIN_PX, OUTLIER_FACTOR * float(np.median(np.concatenate(list(errs.values())))))
    kept, dropped = {}, []
    for k, d in views.items():
        keep = errs[k] <= thr
        if keep.all():
            kept[k] = d
        elif keep.sum() >= min_corners:
            kept[k] = Detection(d.ids[keep], d.corners[keep])
        else:
            dropped.append(k)
    return kept, dropped, bool(dropped) or any(kept[k] is not views[k] for k in kept)
