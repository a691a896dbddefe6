"""Synthetic capture footage: one video per camera of a moving hand, a ChArUco board video per
camera and clean plates, as a user would film them (the input of ``python -m engine run``).

The hand is the rig's surface shaded by :mod:`engine.synth.shade` (skin albedo with texture,
Lambert lights, anti-aliased) over its textured wall; the board is the printed pattern
(:func:`engine.cameras.calib.board_image`) mapped onto each camera by the homography of its plane
(exact for these distortion-free pinhole cameras), supersampled and area-averaged, pasted over
the same wall; every frame gets its own Gaussian sensor noise, as every plate does. Units: mm,
the cameras' world frame (OpenCV, :mod:`engine.cameras.camera`); images are written BGR.

Board views (world = the cameras' world): view 0 lies at ``target`` with the world's axes (so the
calibration's world, the board at view 0, is the cameras' world moved by ``target``); then per
camera views tilted towards it in spread directions, and per pair of neighbouring cameras views
facing between them, each filmed by every camera that sees its printed face.

Layout written by :func:`write_footage` into ``out``::

    videos/<camera>.avi       the hand, one frame per pose
    plates/<camera>.png       the empty scene
    board/<camera>/board.avi  the board views, one frame per view (the wall alone where unseen)
    board.json, board.png     the board (engine.cameras.calib.write_board)
    cameras_true.json         the cameras that filmed it
    truth.json                the poses (rig DOF order) and the board poses
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from ..errors import HandHullError
from .shade import render_shaded

#: The codec and container: Motion-JPEG in AVI, written and read back by the pinned
#: opencv-python-headless (its FFmpeg also writes mp4v .mp4; MJPG keeps each frame independent).
FOURCC, SUFFIX = "MJPG", ".avi"
#: Sensor noise of every frame and plate (8-bit levels).
NOISE_LEVELS = 1.5
#: Board pattern scale (px per mm) and the supersampling of its warp.
BOARD_PX_PER_MM, BOARD_SUPERSAMPLE = 4.0, 3
#: A camera films a board view when it sees the printed face at most this oblique, with at least
#: this share of the inner corners inside the image.
BOARD_MAX_VIEW_DEG, BOARD_MIN_INSIDE = 60.0, 0.7
#: Per camera: views tilted towards it, and their tilt.
BOARD_VIEWS_PER_CAMERA, BOARD_TILT_DEG = 5, 35.0


def _wall(cameras, seed):
    """The empty scene of every camera, linear-free uint8 RGB (shade's wall, no noise)."""
    empty = np.zeros((0, 3), np.int64)
    return render_shaded(np.zeros((1, 3)), empty, cameras, seed=seed, noise=0.0)[0]


def _noisy(rgb, rng, noise):
    img = rgb.astype(np.float64) + rng.normal(0.0, noise, rgb.shape)
    return cv2.cvtColor(np.clip(np.rint(img), 0, 255).astype(np.uint8), cv2.COLOR_RGB2BGR)


def frame_facing(normal, roll) -> np.ndarray:
    """A rotation (3, 3) whose z column is ``normal`` (normalised), turned by ``roll`` rad about it:
    a board frame facing that way (its x and y in the plane, right-handed)."""
    z = np.asarray(normal, np.float64)
    z = z / np.linalg.norm(z)
    helper = np.array([0.3, 0.5, 0.8]) if abs(z @ [0.3, 0.5, 0.8]) < 0.9 else np.array([1.0, 0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    return np.column_stack([c * x + s * y, -s * x + c * y, z])


def _sees(cam, board, R, t):
    to_cam = cam.center - t
    if R[:, 2] @ to_cam < math.cos(math.radians(BOARD_MAX_VIEW_DEG)) * np.linalg.norm(to_cam):
        return False
    pts = board.object_points() @ R.T + t
    if np.any(cam.to_camera(pts)[:, 2] <= 0):
        return False
    uv = cam.project(pts)
    ok = (uv[:, 0] > 3) & (uv[:, 0] < cam.width - 4) & (uv[:, 1] > 3) & (uv[:, 1] < cam.height - 4)
    return ok.mean() >= BOARD_MIN_INSIDE


def board_views(cameras, board, target, seed=0) -> list:
    """[(R (3, 3), t (3,) mm, [camera names])]: board frame -> world of each view (module doc);
    views no camera sees are left out (view 0 always stays)."""
    rng = np.random.default_rng([seed, 5])
    target = np.asarray(target, np.float64)
    cands = [(np.eye(3), target.copy())]
    for c in cameras:
        back = -c.R[2]
        dist = np.linalg.norm(c.center - target)
        for k in range(BOARD_VIEWS_PER_CAMERA):
            a = 2 * math.pi * k / BOARD_VIEWS_PER_CAMERA + rng.uniform(-0.3, 0.3)
            n = math.cos(math.radians(BOARD_TILT_DEG)) * back + math.sin(math.radians(BOARD_TILT_DEG)) * (
                math.cos(a) * c.R[0] + math.sin(a) * c.R[1]
            )
            t = c.center - back * dist * rng.uniform(0.8, 1.0) + (c.R[0] * rng.uniform(-1, 1)) * 10
            cands.append((frame_facing(n, rng.uniform(0, 2 * math.pi)), t))
    for i in range(len(cameras)):
        for j in range(i + 1, len(cameras)):
            bi, bj = -cameras[i].R[2], -cameras[j].R[2]
            if bi @ bj < math.cos(math.radians(2 * BOARD_MAX_VIEW_DEG - 10)):
                continue
            for _ in range(2):
                n = bi + bj + rng.normal(0, 0.1, 3)
                cands.append((frame_facing(n, rng.uniform(0, 2 * math.pi)), target + rng.normal(0, 10, 3)))
    out = []
    for k, (R, t) in enumerate(cands):
        seen = [c.name for c in cameras if _sees(c, board, R, t)]
        if seen or k == 0:
            out.append((R, t, seen))
    return out


def render_board(camera, board, R, t, wall_rgb, pattern=None):
    """The board at pose (R, t) (board frame -> world, mm) over ``wall_rgb`` as ``camera`` sees it,
    (h, w, 3) uint8 RGB (no noise)."""
    from ..cameras.calib import board_image

    margin = 10.0
    s = BOARD_PX_PER_MM
    pattern = board_image(board, s, margin) if pattern is None else pattern
    w_mm, h_mm = board.size_mm
    # board-image pixel (col, row) -> board-frame (x, y) mm: x right, y up, origin at the centre
    A = np.array(
        [[1 / s, 0, 0.5 / s - w_mm / 2 - margin], [0, -1 / s, h_mm / 2 + margin - 0.5 / s], [0, 0, 1]]
    )
    M = camera.R @ R
    Hc = camera.K @ np.column_stack([M[:, 0], M[:, 1], camera.R @ t + camera.t])
    ss = BOARD_SUPERSAMPLE
    # camera pixel centres at integers: supersampled pixel (u + 0.5) * ss - 0.5
    S = np.array([[ss, 0, 0.5 * ss - 0.5], [0, ss, 0.5 * ss - 0.5], [0, 0, 1]])
    H = S @ Hc @ A
    size = (camera.width * ss, camera.height * ss)
    img = cv2.warpPerspective(pattern, H, size, flags=cv2.INTER_LINEAR, borderValue=0)
    cover = cv2.warpPerspective(np.full(pattern.shape, 255, np.uint8), H, size, flags=cv2.INTER_NEAREST)
    small = cv2.resize(img.astype(np.float32), (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    alpha = cv2.resize(
        cover.astype(np.float32) / 255, (camera.width, camera.height), interpolation=cv2.INTER_AREA
    )
    grey = np.repeat(small[..., None], 3, axis=2) * 0.9  # the self-lit pattern a little below white
    out = wall_rgb * (1 - alpha[..., None]) + grey * alpha[..., None]
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def _writer(path, camera, fps):
    path.parent.mkdir(parents=True, exist_ok=True)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*FOURCC), fps, (camera.width, camera.height))
    if not vw.isOpened():
        raise HandHullError(f"this OpenCV cannot write {FOURCC} video {path}")
    return vw


def write_footage(out, rig, poses, cameras, *, board=None, target=None, seed=0, fps=30.0, noise=NOISE_LEVELS):
    """Film ``poses`` (n, d) of ``rig`` with ``cameras``, the board and the plates into ``out``
    (layout in the module doc). Returns {"board_views": [...], "frames": n}."""
    from ..cameras.calib import board_image, make_board, write_board
    from ..cameras.camera import DEFAULT_TARGET_MM, save_cameras
    from ..model.kinematics import forward_nb
    from ..model.surface import build_surface, posed_vertices

    out = Path(out)
    poses = np.atleast_2d(np.asarray(poses, np.float64))
    if poses.shape[1] != rig.n_dofs or len(poses) == 0:
        raise HandHullError(f"poses must be (n, {rig.n_dofs}) for rig {rig.name}, got {poses.shape}")
    board = make_board((7, 5), 30.0) if board is None else board
    target = np.asarray(DEFAULT_TARGET_MM if target is None else target, np.float64)
    rng = np.random.default_rng([seed, 11])
    walls = _wall(cameras, seed)
    surface = build_surface(rig)
    writers = [_writer(out / "videos" / f"{c.name}{SUFFIX}", c, fps) for c in cameras]
    try:
        previous = images = None
        for q in poses:
            if previous is None or not np.array_equal(q, previous):  # a held pose is rendered once
                rig.check_limits(q)
                verts = posed_vertices(surface, forward_nb(rig, q, None))
                images, _ = render_shaded(verts, surface.faces, cameras, seed=seed, noise=0.0)
                previous = q
            for vw, img in zip(writers, images):
                vw.write(_noisy(img, rng, noise))
    finally:
        for vw in writers:
            vw.release()
    (out / "plates").mkdir(parents=True, exist_ok=True)
    for c, wall in zip(cameras, walls):
        cv2.imwrite(str(out / "plates" / f"{c.name}.png"), _noisy(wall, rng, noise))
    views = board_views(cameras, board, target, seed)
    pattern = board_image(board, BOARD_PX_PER_MM, 10.0)
    for c, wall in zip(cameras, walls):
        vw = _writer(out / "board" / c.name / f"board{SUFFIX}", c, fps)
        try:
            for R, t, seen in views:
                img = render_board(c, board, R, t, wall, pattern) if c.name in seen else wall
                vw.write(_noisy(img, rng, noise))
        finally:
            vw.release()
    write_board(out / "board.png", board)
    save_cameras(out / "cameras_true.json", cameras)
    truth = {
        "rig": rig.name,
        "dof_names": list(rig.dof_names),
        "poses": poses.tolist(),
        "board_views": [{"R": R.tolist(), "t": t.tolist(), "cameras": s} for R, t, s in views],
    }
    (out / "truth.json").write_text(json.dumps(truth) + "\n", encoding="utf-8")
    return {"board_views": views, "frames": len(poses)}
