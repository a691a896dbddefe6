"""Calibrated cameras in the OpenCV pinhole convention, ``cameras.json`` I/O and rig layouts.

Convention (the only one in the engine): world units mm; camera frame x right, y down, z
forward; ``x_cam = R @ X + t``; ``pixel = K @ x_cam / z`` after OpenCV's radial-tangential
distortion ``dist = [k1, k2, p1, p2, k3]`` of the normalised point (the one kernel of
:mod:`engine.cameras.projection`, which also states the near plane). A camera with
``lens = "fisheye"`` follows OpenCV's fisheye model instead (``fisheye_dist = [k1, k2, k3, k4]``,
``dist`` all zero; :mod:`engine.cameras.fisheye`, which also turns it into the virtual pinhole
that carving and fitting use); ``cameras.json`` holds ``"lens"`` and ``"fisheye_dist"`` only for
such a camera, so pinhole files are unchanged. Pixel centres at integer
coordinates, so the image spans [-0.5, W - 0.5] x [-0.5, H - 0.5]; masks are indexed
``[row, col]`` = ``[y, x]`` with row 0 at the top. Blender <-> OpenCV lives in ``addon/``.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import CameraError
from ..jsonio import read_json
from .fisheye_lens import project_fisheye
from .projection import distort_points, project_points

#: Centre of the default hand (hand31, 189 mm) at rest, mm: where layouts aim by default.
DEFAULT_TARGET_MM = (0.0, 95.0, 0.0)
#: Radius of the sphere a layout's default focal length frames (covers a hand in any pose).
DEFAULT_FRAMED_RADIUS_MM = 125.0
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
#: Physical bounds of a camera, refused beyond (cameras.json, layouts, calibration results).
#: Image sides up to 16384 px and 64 Mpx (8K video is 33 Mpx; a mask is one byte a pixel, so
#: this keeps 8 views under 0.5 GB).
MAX_SIDE_PX, MAX_PIXELS = 16384, 64_000_000
#: Focal lengths fx, fy in px: 1 px to 10^6 px (a 1 m telephoto on a 1 um pixel).
FOCAL_RANGE_PX = (1.0, 1.0e6)
#: The principal point lies within one image size of the image: -W <= cx <= 2W, -H <= cy <= 2H.
#: The camera centre and |t| stay within 10^6 mm (1 km) of the world origin (the hand is mm-sized).
MAX_TRANSLATION_MM = 1.0e6
#: |k1|, |k2|, |k3| <= 1000 and |p1|, |p2| <= 1: far beyond any real lens in OpenCV's 5-term
#: model (fitted values are typically below 10 and 0.01); larger is a broken calibration.
MAX_RADIAL, MAX_TANGENTIAL = 1000.0, 1.0


@dataclass(frozen=True, eq=False)
class Camera:
    """One calibrated camera.

    Attributes
    ----------
    name : str
        Unique, usable as a file name (masks are ``<name>.png``).
    width, height : int
        Image size in pixels.
    K : (3, 3) float64
        Intrinsics (fx, fy, cx, cy; no skew).
    R : (3, 3) float64
        World -> camera rotation.
    t : (3,) float64, mm
        World -> camera translation.
    dist : (5,) float64
        k1, k2, p1, p2, k3 (all zero for a fisheye camera).
    lens : {"pinhole", "fisheye"}
        The projection model (module doc).
    fisheye_dist : (4,) float64 or None
        OpenCV fisheye k1, k2, k3, k4 when ``lens == "fisheye"``, else None.
    """

    name: str
    width: int
    height: int
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    dist: np.ndarray
    lens: str = "pinhole"
    fisheye_dist: np.ndarray | None = None

    @property
    def center(self) -> np.ndarray:
        """Camera centre in the world, (3,) mm."""
        return -self.R.T @ self.t

    @property
    def has_distortion(self) -> bool:
        """Any lens distortion: radial-tangential terms, or a fisheye lens."""
        return self.is_fisheye or bool(np.any(self.dist != 0.0))

    @property
    def is_fisheye(self) -> bool:
        return self.lens == "fisheye"

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World (n, 3) mm -> camera frame (n, 3) mm."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points (n, 3) mm -> pixels (n, 2) (x = column, y = row); NaN at or behind the
        near plane (camera depth ``z <= NEAR_MM`` = 1 mm, :mod:`engine.cameras.projection`); a
        fisheye camera through :func:`engine.cameras.fisheye_lens.project_fisheye`."""
        if self.is_fisheye:
            return project_fisheye(points, self.R, self.t, self.K, self.fisheye_dist)
        return project_points(points, self.R, self.t, self.K, self.dist)

    def to_dict(self) -> dict:
        d = {
            "name": self.name,
            "width": int(self.width),
            "height": int(self.height),
            "K": self.K.tolist(),
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "dist": self.dist.tolist(),
        }
        if self.is_fisheye:
            del d["dist"]
            d.update(lens="fisheye", fisheye_dist=self.fisheye_dist.tolist())
        return d


def distort(xn, yn, dist):
    """OpenCV radial-tangential distortion of normalised coordinates (arrays) -> (xd, yd).

    The kernel of :mod:`engine.cameras.projection` (:func:`~engine.cameras.projection.distort_points`)."""
    return distort_points(xn, yn, dist)


def make_camera(name, width, height, K, R, t, dist=None, lens="pinhole", fisheye_dist=None) -> Camera:
    """Validated :class:`Camera` (raises :class:`CameraError` naming the camera and field).

    ``lens="fisheye"`` needs ``fisheye_dist`` (4 numbers k1..k4) and no non-zero ``dist``."""
    where = f"camera {name!r}"
    if not isinstance(name, str) or not _NAME_RE.match(name) or name in (".", ".."):
        raise CameraError(
            f"camera name {name!r} must be 1-64 letters, digits, '_', '-' or '.', and not '.' or '..' "
            "(it names files)"
        )
    for key, v in (("width", width), ("height", height)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 0 < v <= MAX_SIDE_PX:
            raise CameraError(f"{where}: {key} must be an integer 1..{MAX_SIDE_PX} px, got {v!r}")
    if width * height > MAX_PIXELS:
        raise CameraError(f"{where}: {width}x{height} is over {MAX_PIXELS / 1e6:g} Mpx; use smaller images")
    arrays = {}
    for key, v, shape in (("K", K, (3, 3)), ("R", R, (3, 3)), ("t", t, (3,))):
        try:
            a = np.array(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise CameraError(f"{where}: {key} must be numbers of shape {shape}") from None
        if a.shape != shape:
            raise CameraError(f"{where}: {key} has shape {a.shape}, expected {shape}")
        if not np.isfinite(a).all():
            raise CameraError(f"{where}: {key} contains NaN or infinity; recalibrate or fix the file")
        arrays[key] = a
    K, R = arrays["K"], arrays["R"]
    lo, hi = FOCAL_RANGE_PX
    if not (lo <= K[0, 0] <= hi and lo <= K[1, 1] <= hi):
        raise CameraError(
            f"{where}: focal lengths fx={K[0, 0]:g}, fy={K[1, 1]:g} px must be {lo:g}..{hi:g} px"
        )
    if not (-width <= K[0, 2] <= 2 * width and -height <= K[1, 2] <= 2 * height):
        raise CameraError(
            f"{where}: principal point ({K[0, 2]:g}, {K[1, 2]:g}) px is more than one image size "
            f"outside the {width}x{height} image"
        )
    if np.abs(arrays["t"]).max() > MAX_TRANSLATION_MM:
        raise CameraError(
            f"{where}: translation t is beyond {MAX_TRANSLATION_MM:g} mm (t in mm, not m or um?)"
        )
    if abs(K[0, 1]) > 1e-9 or np.abs(K[2] - [0, 0, 1]).max() > 1e-9 or abs(K[1, 0]) > 1e-9:
        raise CameraError(f"{where}: K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
        raise CameraError(f"{where}: R is not a rotation matrix (orthonormal, det +1)")
    if dist is None:
        dist = np.zeros(5)
    else:
        try:
            dist = np.array(dist, dtype=np.float64).ravel()
        except (TypeError, ValueError):
            raise CameraError(f"{where}: dist must be a list of numbers") from None
        if dist.size not in (0, 4, 5):
            raise CameraError(f"{where}: dist needs 4 or 5 values [k1, k2, p1, p2, k3], got {dist.size}")
        if not np.isfinite(dist).all():
            raise CameraError(f"{where}: dist contains NaN or infinity")
        dist = np.concatenate([dist, np.zeros(5 - dist.size)])
        if np.abs(dist[[0, 1, 4]]).max() > MAX_RADIAL or np.abs(dist[2:4]).max() > MAX_TANGENTIAL:
            raise CameraError(
                f"{where}: distortion {dist.tolist()} is out of range (|k1|, |k2|, |k3| <= "
                f"{MAX_RADIAL:g}, |p1|, |p2| <= {MAX_TANGENTIAL:g}); recalibrate"
            )
    kb = _check_lens(where, lens, dist, fisheye_dist)
    for a in (K, R, arrays["t"], dist) + (() if kb is None else (kb,)):
        a.setflags(write=False)
    return Camera(name, int(width), int(height), K, R, arrays["t"], dist, lens, kb)


def _check_lens(where, lens, dist, fisheye_dist):
    """The validated ``fisheye_dist`` of a fisheye lens ((4,) float64), None for a pinhole."""
    if lens not in ("pinhole", "fisheye"):
        raise CameraError(f"{where}: lens must be 'pinhole' or 'fisheye', got {lens!r}")
    if lens == "pinhole":
        if fisheye_dist is not None:
            raise CameraError(f"{where}: fisheye_dist is given but the lens is 'pinhole'")
        return None
    if np.any(dist != 0.0):
        raise CameraError(
            f"{where}: a fisheye camera takes fisheye_dist [k1, k2, k3, k4], not the pinhole's dist"
        )
    try:
        kb = np.array(fisheye_dist, dtype=np.float64).ravel() if fisheye_dist is not None else None
    except (TypeError, ValueError):
        kb = None
    if kb is None or kb.size != 4 or not np.isfinite(kb).all():
        raise CameraError(f"{where}: a fisheye camera needs fisheye_dist: 4 finite numbers k1..k4")
    if np.abs(kb).max() > MAX_RADIAL:
        raise CameraError(f"{where}: fisheye_dist {kb.tolist()} is out of range (|k| <= {MAX_RADIAL:g})")
    return kb


def load_cameras(path) -> list:
    """Read ``cameras.json`` -> list of :class:`Camera` (validated)."""
    return cameras_from_dict(read_json(path, CameraError, "cameras file"), str(path))


def cameras_from_dict(data, where="cameras") -> list:
    if not isinstance(data, dict) or not isinstance(data.get("cameras"), list):
        raise CameraError(f'{where}: expected {{"units": "mm", "cameras": [...]}}')
    if data.get("units", "mm") != "mm":
        raise CameraError(f"{where}: units must be 'mm', got {data.get('units')!r}")
    if not data["cameras"]:
        raise CameraError(f"{where}: no cameras listed")
    cams = []
    for k, c in enumerate(data["cameras"]):
        if not isinstance(c, dict):
            raise CameraError(f"{where}: camera #{k + 1} is not an object")
        missing = [f for f in ("name", "width", "height", "K", "R", "t") if f not in c]
        if missing:
            raise CameraError(f"{where}: camera #{k + 1} ({c.get('name', '?')}) lacks {', '.join(missing)}")
        extra = sorted(set(c) - {"name", "width", "height", "K", "R", "t", "dist", "lens", "fisheye_dist"})
        if extra:
            raise CameraError(f"{where}: camera {c['name']!r} has unknown field {extra[0]!r}")
        cams.append(
            make_camera(
                c["name"],
                c["width"],
                c["height"],
                c["K"],
                c["R"],
                c["t"],
                c.get("dist"),
                c.get("lens", "pinhole"),
                c.get("fisheye_dist"),
            )
        )
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CameraError(f"{where}: duplicate camera name {dup[0]!r}")
    return cams


def save_cameras(path, cameras) -> None:
    """Write ``cameras.json`` (atomically: :mod:`engine.io.atomic`)."""
    from ..io.atomic import write_text

    write_text(path, json.dumps({"units": "mm", "cameras": [c.to_dict() for c in cameras]}, indent=1) + "\n")


# ---------------------------------------------------------------------------------------------
# layouts


def look_at(center, target, up=(0.0, 0.0, 1.0)):
    """(R, t) of a camera at ``center`` looking at ``target``, image up along ``up``.

    Falls back to +Y as up when the view is within 5 deg of ``up``.
    """
    center = np.asarray(center, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - center
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=np.float64)
    if abs(z @ up) > math.cos(math.radians(5)):
        up = np.array([0.0, 1.0, 0.0])
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ center


def default_focal(width, height, radius_mm, framed_radius_mm=DEFAULT_FRAMED_RADIUS_MM) -> float:
    """Focal length (px) that fits a sphere of ``framed_radius_mm`` at ``radius_mm`` in the image."""
    if radius_mm <= framed_radius_mm:
        raise CameraError(
            f"camera radius {radius_mm:g} mm must exceed the framed radius {framed_radius_mm:g} mm"
        )
    half = math.asin(framed_radius_mm / radius_mm)
    return 0.5 * min(width, height) / math.tan(half)


def line_directions(count: int, iterations: int = 300) -> np.ndarray:
    """``count`` unit vectors whose lines through the origin are spread as far apart as possible.

    Opposite cameras see the same outline, so a layout should spread view *lines*, not points:
    repulsion on the projective plane from a Fibonacci start (deterministic), then each line's
    sign chosen greedily to spread the camera positions too. No two results are opposite.
    """
    i = np.arange(count) + 0.5
    z = 1 - i / count  # upper hemisphere: every line once
    phi = i * math.pi * (3 - math.sqrt(5))
    d = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z])
    if count > 1:
        step = 0.05
        for _ in range(iterations):
            dots = d @ d.T
            np.fill_diagonal(dots, 0.0)
            # energy sum 1 / (1 - (d_i . d_j)^2): gradient pushes lines apart, sign-free
            w = 2 * dots / np.maximum(1 - dots**2, 1e-6) ** 2
            g = w @ d
            g -= d * np.sum(g * d, axis=1, keepdims=True)
            n = np.linalg.norm(g, axis=1, keepdims=True)
            d = d - step * g / np.maximum(n.max(), 1e-12)
            d /= np.linalg.norm(d, axis=1, keepdims=True)
    out = [d[0]]
    for v in d[1:]:
        # the sign that keeps this camera farthest from those placed so far
        out.append(max((v, -v), key=lambda s: -max(float(s @ o) for o in out)))
    return np.array(out)


def make_layout(
    kind: str,
    count: int,
    radius_mm: float,
    width: int,
    height: int,
    focal_px: float | None = None,
    target=DEFAULT_TARGET_MM,
    prefix="cam",
) -> list:
    """Generate a camera rig aimed at ``target``.

    kind : "sphere" spreads the view lines over a sphere (no opposing pairs; see
        :func:`line_directions`); "ring" places the cameras on a circle around the hand's long
        axis (world Y through ``target``), view lines evenly over 180 deg and every second
        camera on the far side, so that no two are opposite.
    """
    if kind not in ("ring", "sphere"):
        raise CameraError(f"layout {kind!r} is not 'ring' or 'sphere'")
    if not isinstance(count, int) or not 1 <= count <= 64:
        raise CameraError(f"camera count must be 1..64, got {count!r}")
    if not (
        isinstance(radius_mm, (int, float))
        and math.isfinite(radius_mm)
        and 0 < radius_mm <= MAX_TRANSLATION_MM
    ):
        raise CameraError(
            f"radius must be a positive number of mm up to {MAX_TRANSLATION_MM:g}, got {radius_mm!r}"
        )
    target = np.asarray(target, dtype=np.float64)
    if target.shape != (3,) or not np.isfinite(target).all() or np.abs(target).max() > MAX_TRANSLATION_MM:
        raise CameraError(
            f"target must be 3 finite numbers within {MAX_TRANSLATION_MM:g} mm, got {target.tolist()}"
        )
    if not (0 < width <= MAX_SIDE_PX and 0 < height <= MAX_SIDE_PX) or width * height > MAX_PIXELS:
        raise CameraError(
            f"image size {width}x{height} must be 1..{MAX_SIDE_PX} px a side "
            f"and at most {MAX_PIXELS / 1e6:g} Mpx"
        )
    f = default_focal(width, height, radius_mm) if focal_px is None else float(focal_px)
    if not (math.isfinite(f) and f > 0):
        raise CameraError(f"focal length must be a positive number of px, got {focal_px!r}")
    target = np.asarray(target, dtype=np.float64)
    if kind == "sphere":
        dirs = line_directions(count)
    else:
        # view lines spread evenly over 180 deg around the long axis, every second camera on
        # the far side: cameras all round, none opposite another
        a = math.pi * np.arange(count) / count + math.pi * (np.arange(count) % 2)
        dirs = np.column_stack([np.sin(a), np.zeros(count), np.cos(a)])
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    cams = []
    for k, d in enumerate(dirs):
        R, t = look_at(target + radius_mm * d, target)
        cams.append(make_camera(f"{prefix}{k + 1:02d}", width, height, K, R, t))
    return cams
