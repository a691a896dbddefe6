"""Fisheye lenses (OpenCV's fisheye model) and the virtual pinhole camera that stands in for one.

The lens model (projection, viewing rays) is :mod:`engine.cameras.fisheye_lens`, re-exported
here. Units mm and px; frames those of :mod:`engine.cameras.camera`.

Downstream of calibration (carving, fitting, tracking) the engine works with pinhole cameras:
:func:`virtual_pinhole` gives a fisheye camera's stand-in, a distortion-free pinhole with the same
pose and the fisheye's focal length (times ``scale``) whose image is grown to hold the whole
fisheye picture up to :data:`MAX_ANGLE_DEG` off the axis. Its masks are the fisheye masks remapped
by :func:`remap_mask`, conservatively: every fisheye pixel that is foreground marks every virtual
pixel its square touches, so a point of the hand seen in a fisheye foreground pixel projects into
a foreground virtual pixel (the carved hull keeps it). :func:`pinhole_views` maps a whole rig;
:func:`engine.capture.masks.load_masks` remaps masks read for a virtual camera, so a command does
``cams = pinhole_views(load_cameras(path))`` once (:func:`engine.cli.common.load_rig_cameras`)
and everything after it is unchanged. The conservative masks are up to a pixel fat, which would
bias a fit's silhouette term, so each also carries its samples at the virtual pixel centres
(:class:`FisheyeMask`, :func:`fit_masks`): carve with the masks, fit with ``fit_masks(masks)``.
Measured (tests/engine/cameras/test_fisheye.py, 8 cameras at 640 x 480, f = 330 px): every
surface vertex of a posed hand that all the fisheye pictures see lies inside the hull carved from
them (the pinhole twin of the same K, whose pictures are narrower, keeps 94-99.96 %), with 7-9 %
more voxels than the twin's hull; finger error of the fit 0.48 deg against 0.40 from the twin's
masks (0.92 with the conservative masks in the fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import CameraError
from .camera import MAX_PIXELS, MAX_SIDE_PX, Camera, make_camera
from .fisheye_lens import _dtheta_d, fisheye_rays, project_fisheye, theta_d

__all__ = [
    "MAX_ANGLE_DEG",
    "FisheyeMask",
    "VirtualCamera",
    "fisheye_rays",
    "fit_masks",
    "pinhole_views",
    "project_fisheye",
    "remap_mask",
    "remap_masks",
    "source_of",
    "theta_d",
    "virtual_pinhole",
]

#: The virtual pinhole sees the fisheye picture up to this angle off the optical axis, deg: a
#: pinhole's image grows as tan(theta) (x 3.7 at 75 deg), so wider rays (rarely where a hand is:
#: aim the cameras at it) are left out, and fisheye pixels beyond it are not remapped.
MAX_ANGLE_DEG = 75.0


def _check_monotonic(cam, theta_max):
    th = np.linspace(0.0, theta_max, 2001)
    if np.any(np.diff(theta_d(th, cam.fisheye_dist)) <= 0):
        raise CameraError(
            f"camera {cam.name!r}: its fisheye distortion {cam.fisheye_dist.tolist()} folds the image "
            f"back (theta_d stops growing before {math.degrees(theta_max):.0f} deg off the axis); "
            "recalibrate"
        )


def _border_angle(cam) -> float:
    """Largest angle off the axis (rad) at which the fisheye picture's border is seen."""
    w, h = cam.width, cam.height
    corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [-0.5, h - 0.5], [w - 0.5, h - 0.5]])
    rd = np.hypot((corners[:, 0] - cam.K[0, 2]) / cam.K[0, 0], (corners[:, 1] - cam.K[1, 2]) / cam.K[1, 1])
    return float(rd.max())  # theta_d at the farthest corner: an upper bound to search up to


@dataclass(frozen=True, eq=False)
class VirtualCamera(Camera):
    """A :class:`~engine.cameras.camera.Camera` (distortion-free pinhole) standing in for the
    fisheye camera ``source``.

    ``box`` (4, h, w) int32, h x w the fisheye image: per fisheye pixel the virtual columns
    c0..c1 and rows r0..r1 its square touches (c1 < c0 where the pixel is beyond the view).
    ``nearest`` (H, W) int32, H x W the virtual image: per virtual pixel the flat index of the
    fisheye pixel its centre's ray falls in, -1 outside the fisheye picture."""

    source: Camera | None = None
    box: np.ndarray | None = field(default=None, repr=False)
    nearest: np.ndarray | None = field(default=None, repr=False)


class FisheyeMask(np.ndarray):
    """A virtual camera's mask as :func:`remap_mask` makes it: the conservative remap (what the
    carver needs), carrying in ``centres`` the remap sampled at the virtual pixels' centres
    (unbiased: what a silhouette term of a fit needs; the conservative one is fat by up to a
    pixel). Any other array operation gives a plain array."""

    centres: np.ndarray | None = None
    #: The fisheye mask it was remapped from (where it touches the picture's border: the
    #: ``--forearm auto`` rule, :mod:`engine.capture.border`).
    fisheye: np.ndarray | None = None


def fit_masks(masks) -> list:
    """The masks a fit compares the model's silhouette with: each :class:`FisheyeMask`'s centre
    samples, any other mask as it is."""
    return [m.centres if isinstance(m, FisheyeMask) and m.centres is not None else m for m in masks]


def source_of(cam):
    """The fisheye camera a virtual pinhole stands in for, or None for any other camera."""
    return cam.source if isinstance(cam, VirtualCamera) else None


def virtual_pinhole(cam, scale: float = 1.0, max_angle_deg: float = MAX_ANGLE_DEG):
    """The pinhole stand-in of a fisheye camera (module doc); any other camera is returned as is.

    Parameters
    ----------
    cam : Camera
    scale : float
        Virtual focal length / fisheye focal length (1: the fisheye's resolution at the centre).
    max_angle_deg : float
        How far off the axis the virtual image reaches, deg (0..85).

    Returns
    -------
    Camera : distortion-free, same name and pose; ``source_of`` gives ``cam`` back.
    """
    if not cam.is_fisheye:
        return cam
    if not (math.isfinite(scale) and 0.05 <= scale <= 4.0):
        raise CameraError(f"virtual pinhole scale must be 0.05..4, got {scale!r}")
    if not (math.isfinite(max_angle_deg) and 0 < max_angle_deg <= 85):
        raise CameraError(f"max_angle_deg must be in (0, 85], got {max_angle_deg!r}")
    theta_max = math.radians(max_angle_deg)
    _check_monotonic(cam, min(theta_max, max(_border_angle(cam) * 1.5, 0.1)))
    w, h = cam.width, cam.height
    # the pixel lattice at half-pixel steps: corners, edge midpoints and centres of every pixel
    gu = np.arange(2 * w + 1) * 0.5 - 0.5
    gv = np.arange(2 * h + 1) * 0.5 - 0.5
    xn, yn = _to_normalised(gu[None, :], gv[:, None], cam, theta_max)  # NaN beyond theta_max
    fx, fy = scale * cam.K[0, 0], scale * cam.K[1, 1]
    lo_x, hi_x = np.nanmin(xn), np.nanmax(xn)
    lo_y, hi_y = np.nanmin(yn), np.nanmax(yn)
    for _ in range(60):  # shrink the focal length until the image fits the camera limits
        W = int(math.ceil((hi_x - lo_x) * fx)) + 1
        H = int(math.ceil((hi_y - lo_y) * fy)) + 1
        if W <= MAX_SIDE_PX and H <= MAX_SIDE_PX and W * H <= MAX_PIXELS:
            break
        fx, fy = 0.9 * fx, 0.9 * fy
    cx, cy = -lo_x * fx, -lo_y * fy  # pixel centres at integers: the leftmost ray on pixel 0
    K = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    virt = make_camera(cam.name, W, H, K, cam.R, cam.t)
    pu, pv = fx * xn + cx, fy * yn + cy  # lattice in virtual pixels
    box = np.empty((4, h, w), np.int32)
    # per pixel the bounding box of its 3 x 3 lattice points; a virtual pixel c covers
    # [c - 0.5, c + 0.5]; a hair of slack for the edges' bend between lattice points (far below a
    # pixel: the lattice is at half-pixel steps)
    bad = np.zeros((h, w), bool)
    for i, (a, n) in enumerate(((pu, W), (pv, H))):
        lo = np.full((h, w), np.inf)
        hi = np.full((h, w), -np.inf)
        for di in range(3):
            for dj in range(3):
                win = a[di : di + 2 * h : 2, dj : dj + 2 * w : 2]
                bad |= ~np.isfinite(win)
                np.fmin(lo, win, out=lo)
                np.fmax(hi, win, out=hi)
        lo[bad], hi[bad] = 0.0, 0.0
        box[2 * i] = np.floor(lo + 0.5 - 0.02).clip(0, n - 1)
        box[2 * i + 1] = np.floor(hi + 0.5 + 0.02).clip(0, n - 1)
    box[0][bad], box[1][bad] = 1, 0  # beyond the virtual view: marks nothing
    box.setflags(write=False)
    # the fisheye pixel under each virtual pixel centre
    gx = (np.arange(W) - cx) / fx
    gy = (np.arange(H) - cy) / fy
    r = np.hypot(gx[None, :], gy[:, None])
    th = np.arctan(r)
    s = np.where(r > 1e-12, theta_d(th, cam.fisheye_dist) / np.maximum(r, 1e-300), 1.0)
    u = np.floor(cam.K[0, 0] * s * gx[None, :] + cam.K[0, 2] + 0.5).ravel()
    v = np.floor(cam.K[1, 1] * s * gy[:, None] + cam.K[1, 2] + 0.5).ravel()
    ok = (u >= 0) & (u < w) & (v >= 0) & (v < h) & (th <= theta_max).ravel()
    nearest = np.full(W * H, -1, np.int32)
    nearest[ok] = (v[ok] * w + u[ok]).astype(np.int32)
    nearest = nearest.reshape(H, W)
    nearest.setflags(write=False)
    return VirtualCamera(
        virt.name,
        virt.width,
        virt.height,
        virt.K,
        virt.R,
        virt.t,
        virt.dist,
        source=cam,
        box=box,
        nearest=nearest,
    )


def _to_normalised(u, v, cam, theta_max):
    """Fisheye pixels (arrays, broadcast) -> pinhole normalised (x / z, y / z), NaN beyond
    ``theta_max`` rad: theta_d inverted by a table (theta_d rises on [0, theta_max]: checked by
    the caller) and two Newton steps (1e-12 rad)."""
    k = cam.fisheye_dist
    xd = (np.asarray(u, np.float64) - cam.K[0, 2]) / cam.K[0, 0]
    yd = (np.asarray(v, np.float64) - cam.K[1, 2]) / cam.K[1, 1]
    rd = np.hypot(xd, yd)
    tt = np.linspace(0.0, theta_max, 4097)
    td = theta_d(tt, k)
    rising = np.flatnonzero(np.diff(td) <= 0)
    stop = len(tt) if not len(rising) else int(rising[0]) + 1  # a table np.interp can use
    th = np.interp(rd, td[:stop], tt[:stop], right=np.nan)
    for _ in range(2):
        th = th - (theta_d(th, k) - rd) / _dtheta_d(th, k)
    with np.errstate(invalid="ignore"):
        s = np.where(rd > 1e-12, np.tan(th) / np.maximum(rd, 1e-300), 1.0)
        s = np.where(th <= theta_max, s, np.nan)
    return xd * s, yd * s


def pinhole_views(cameras, scale: float = 1.0, max_angle_deg: float = MAX_ANGLE_DEG) -> list:
    """Every fisheye camera of a rig replaced by its :func:`virtual_pinhole`; the others kept."""
    return [virtual_pinhole(c, scale, max_angle_deg) for c in cameras]


def remap_mask(mask, virt) -> FisheyeMask:
    """A fisheye mask (source size) -> the virtual pinhole's mask, (H, W) uint8 in {0, 255}.

    Conservative (module doc): each foreground fisheye pixel marks the virtual pixels its square
    touches; foreground beyond the virtual view (over ``max_angle_deg`` off the axis) is dropped.
    Its ``centres`` (:class:`FisheyeMask`) are the samples at the virtual pixel centres, for fits.
    """
    if not isinstance(virt, VirtualCamera):
        raise CameraError(f"camera {getattr(virt, 'name', '?')!r} is not a virtual pinhole of a fisheye")
    src, box = virt.source, virt.box
    m = np.asarray(mask)
    if m.shape != (src.height, src.width):
        raise CameraError(
            f"fisheye mask for camera {src.name!r} has shape {m.shape}, expected ({src.height}, {src.width})"
        )
    rows, cols = np.nonzero(m > 0)
    c0, c1, r0, r1 = (b[rows, cols] for b in box)
    out = np.zeros((virt.height, virt.width), np.uint8)
    keep = c1 >= c0
    c0, c1, r0, r1 = c0[keep], c1[keep], r0[keep], r1[keep]
    sx, sy = c1 - c0, r1 - r0
    for dy in range(int(sy.max()) + 1 if len(sy) else 0):
        for dx in range(int(sx.max()) + 1):
            sel = (dx <= sx) & (dy <= sy)
            out[r0[sel] + dy, c0[sel] + dx] = 255
    flat = np.concatenate([np.where(m.ravel() > 0, 255, 0).astype(np.uint8), [0]])
    out = out.view(FisheyeMask)
    out.centres = flat[virt.nearest]  # index -1: the appended background
    out.fisheye = m
    return out


def remap_masks(masks, cameras) -> list:
    """In-memory masks, one per camera of ``cameras`` (virtual pinholes from
    :func:`pinhole_views` and others): a virtual camera's fisheye mask remapped by
    :func:`remap_mask`, any other mask passed through."""
    if len(masks) != len(cameras):
        raise CameraError(f"{len(masks)} masks for {len(cameras)} cameras: give one mask per camera")
    return [remap_mask(m, c) if isinstance(c, VirtualCamera) else m for m, c in zip(masks, cameras)]
