"""Frame offsets of cameras that started at different times, from the board seen moving.

Owns the estimate (:func:`estimate_offsets`), the board poses it starts from (:func:`board_poses`)
and the offsets file (``offsets.json``). Units: frames (integers) and mm; poses are board ->
camera in the engine's OpenCV camera frame (:mod:`engine.cameras.camera`), the board frame that of
:mod:`engine.cameras.calib`.

Convention, the one of ``--offset CAMERA=N`` everywhere (``calib run``, ``silhouettes``): a
camera's offset N means its frame N shows the moment of common frame 0, so its frame ``f + N``
shows what the reference camera's frame ``f`` shows. A camera started later than the reference
has a negative offset relative to it; the saved file shifts all offsets so that the smallest is 0
(common frame 0 is then the first moment every camera films), which changes no matching.

The estimate: the consistency of the rig over candidate shifts. Per camera, the board's pose in
every frame where it is found (intrinsics from that camera alone, then PnP: neither needs the
cameras synchronised). For a camera ``c``, the reference ``r`` and a shift ``s``, the two
cameras are rigidly attached, so ``X_f = P_r(f) P_c(f + s)^-1`` (camera c -> camera r) is the
same transform in every frame f where both see the board, exactly when ``s`` is the offset. The
cost of ``s`` is the median, over those frames, of how far the board's four outer corners land
from where the robust mean ``X`` of all ``X_f`` puts them (mm). The offset is the shift of least
cost. Why this and not the board's speed profile cross-correlated: a shift of one frame changes
the speeds only by one frame's acceleration, while it moves ``X_f`` by one frame's whole motion,
which varies over a sequence as the board is waved about; so the wrong shifts cost far more than
the true one (measured on the tests' simulated sequence: 1.1-1.2 mm, mostly PnP's depth noise,
against 11 mm and more for every other shift). A board that stays still, or moves at one
constant velocity, leaves every shift at the same cost (time and a fixed displacement cannot be
told apart), and is refused: the best shift must cost less than :data:`UNIQUE_RATIO` of the
next best.
"""

from __future__ import annotations

import json
import math

import cv2
import numpy as np

from ..errors import CalibrationError
from ..jsonio import read_json

#: Largest shift tried, frames (both ways): 4 s at 30 fps covers cameras started by hand.
DEFAULT_MAX_SHIFT = 120
#: Frames both cameras must see the board in, at a shift, for that shift to be scored.
MIN_OVERLAP = 8
#: The best shift must cost less than this fraction of the runner-up (else: ambiguous, refused).
UNIQUE_RATIO = 0.5
#: Views used per camera for its own intrinsics (spread evenly over the sequence).
INTRINSICS_VIEWS = 40


def _frame(view) -> int:
    try:
        return int(view)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"view {view!r} is not a frame number: frame offsets need videos or frames named by number"
        ) from None


def board_poses(detections, sizes, board, min_corners: int = 6, lens: str = "pinhole") -> dict:
    """The board's pose in every frame of every camera where it was found.

    Parameters
    ----------
    detections : {camera: {view_id: Detection}}
        View ids are frame numbers (``"%06d"``), as :func:`~engine.cameras.calib.detect_folder`
        gives for a video (with no offsets applied).
    sizes : {camera: (width, height)}
    board : Board
    min_corners : int
        Corners a frame needs.
    lens : {"pinhole", "fisheye"}
        The model the intrinsics are fitted with (per camera, from its own views).

    Returns
    -------
    {camera: {frame: ((3, 3), (3,) mm)}} board -> camera.
    """
    obj = board.object_points()
    out = {}
    for cam in sorted(detections):
        good = {_frame(v): d for v, d in detections[cam].items() if len(d.ids) >= min_corners}
        frames = sorted(good)
        if len(frames) < 3:
            raise CalibrationError(
                f"camera {cam!r}: the board is found in {len(frames)} frames; frame offsets need it in "
                "many frames of every camera"
            )
        pick = [
            frames[i] for i in np.linspace(0, len(frames) - 1, min(INTRINSICS_VIEWS, len(frames))).astype(int)
        ]
        op = [obj[good[f].ids].reshape(-1, 1, 3) for f in pick]
        ip = [good[f].corners.reshape(-1, 1, 2) for f in pick]
        size = tuple(int(v) for v in sizes[cam])
        try:
            if lens == "fisheye":
                from .calib.fisheye import fisheye_intrinsics

                K, D = fisheye_intrinsics(cam, op, ip, size)
            else:
                flags = cv2.CALIB_FIX_K3
                _, K, D, _, _ = cv2.calibrateCamera(
                    [o.astype(np.float32) for o in op],
                    [i.astype(np.float32) for i in ip],
                    size,
                    None,
                    None,
                    flags=flags,
                )
        except cv2.error as e:
            raise CalibrationError(f"camera {cam!r}: OpenCV could not calibrate it alone ({e.err})") from None
        poses = {}
        for f in frames:
            d = good[f]
            pts = d.corners.reshape(-1, 1, 2).astype(np.float64)
            if lens == "fisheye":
                pts = cv2.fisheye.undistortPoints(pts, K, D)
                Kp, Dp = np.eye(3), None
            else:
                Kp, Dp = K, D
            ok, rv, tv = cv2.solvePnP(obj[d.ids].reshape(-1, 1, 3), pts, Kp, Dp)
            if ok:
                poses[f] = (cv2.Rodrigues(rv)[0], tv.ravel())
        out[cam] = poses
    return out


def _outer_corners(board) -> np.ndarray:
    w, h = board.size_mm
    return np.array([[-w / 2, -h / 2, 0], [w / 2, -h / 2, 0], [w / 2, h / 2, 0], [-w / 2, h / 2, 0]], float)


def shift_cost(ref_poses, cam_poses, shift, corners):
    """(cost mm, frames used) of one shift (module doc); (inf, n) below :data:`MIN_OVERLAP`."""
    common = sorted(f for f in ref_poses if f + shift in cam_poses)
    if len(common) < MIN_OVERLAP:
        return math.inf, len(common)
    Rr = np.array([ref_poses[f][0] for f in common])
    tr = np.array([ref_poses[f][1] for f in common])
    Rc = np.array([cam_poses[f + shift][0] for f in common])
    tc = np.array([cam_poses[f + shift][1] for f in common])
    Rx = Rr @ Rc.transpose(0, 2, 1)  # camera c -> camera r, per frame
    tx = tr - np.einsum("nij,nj->ni", Rx, tc)
    U, _, Vt = np.linalg.svd(Rx.sum(0))  # chordal mean rotation
    Rm = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    tm = np.median(tx, axis=0)
    a = np.einsum("nij,kj->nki", Rr, corners) + tr[:, None]  # corners in camera r
    b = np.einsum("nij,kj->nki", Rc, corners) + tc[:, None]  # ... in camera c
    b = b @ Rm.T + tm
    return float(np.median(np.linalg.norm(a - b, axis=2).mean(1))), len(common)


def estimate_offsets(poses, board, reference: str | None = None, max_shift: int = DEFAULT_MAX_SHIFT) -> tuple:
    """Every camera's frame offset relative to ``reference`` (module doc).

    Parameters
    ----------
    poses : {camera: {frame: (R, t)}}
        From :func:`board_poses`.
    board : Board
    reference : str, optional
        Offset 0 (default: the camera that found the board in the most frames; ties by name).
    max_shift : int
        Shifts tried: -max_shift..max_shift frames.

    Returns
    -------
    offsets : {camera: int}
        Frame ``f + offsets[c]`` of camera c shows what frame ``f`` of the reference shows.
    costs : {camera: (best mm, runner-up mm, frames used, partner camera)}
        A camera that never sees the board with the reference is placed through a camera that
        does (its partner): its offset is the partner's plus the shift between the two.

    Raises
    ------
    CalibrationError
        A camera that never sees the board together with the reference, or never sees it moving
        (no shift clearly best).
    """
    if not isinstance(poses, dict) or len(poses) < 2:
        raise CalibrationError("frame offsets need at least two cameras")
    if isinstance(max_shift, bool) or not isinstance(max_shift, (int, np.integer)) or max_shift < 1:
        raise CalibrationError(f"max_shift must be a positive number of frames, got {max_shift!r}")
    cams = sorted(poses)
    if reference is None:
        reference = max(cams, key=lambda c: (len(poses[c]), -cams.index(c)))
    elif reference not in poses:
        raise CalibrationError(f"reference camera {reference!r} is not one of {', '.join(cams)}")
    corners = _outer_corners(board)
    offsets, costs, pending = {reference: 0}, {}, [c for c in cams if c != reference]
    while pending:
        progress = False
        for c in list(pending):
            # against every camera placed so far (the reference first): the partner seeing the
            # board with it in the most frames decides
            best = None
            for r in offsets:
                scored = _scores(poses[r], poses[c], max_shift, corners)
                if scored and (best is None or scored[min(scored, key=scored.get)][1] > best[2]):
                    best = (r, scored, scored[min(scored, key=scored.get)][1])
            if best is None:
                continue
            r, scored, _ = best
            order = sorted(scored, key=lambda s: (scored[s][0], abs(s)))
            shift, runner = order[0], scored[order[1]][0] if len(order) > 1 else math.inf
            if not scored[shift][0] < UNIQUE_RATIO * runner:
                raise CalibrationError(
                    f"cameras {r!r} and {c!r} never see the board moving (shift {shift} costs "
                    f"{scored[shift][0]:.2g} mm, the next best {runner:.2g} mm): wave the board about, "
                    "speeding up and slowing down, where both cameras see it"
                )
            offsets[c] = offsets[r] + int(shift)
            costs[c] = (scored[shift][0], runner, scored[shift][1], r)
            pending.remove(c)
            progress = True
        if not progress:
            raise CalibrationError(
                f"camera {pending[0]!r} never sees the board at the same time as any of "
                f"{', '.join(offsets)} (in {MIN_OVERLAP} frames or more, at any shift within {max_shift} "
                "frames): film the board moving where it and another camera both see it, or raise "
                "the largest shift"
            )
    return {c: offsets[c] for c in cams}, costs


def _scores(ref_poses, cam_poses, max_shift, corners) -> dict:
    """{shift: (cost mm, frames)} of every shift with enough frames in common."""
    out = {}
    for s in range(-max_shift, max_shift + 1):
        cost, n = shift_cost(ref_poses, cam_poses, s, corners)
        if math.isfinite(cost):
            out[s] = (cost, n)
    return out


def normalised(offsets) -> dict:
    """Offsets shifted so the smallest is 0 (the same matching of frames; module doc)."""
    low = min(offsets.values())
    return {c: int(v - low) for c, v in sorted(offsets.items())}


def save_offsets(path, offsets, reference: str) -> None:
    """Write ``offsets.json``: ``{"units": "frames", "reference": ..., "offsets": {camera: N}}``,
    normalised (smallest 0), atomically."""
    from ..io.atomic import write_text

    data = {"units": "frames", "reference": reference, "offsets": normalised(offsets)}
    write_text(path, json.dumps(data, indent=1) + "\n")


def load_offsets(path) -> dict:
    """Read ``offsets.json`` -> {camera: int} (what ``--offsets FILE`` takes)."""
    data = read_json(path, CalibrationError, "offsets file")
    off = data.get("offsets") if isinstance(data, dict) else None
    if not isinstance(off, dict) or data.get("units", "frames") != "frames":
        raise CalibrationError(f'{path}: expected {{"units": "frames", "offsets": {{"camera": N, ...}}}}')
    for k, v in off.items():
        if isinstance(v, bool) or not isinstance(v, int):
            raise CalibrationError(
                f"{path}: offset of camera {k!r} must be an integer number of frames, got {v!r}"
            )
    return dict(off)


def apply_offsets(detections, offsets, every: int = 1) -> dict:
    """Detections keyed by camera frame -> keyed by common frame (``frame - offset``, ``%06d``),
    keeping common frames ``>= 0`` that are multiples of ``every``: what
    :func:`~engine.cameras.calib.detect_folder` with ``offsets`` reads, without reading again."""
    out = {}
    for cam, views in detections.items():
        o = int(offsets.get(cam, 0))
        out[cam] = {}
        for v, d in views.items():
            k = _frame(v) - o
            if k >= 0 and k % every == 0:
                out[cam][f"{k:06d}"] = d
    return out
