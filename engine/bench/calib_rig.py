"""The calibration benchmark's synthetic rigs: distorted cameras, board poses, ray-cast renders of
the printed ChArUco board with sensor noise and blur, and (for the scale row) projected corners
with noise instead of renders. Units mm and px; cameras in the engine's OpenCV convention.

The renders (:func:`render_board`, which ``tests/engine/cameras/test_calib.py`` renders with too):
every pixel (``ss`` x ``ss`` samples) is traced through the camera's lens distortion to the board
plane and the board's printed image sampled there (``cv2.remap``), then blurred (a Gaussian of
``BLUR_PX``) and given Gaussian noise.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..cameras.calib import board_image, detect, make_board
from ..cameras.camera import distort, make_camera, make_layout

#: The issue's rig: 6 cameras of 1280x720 about 700 mm from the middle, barrel distortion.
SIZE = (1280, 720)
RADIUS_MM = 700.0
#: Camera layout (engine.cameras.camera.make_layout).
LAYOUT = "sphere"
#: Focal length, px: a 60 deg horizontal field of view, a common webcam's.
FOCAL_PX = 1100.0
#: k1 of the cameras, spread evenly over this range; k2 of all of them.
K1_RANGE = (-0.12, -0.02)
K2 = 0.05
#: Board texture scale (px per printed mm) and margin, as ``calib board``'s image.
PX_PER_MM = 8.0
MARGIN_MM = 10.0
#: Sensor noise (grey levels, standard deviation) and optical blur (Gaussian sigma, px).
NOISE = 4.0
BLUR_PX = 1.0


def rig_cameras(count=6, distortion=True, seed=0):
    """``count`` sphere-layout cameras at :data:`RADIUS_MM` aimed at the origin, with the
    distortion above (or none), principal points a little off centre (as real sensors)."""
    rng = np.random.default_rng(seed)
    base = make_layout(LAYOUT, count, RADIUS_MM, *SIZE, focal_px=FOCAL_PX, target=(0, 0, 0))
    k1 = np.linspace(*K1_RANGE, count) if count > 1 else np.array([K1_RANGE[0]])
    out = []
    for c, a in zip(base, k1):
        K = c.K.copy()
        K[0, 0] *= 1 + rng.uniform(-0.03, 0.03)
        K[1, 1] = K[0, 0] * (1 + rng.uniform(-0.002, 0.002))
        K[0, 2] += rng.uniform(-15, 15)
        K[1, 2] += rng.uniform(-10, 10)
        d = (a, K2, 0.0, 0.0, 0.0) if distortion else None
        out.append(make_camera(c.name, c.width, c.height, K, c.R, c.t, d))
    return out


def facing(normal, roll):
    """(3, 3) rotation whose z axis is ``normal`` (a board facing that way), turned by ``roll``
    rad about it."""
    z = np.asarray(normal, float) / np.linalg.norm(normal)
    x = np.cross([0.3, 0.5, 0.8], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    return np.column_stack([c * x + s * y, -s * x + c * y, z])


def sees(cam, board, R, t, max_tilt_deg=70.0, inside=0.5):
    """Whether ``cam`` sees the board at (R, t) well enough to detect it: its printed face turned
    towards the camera by at most ``max_tilt_deg`` and ``inside`` of its corners in the image."""
    n = cam.R @ R[:, 2]
    pc = cam.R @ t + cam.t
    if -n @ pc / np.linalg.norm(pc) < math.cos(math.radians(max_tilt_deg)):
        return False
    p = cam.project(board.object_points() @ R.T + t)
    ok = (p[:, 0] > 0) & (p[:, 0] < cam.width - 1) & (p[:, 1] > 0) & (p[:, 1] < cam.height - 1)
    return bool(ok.mean() >= inside)


def board_poses(cams, board, count=30, seed=0):
    """``count`` board poses (R (3, 3), t (3,) mm: board -> world), as someone waving a board
    through the rig would: each faces the camera seen least so far and its least-seen
    neighbour (normal between theirs, 20 deg of noise, any roll), placed along a ray of the
    first camera through a random point of its image (10-90 % of each side), from 150 mm before
    to 100 mm beyond the ray's point nearest the rig's middle."""
    rng = np.random.default_rng(seed + 1000)
    centres = np.array([c.center for c in cams])
    seen = np.zeros(len(cams))
    poses = []
    for _ in range(count):
        i = int(np.argmin(seen + rng.uniform(0, 0.5, len(cams))))
        c = cams[i]
        d = np.linalg.norm(centres - centres[i], axis=1)
        near = np.argsort(d)[1:3] if len(cams) > 2 else np.array([i])
        j = int(near[np.argmin(seen[near])])
        u = rng.uniform(0.1, 0.9) * c.width
        v = rng.uniform(0.1, 0.9) * c.height
        ray = c.R.T @ np.array([(u - c.K[0, 2]) / c.K[0, 0], (v - c.K[1, 2]) / c.K[1, 1], 1.0])
        ray /= np.linalg.norm(ray)
        t = c.center + ray * (-(c.center @ ray) + rng.uniform(-150, 100))
        a = centres[i] - t
        b = centres[j] - t
        n = a / np.linalg.norm(a) + rng.uniform(0.5, 1.0) * b / np.linalg.norm(b)
        n = n / np.linalg.norm(n) + rng.normal(0, 0.2, 3)
        R = facing(n, rng.uniform(0, 2 * math.pi))
        poses.append((R, t))
        seen += [sees(k, board, R, t) for k in cams]
    return poses


def camera_rays(cam, ss=2):
    """(h, w * ss * ss, 3) viewing rays (z = 1) of ``ss`` x ``ss`` samples per pixel of ``cam``,
    its lens distortion undone."""
    h, w = cam.height, cam.width
    off = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(w)[None, :, None, None] + off[None, None, None, :]) * np.ones((h, 1, ss, 1))
    v = (np.arange(h)[:, None, None, None] + off[None, None, :, None]) * np.ones((1, w, 1, ss))
    xd = (u.reshape(h, -1) - cam.K[0, 2]) / cam.K[0, 0]
    yd = (v.reshape(h, -1) - cam.K[1, 2]) / cam.K[1, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(20):  # undistort by fixed-point iteration
        dx, dy = distort(x, y, cam.dist)
        x, y = x + xd - dx, y + yd - dy
    return np.stack([x, y, np.ones_like(x)], -1)


def render_board(board, tex, cam, R, t, rays):
    """(h, w) float64 grey image of the board (board -> world: ``X = R @ Xb + t`` mm) seen by
    ``cam``, neither blurred nor noisy: each of ``rays`` (:func:`camera_rays` of ``cam``) meets
    the board plane and samples the printed image ``tex`` (:data:`PX_PER_MM`, :data:`MARGIN_MM`)
    there; the samples of a pixel are averaged, and what is off the board is mid grey."""
    h, w = cam.height, cam.width
    Rc, tc = cam.R @ R, cam.R @ t + cam.t
    s = (Rc[:, 2] @ tc) / (rays @ Rc[:, 2])
    Xb = (rays * s[..., None] - tc) @ Rc
    bw, bh = board.size_mm
    tu = np.where(s > 0, (Xb[..., 0] + bw / 2 + MARGIN_MM) * PX_PER_MM - 0.5, -1e4).astype(np.float32)
    tv = np.where(s > 0, (bh / 2 - Xb[..., 1] + MARGIN_MM) * PX_PER_MM - 0.5, -1e4).astype(np.float32)
    img = cv2.remap(tex, tu, tv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=128)
    return img.astype(np.float64).reshape(h, w, -1).mean(-1)


def render_views(board, cams, poses, seed=0, ss=2, progress=None):
    """Render every pose in every camera and detect the board.

    Returns {camera: {view id: Detection}} (views with no corner left out) and
    {camera: (width, height)}.
    """
    rng = np.random.default_rng(seed + 2000)
    tex = cv2.GaussianBlur(board_image(board, PX_PER_MM, MARGIN_MM), (0, 0), 1.5)
    dets = {}
    for c in cams:
        rays = camera_rays(c, ss)
        h, w = c.height, c.width
        dets[c.name] = {}
        for k, (R, t) in enumerate(poses):
            Rc, tc = c.R @ R, c.R @ t + c.t
            if (Rc[:, 2] @ tc) >= 0:  # the camera sees the board's back
                continue
            img = render_board(board, tex, c, R, t, rays)
            img = cv2.GaussianBlur(img, (0, 0), BLUR_PX) + rng.normal(0, NOISE, (h, w))
            d = detect(np.clip(np.round(img), 0, 255).astype(np.uint8), board)
            if len(d.ids):
                dets[c.name][f"{k:06d}"] = d
            if progress is not None:
                progress()
    return dets, {c.name: SIZE for c in cams}


def synthetic_views(board, cams, poses, noise_px=0.1, seed=0, min_corners=6):
    """Detections without rendering: every board corner inside the image of a camera that
    :func:`sees` the board (at any share inside), projected with its distortion, plus Gaussian
    noise of ``noise_px``; views with fewer than ``min_corners`` left out."""
    rng = np.random.default_rng(seed + 3000)
    obj = board.object_points()
    ids = np.arange(len(obj))
    from ..cameras.calib import Detection

    dets = {c.name: {} for c in cams}
    for k, (R, t) in enumerate(poses):
        X = obj @ R.T + t
        for c in cams:
            pc = X @ c.R.T + c.t
            if not sees(c, board, R, t, inside=0.0) or (pc[:, 2] < 50).any():
                continue
            p = c.project(X)
            ok = (p[:, 0] > 2) & (p[:, 0] < c.width - 3) & (p[:, 1] > 2) & (p[:, 1] < c.height - 3)
            if ok.sum() < min_corners:
                continue
            dets[c.name][f"{k:06d}"] = Detection(ids[ok], p[ok] + rng.normal(0, noise_px, (int(ok.sum()), 2)))
    return dets, {c.name: (c.width, c.height) for c in cams}


def default_board():
    """The benchmark's board: ``calib board``'s default, 7x5 squares of 30 mm."""
    return make_board((7, 5), 30.0)
