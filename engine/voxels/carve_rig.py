"""Camera preparation of the carve (:mod:`engine.voxels.carve` owns the rules, read its module
doc): the default root placement, the per-camera arrays of the kernels
(:mod:`engine.voxels.carve_kernels`' module doc has their layout), the distortion bounds' inputs,
and the cache of prepared rigs (a tracker carves every frame with one rig)."""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

from ..cameras.camera import Camera
from ..errors import CameraError

#: Root cube edge, mm: the paper's levels (6 = 8 mm ... 9 = 1 mm) imply 512 mm.
DEFAULT_ROOT_EDGE_MM = 512.0
#: Growth of the sampled undistorted image box (relative), covering the border between samples.
UNDISTORT_BOX_GROWTH = 0.02
#: Rigs whose prepared per-camera arrays are kept (:func:`_prepared_rig`).
RIG_CACHE_SIZE = 8
# ---------------------------------------------------------------------------------------------
# camera preparation (wrapper side)


def _radial_limit(dist: np.ndarray, r_cap: float) -> float:
    """Largest normalised radius <= r_cap up to which the radial distortion keeps increasing."""
    k1, k2, _, _, k3 = dist
    r = np.linspace(0.0, r_cap, 4097)
    r2 = r * r
    slope = 1.0 + 3.0 * k1 * r2 + 5.0 * k2 * r2 * r2 + 7.0 * k3 * r2 * r2 * r2
    bad = np.flatnonzero(slope <= 0.05)
    return r_cap if bad.size == 0 else 0.99 * float(r[bad[0]])


def _distortion_info(cam: Camera, pad_px: float) -> np.ndarray:
    """dinfo row (6,) float64: has_dist, undistorted image box (x0, x1, y0, y1), r_max^2."""
    if not cam.has_distortion:
        return np.zeros(6)
    import cv2

    w, h = cam.width, cam.height
    s = np.linspace(0.0, 1.0, 65)[:-1]
    x0, x1, y0, y1 = -pad_px, w - 1 + pad_px, -pad_px, h - 1 + pad_px
    border = np.concatenate(
        [
            np.column_stack([x0 + s * (x1 - x0), np.full_like(s, y0)]),
            np.column_stack([np.full_like(s, x1), y0 + s * (y1 - y0)]),
            np.column_stack([x1 - s * (x1 - x0), np.full_like(s, y1)]),
            np.column_stack([np.full_like(s, x0), y1 - s * (y1 - y0)]),
        ]
    )
    und = cv2.undistortPointsIter(
        border.reshape(-1, 1, 2),
        cam.K,
        cam.dist,
        None,
        None,
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12),
    ).reshape(-1, 2)
    if not np.isfinite(und).all():
        raise CameraError(
            f"camera {cam.name!r}: its distortion cannot be inverted over the image; "
            "check dist in the calibration"
        )
    lo, hi = und.min(axis=0), und.max(axis=0)
    grow = UNDISTORT_BOX_GROWTH * (hi - lo)
    lo, hi = lo - grow, hi + grow
    r_img = float(np.hypot(np.maximum(abs(lo), abs(hi))[0], np.maximum(abs(lo), abs(hi))[1]))
    r_max = _radial_limit(cam.dist, 4.0 * r_img)
    if r_max <= float(np.hypot(*np.abs(und).max(axis=0))):
        raise CameraError(
            f"camera {cam.name!r}: its radial distortion folds back inside the image (at normalised "
            f"radius {r_max:.3g}); the calibration's k1, k2, k3 are not usable, recalibrate"
        )
    return np.array([1.0, lo[0], hi[0], lo[1], hi[1], r_max * r_max])


def _pack_cameras(cameras, origin: np.ndarray, pad_px: float) -> dict:
    """Contiguous per-camera arrays for the kernels (see :mod:`engine.voxels.carve_kernels`)."""
    R = np.ascontiguousarray([c.R for c in cameras], dtype=np.float64)
    t = np.ascontiguousarray([c.t for c in cameras], dtype=np.float64)
    return {
        "R": R,
        "base": np.ascontiguousarray(R @ origin + t),
        "intr": np.ascontiguousarray([[c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]] for c in cameras]),
        "dist": np.ascontiguousarray([c.dist for c in cameras], dtype=np.float64),
        "dinfo": np.ascontiguousarray([_distortion_info(c, pad_px) for c in cameras], dtype=np.float64),
        "sizes": np.ascontiguousarray([[c.height, c.width] for c in cameras], dtype=np.int64),
    }


def default_origin(cameras, root_edge_mm: float = DEFAULT_ROOT_EDGE_MM) -> np.ndarray:
    """Root min corner (3,) mm centring the root cube on the cameras' common view.

    The centre is the least-squares point nearest to every camera's optical axis (the ray through
    its principal point), the point the rig is aimed at. Needs two or more non-parallel axes.
    """
    A = np.zeros((3, 3))
    b = np.zeros(3)
    for cam in cameras:
        d = cam.R[2]  # optical axis in the world (third row of R)
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ cam.center
    ev = np.linalg.eigvalsh(A)
    if ev[0] < 1e-3 * len(cameras):
        raise CameraError(
            "cannot place the root cube from the cameras' common view: their optical axes do not "
            "meet (one camera, or all parallel); give the root cube's min corner (origin_mm / --origin)"
        )
    return np.linalg.solve(A, b) - 0.5 * root_edge_mm


def _edge_vectors(R: np.ndarray, level: int, root_edge_mm: float) -> np.ndarray:
    """(level + 1, c, 3, 3) float64: ``E[l, c, a]`` = world axis a's node edge (``root_edge /
    2^l``) in camera c's frame, i.e. column a of R_c times the edge."""
    scale = root_edge_mm / np.left_shift(1, np.arange(level + 1)).astype(np.float64)
    return np.ascontiguousarray(R.transpose(0, 2, 1)[None] * scale[:, None, None, None])


# ---------------------------------------------------------------------------------------------
# public API


def _frozen(cam: Camera) -> bool:
    """The camera cannot change: its arrays are read-only (as every make_camera one's)."""
    arrays = (cam.K, cam.R, cam.t, cam.dist) + (() if cam.fisheye_dist is None else (cam.fisheye_dist,))
    return not any(a.flags.writeable for a in arrays)


def _prepare_rig(cameras, origin, level: int, root_edge_mm: float, pad_px: float):
    """(origin (3,), the kernels' per-camera arrays (:func:`_pack_cameras`), the edge vectors
    (:func:`_edge_vectors`)) of a rig; ``origin`` None places the default."""
    if origin is None:
        origin = default_origin(cameras, root_edge_mm)
    origin.setflags(write=False)  # shared by the hulls of a cached rig (the arrays below stay
    # private, writeable: numba compiles read-only arrays as other types)
    cams = _pack_cameras(cameras, origin, pad_px)
    return origin, cams, _edge_vectors(cams["R"], level, root_edge_mm)


_rig_cache: OrderedDict = OrderedDict()
_rig_lock = threading.Lock()


def _prepared_rig(cameras, origin, level: int, root_edge_mm: float, pad_px: float):
    """:func:`_prepare_rig`, kept for the last ``RIG_CACHE_SIZE`` rigs of read-only cameras (a
    tracker carves every frame with one rig: the preparation was a tenth of ``cv2.integral``
    over the masks). Cameras are frozen dataclasses whose arrays make_camera sets read-only, so
    the same objects give the same arrays; a camera with writeable arrays is prepared anew."""
    if not all(_frozen(c) for c in cameras):
        return _prepare_rig(cameras, origin, level, root_edge_mm, pad_px)
    key = (tuple(cameras), level, root_edge_mm, pad_px, None if origin is None else origin.tobytes())
    with _rig_lock:
        hit = _rig_cache.get(key)
        if hit is not None:
            _rig_cache.move_to_end(key)
            return hit
    hit = _prepare_rig(cameras, origin, level, root_edge_mm, pad_px)
    with _rig_lock:
        _rig_cache[key] = hit
        while len(_rig_cache) > RIG_CACHE_SIZE:
            _rig_cache.popitem(last=False)
    return hit
