"""View selection: which moments (view ids) of a long capture the calibration uses, chosen for
coverage of every camera's image and of the board's angles, up to a budget of views per camera.

Each camera's image is cut into a grid of cells (:data:`GRID_COLUMNS` across, rows to keep the
cells about square) and the board's tilt against the camera into bins (:func:`angle_bin`: up to
15 deg, then 15-30, 30-45 and beyond 45 deg, each in 8 directions). A greedy pass adds, one at a
time, the moment whose views add the most that is not seen yet: summed over the cameras seeing it
that still have room, each cell the view's corners fall in counts ``1 / (1 + corners already
there / CELL_SATURATION)``, and its angle bin ``ANGLE_WEIGHT / (1 + views already in that bin)``.
A moment seen by several cameras sums their gains, so moments that tie cameras together come
first. Ties go to the earliest moment. A camera full (``budget`` views) takes no more views.
With a budget at least the number of usable views everything is kept.

The tilt comes from a pose of the board solved with a guessed pinhole (focal = image width, no
distortion): good to a few degrees, enough to bin angles. Units px and degrees.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: Cells across the image (rows follow the aspect ratio).
GRID_COLUMNS = 8
#: Corners in a cell at which its gain has halved.
CELL_SATURATION = 8.0
#: Weight of a new angle bin against one new image cell.
ANGLE_WEIGHT = 4.0
#: Tilt bin edges, deg, and the directions per ring beyond the first.
TILT_EDGES = (15.0, 30.0, 45.0)
DIRECTIONS = 8


def grid_shape(size):
    """(columns, rows) of the coverage grid of an image of ``size`` = (width, height) px."""
    w, h = size
    return GRID_COLUMNS, max(2, int(round(GRID_COLUMNS * h / w)))


def cell_index(corners, size):
    """Cell (row-major) of each corner ((n, 2) px) in the grid of :func:`grid_shape`."""
    gx, gy = grid_shape(size)
    w, h = size
    i = np.clip((corners[:, 0] + 0.5) * gx // w, 0, gx - 1).astype(np.int64)
    j = np.clip((corners[:, 1] + 0.5) * gy // h, 0, gy - 1).astype(np.int64)
    return j * gx + i


def board_normal(obj, corners, size, K=None, dist=None):
    """The board's normal (z of the board frame) in the camera frame, (3,), from one view;
    ``K`` guessed (focal = width, centre in the middle) when not given."""
    w, h = size
    if K is None:
        K = np.array([[w, 0, (w - 1) / 2], [0, w, (h - 1) / 2], [0, 0, 1.0]])
    ok, rv, _ = cv2.solvePnP(
        obj.astype(np.float64),
        corners.astype(np.float64),
        K,
        None if dist is None else np.asarray(dist, np.float64),
        flags=cv2.SOLVEPNP_IPPE,
    )
    if not ok:
        return np.array([0.0, 0.0, -1.0])
    return cv2.Rodrigues(rv)[0][:, 2]


def tilt_deg(normal):
    """Angle between the board's normal and the camera's line of sight, deg (0 = facing it)."""
    return math.degrees(math.acos(min(1.0, abs(float(normal[2])) / float(np.linalg.norm(normal)))))


def angle_bin(normal):
    """Tilt bin of a board normal (see the module doc): 0 facing, then ring x direction."""
    t = tilt_deg(normal)
    ring = int(np.searchsorted(TILT_EDGES, t, side="right"))
    if ring == 0:
        return 0
    a = math.atan2(float(normal[1]), float(normal[0])) % (2 * math.pi)
    return 1 + (ring - 1) * DIRECTIONS + int(a / (2 * math.pi) * DIRECTIONS) % DIRECTIONS


N_BINS = 1 + len(TILT_EDGES) * DIRECTIONS


def select_views(views_by_cam, sizes, obj, budget):
    """Pick moments greedily for coverage (module doc).

    Parameters
    ----------
    views_by_cam : {camera: {view id: Detection}}
        Usable views (enough corners) only.
    sizes : {camera: (width, height)}
    obj : (n_corners, 3) float64
        The board's corners (mm), by id.
    budget : int or None
        Views per camera at most; None keeps every view.

    Returns
    -------
    {camera: sorted list of view ids}
    """
    cams = sorted(views_by_cam)
    if budget is None or all(len(views_by_cam[c]) <= budget for c in cams):
        return {c: sorted(views_by_cam[c]) for c in cams}
    moments = sorted(set().union(*(set(views_by_cam[c]) for c in cams)))
    mi = {v: k for k, v in enumerate(moments)}
    M = len(moments)
    inc, abin, seen = {}, {}, {}
    for c in cams:
        gx, gy = grid_shape(sizes[c])
        inc[c] = np.zeros((M, gx * gy))
        abin[c] = np.zeros(M, dtype=np.int64)
        seen[c] = np.zeros(M, dtype=bool)
        for v, d in views_by_cam[c].items():
            k = mi[v]
            np.add.at(inc[c][k], cell_index(d.corners, sizes[c]), 1.0)
            abin[c][k] = angle_bin(board_normal(obj[d.ids], d.corners, sizes[c]))
            seen[c][k] = True
    fill = {c: np.zeros(inc[c].shape[1]) for c in cams}
    bins = {c: np.zeros(N_BINS) for c in cams}
    count = {c: 0 for c in cams}
    taken = np.zeros(M, dtype=bool)
    chosen = {c: [] for c in cams}
    while True:
        gain = np.zeros(M)
        for c in cams:
            if count[c] >= budget:
                continue
            cells = (inc[c] > 0) @ (1.0 / (1.0 + fill[c] / CELL_SATURATION))
            g = cells + ANGLE_WEIGHT / (1.0 + bins[c][abin[c]])
            gain += np.where(seen[c], g, 0.0)
        gain[taken] = -1.0
        k = int(np.argmax(gain))
        if gain[k] <= 0:
            break
        taken[k] = True
        for c in cams:
            if seen[c][k] and count[c] < budget:
                fill[c] += inc[c][k]
                bins[c][abin[c][k]] += 1
                count[c] += 1
                chosen[c].append(moments[k])
    return {c: sorted(chosen[c]) for c in cams}
