"""What the calibration report says about each camera after the joint solve: reprojection error
percentiles, where in the image corners were detected (a heat map), the range of board angles
seen, and the warnings. Units px, mm and degrees.

Warnings (each a dict ``{"camera", "kind", "message"}``):

- ``distortion``: the corners reach no further than :data:`REACH_MIN` of the way from the image
  centre to its corners (99th percentile of their distance): the distortion terms (r^2, r^4) are
  then fitted where they are nearly zero and extrapolated everywhere else.
- ``link``: the camera shares fewer than :data:`MIN_SHARED_VIEWS` views with other cameras: its
  pose hangs on those few board poses.
- ``outliers``: views whose RMS error exceeds ``max(OUTLIER_VIEW_PX, OUTLIER_VIEW_FACTOR x``
  the camera's median view RMS): they disagree with the rest (a moving board, a frame of another
  moment, a wrong corner). The robust loss down-weights them in the solve, and the final pass
  leaves them out (:func:`.joint.joint_refine`); the message names them.
"""

from __future__ import annotations

import math

import numpy as np

from .select import cell_index, grid_shape

#: Percentiles of the corner errors in the report.
PERCENTILES = (50, 90, 95, 99)
#: Columns of the report's heat map (rows follow the aspect ratio).
HEAT_COLUMNS = 16
#: The corners' reach (share of the centre-to-corner distance) below which distortion is
#: poorly constrained: at half the way r^4 terms are a sixteenth of their size at the corner.
REACH_MIN = 0.55
#: Fewest views shared with other cameras before a camera counts as weakly tied.
MIN_SHARED_VIEWS = 3
#: A view is an outlier when its RMS exceeds both this (px) ...
OUTLIER_VIEW_PX = 1.0
#: ... and this many times the camera's median view RMS.
OUTLIER_VIEW_FACTOR = 5.0


def outlier_pairs(residuals) -> list:
    """(camera, view) pairs whose RMS error (px) marks them as outliers of their camera (the
    ``outliers`` rule of the module doc), from ``{(camera, view): (n, 2) px}``."""
    rms = {k: float(np.sqrt(np.mean(np.sum(r**2, axis=1)))) for k, r in residuals.items()}
    out = []
    for cam in sorted({k[0] for k in rms}):
        mine = {k: r for k, r in rms.items() if k[0] == cam}
        thr = max(OUTLIER_VIEW_PX, OUTLIER_VIEW_FACTOR * float(np.median(list(mine.values()))))
        out += sorted(k for k, r in mine.items() if r > thr)
    return out


def heat_map(corners, size, columns=HEAT_COLUMNS):
    """Corner counts on a grid over the image, (rows, columns) int64, row 0 at the top."""
    w, h = size
    rows = max(2, int(round(columns * h / w)))
    i = np.clip((corners[:, 0] + 0.5) * columns // w, 0, columns - 1).astype(np.int64)
    j = np.clip((corners[:, 1] + 0.5) * rows // h, 0, rows - 1).astype(np.int64)
    out = np.zeros((rows, columns), dtype=np.int64)
    np.add.at(out, (j, i), 1)
    return out


def reach(corners, size, K):
    """99th percentile of the corners' distance from the principal point, as a share of the
    distance from it to the farthest image corner."""
    w, h = size
    c = np.array([K[0][2], K[1][2]])
    far = max(math.hypot(x - c[0], y - c[1]) for x in (-0.5, w - 0.5) for y in (-0.5, h - 0.5))
    return float(np.percentile(np.linalg.norm(corners - c, axis=1), 99) / far) if len(corners) else 0.0


def board_tilt(R_cam, R_view):
    """(tilt deg, direction deg) of the board (board -> world ``R_view``) seen by a camera
    (world -> camera ``R_cam``): the angle of its normal to the camera's line of sight and the
    image direction it leans towards."""
    n = R_cam @ R_view[:, 2]
    tilt = math.degrees(math.acos(min(1.0, abs(float(n[2])))))
    s = -1.0 if n[2] > 0 else 1.0
    return tilt, math.degrees(math.atan2(s * n[1], s * n[0])) % 360.0


def camera_quality(name, size, K, cam_R, residuals, weights, obs, view_pose, shared):
    """Report fields of one camera.

    Parameters
    ----------
    residuals, weights, obs : {(camera, view): ...} of this camera only
    view_pose : {view: (R, t)}
    shared : int
        Its views seen by another camera too.

    Returns
    -------
    (dict of CameraReport fields, list of warnings): the RMS and percentiles are of the views
    kept (outlier views apart, their RMS is in ``view_rms_px``); the heat map, of every corner.
    """
    keys = sorted(residuals)
    outliers = [k[1] for k in outlier_pairs(residuals)]
    err = np.concatenate([np.linalg.norm(residuals[k], axis=1) for k in keys if k[1] not in outliers])
    corners = np.concatenate([obs[k][1] for k in keys])
    view_rms = {k[1]: float(np.sqrt(np.mean(np.sum(residuals[k] ** 2, axis=1)))) for k in keys}
    view_w = {k[1]: float(np.mean(weights[k])) for k in keys}
    tilts = [board_tilt(cam_R, view_pose[k[1]][0]) for k in keys]
    med = float(np.median(list(view_rms.values())))
    gx, gy = grid_shape(size)
    cells = np.unique(cell_index(corners, size))
    fields = {
        "rms_px": float(np.sqrt(np.mean(err**2))),
        "percentiles_px": {f"p{p}": float(np.percentile(err, p)) for p in PERCENTILES}
        | {"max": float(err.max())},
        "heat": heat_map(corners, size),
        "coverage": float(len(cells) / (gx * gy)),
        "reach": reach(corners, size, K),
        "tilt_deg": [
            min(t for t, _ in tilts),
            float(np.median([t for t, _ in tilts])),
            max(t for t, _ in tilts),
        ],
        "tilts": tilts,
        "shared_views": int(shared),
        "view_rms_px": view_rms,
        "view_weight": view_w,
        "outlier_views": outliers,
        "corners_px": corners,
        "errors_px": err,
    }
    warnings = []
    if fields["reach"] < REACH_MIN:
        warnings.append(
            {
                "camera": name,
                "kind": "distortion",
                "message": (
                    f"camera {name!r}: distortion poorly constrained: the corners reach only "
                    f"{100 * fields['reach']:.0f} % of the way to the image corners (below "
                    f"{100 * REACH_MIN:.0f} %); add views with the board near the edges and corners "
                    "of the image"
                ),
            }
        )
    if shared < MIN_SHARED_VIEWS:
        warnings.append(
            {
                "camera": name,
                "kind": "link",
                "message": (
                    f"camera {name!r} is tied to the other cameras by only {shared} shared "
                    f"view{'s' if shared != 1 else ''} (fewer than {MIN_SHARED_VIEWS}): its pose rests on "
                    "them; add views where the board is seen by it and another camera at once"
                ),
            }
        )
    if outliers:
        worst = ", ".join(f"{v} ({view_rms[v]:.2f} px)" for v in outliers[:5])
        more = f" and {len(outliers) - 5} more" if len(outliers) > 5 else ""
        warnings.append(
            {
                "camera": name,
                "kind": "outliers",
                "message": (
                    f"camera {name!r}: {len(outliers)} "
                    f"{'views disagree' if len(outliers) > 1 else 'view disagrees'} with "
                    f"the rest: {worst}{more}, against a median of {med:.2f} px (down-weighted, then left "
                    "out of the final solve); check for a board that moved, a frame from another "
                    "moment, or a wrong frame offset"
                ),
            }
        )
    return fields, warnings


def shared_counts(cams, obs):
    """{camera: number of its views that at least one other camera also sees}."""
    by_view = {}
    for c, v in obs:
        by_view.setdefault(v, set()).add(c)
    return {c: sum(1 for (cc, v) in obs if cc == c and len(by_view[v]) > 1) for c in cams}
