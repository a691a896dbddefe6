"""Octree voxel carving (shape from silhouette, Szeliski 1993): masks + cameras -> :class:`Hull`.

Owns the node test and the level-by-level octree (its command: engine.cli.carve). World units are mm in
the cameras' world frame (OpenCV convention, see :mod:`engine.cameras`); images are in pixels
with integer pixel centres, masks indexed ``[row, col]``.

The octree. The root cube has edge ``root_edge_mm`` (512 mm: level 6 = 8 mm voxels, 7 = 4 mm,
8 = 2 mm, 9 = 1 mm, 10 = 0.5 mm) and min corner ``origin_mm``; a node at level l is the cube
``origin + ijk * e_l + [0, e_l]^3`` with ``e_l = root_edge / 2^l`` and its 8 children are
``2 ijk + (a, b, c)``, a, b, c in {0, 1} (child ``a + 2 b + 4 c``). Level by level every node is
tested against every view and gets a state: EMPTY (empty in some view: dropped), FULL (inside in
every view: kept, not split) or PARTIAL (split until the finest level, where the ``partial``
policy keeps or drops it).

The node test (O(1) per view). Project the 8 corners, take their bounding box and count
foreground pixel centres with a summed-area table (:mod:`engine.voxels.sat`) in the *lattice
rectangle*, the box padded by ``pad_px`` (default 1 = ``FULL_PAD_PX``: the pixel centres
enclosing the box). Inside the image and all foreground -> inside in that view (the projection
lies in the lattice polygon of foreground centres: inside the true silhouette when that is
convex); no foreground -> empty in that view; otherwise partial. Why 1 px for the empty test
too: a mask pixel is foreground when its *centre* lies in the silhouette (the simulator's rule,
a segmenter's at half coverage), so a point on the outline can sit in a pixel whose centre is
background. With 0.5 px (every pixel whose cell touches the box, the rule before issue 15) such
a node was emptied: 1 of the 4,820 surface vertices of the demo pose lay 0.04 mm outside the
level-8 hull, 2 to 8 per pose at level 9. With 1 px the rectangle holds the 4 pixel centres
around every point of the box, and a half-plane through a point of a unit square holds one of
its corners, so wherever the outline is straight at the scale of a pixel no node touching the
silhouette is emptied (on 7 poses, plain and distorted cameras, levels 6-9: every vertex
inside; the hull grows by 2-6 % in volume). ``pad_px`` from 0.5 to 64 sets the empty test's
padding (0.5: the old, tighter rectangle, then tested separately from the lattice one);
the full test always uses ``max(pad_px, 1)``. Pixel centres outside the image count as
background, so a node whose
rectangle leaves the image is at most partial and one wholly outside is empty (unseen regions
do not stay partial). A node inside a view stays inside it for all its descendants (their cubes
project into the parent's rectangle), so children only re-test the views in which the parent
was partial; for cameras without distortion this is exactly what re-testing would give, with
distortion it is the tighter, still correct answer. The 8 children of a partial parent are
tested together: per view the points of their 3 x 3 x 3 corner lattice that a child still alive
needs are projected once (:mod:`engine.voxels.carve_kernels`), view by view over blocks of
parents.

Behind the camera. A corner at camera depth ``z <= NEAR_MM`` (1 mm, the near-plane rule of
:mod:`engine.cameras.projection`) is not projectable. A node with all 8 corners so is empty for
that camera (no part of the cube lies beyond the near plane, where the camera sees); a node with
some corners behind is treated as partial for that camera (it may be visible; we do not clip),
so only the other views can carve it. Place the root so that no camera sits inside the working volume.

Lens distortion: masks are used as they are (not undistorted); corners are projected with the
camera's distortion and the test stays conservative by bounding the bend of the cube's edges.
A pinhole maps the cube to a convex polygon P in normalised coordinates whose edges join
projected corners; the distortion D bends each edge by at most ``L^2 / 8 * max |d^2 D|`` where L
bounds the edge length (the diagonal of P's bounding box) and ``|d^2 D|`` is bounded from
k1, k2, k3, p1, p2 and rho, the largest corner radius (P lies in the disc of radius rho), so the
rectangle is padded by ``pad_px + max(fx, fy) * sqrt(2)/4 * L^2 * (6 rho G1 + 4 rho^3 G2 +
6 max(|p1|, |p2|))`` with ``G1 = |k1| + 2|k2| rho^2 + 3|k3| rho^4`` and ``G2 = 2|k2| + 6|k3| rho^2``
(about 0.25 px at the image border for an 8 mm node at 500 mm, f = 929 px, |k1| = 0.5; four
times less per finer level). The bound needs D to be one-to-one
on that disc: per camera we find ``r_max``, the radius where the radial distortion stops
increasing (tangential terms assumed small), and a node with a corner beyond ``r_max`` is
partial for that camera unless its pinhole bounding box misses the undistorted image region
(bounding box of 256 undistorted points of the padded image border, grown by 2 %), then empty.

Partial leaves at the finest level: ``partial="keep"`` (default) keeps them, a conservative hull
dilated by up to one voxel (at 8 mm that is a finger's radius: fingers come out fat but never
cut); ``"drop"`` drops them, an eroded hull that loses thin fingers entirely at coarse levels (a
finger narrower than about two voxels has no full voxel in it). Measured on the simulated hand
with 8 cameras (``engine.bench.carve.run_policy_table``): keep holds every posed surface vertex
at levels 6-9, at 693 / 492 / 394 / 343 cm^3 for levels 6 / 7 / 8 / 9 (676 / 474 / 374 / 324
with the old 0.5 px empty test, which lost a few); drop holds 10 / 28 / 43 / 53 % of them at
56 / 128 / 184 / 218 cm^3 (the full test is unchanged).

Speed (issue 15; ``python -m engine bench carve`` prints the profile of ``stats["phase_ms"]``).
The tables are those of each mask's foreground box (:func:`engine.voxels.sat.cropped_tables`):
0.6 times ``cv2.integral`` over the whole masks (8 views at 640 x 480, one thread's CPU time),
1.3 times before. Every level and the voxel assembly then run in one kernel call
(:func:`engine.voxels.carve_kernels.carve_octree`: before, the interpreter between the levels
took about a tenth of a level-8 carve). Almost all of the node tests are in the two finest
levels (level 8: 70 % of the 187,000 node-view tests at level 8 itself, 22 % at level 7). Per
parent and view the kernel projects the 27 points of its children's corner lattice (for a
camera without distortion in one straight pass, the 8 children's boxes as separable minima and
maxima) and tests each child still alive with one rectangle count when ``pad_px`` is 1; at the
finest level of a level-8 carve the projection was about 40 % of the level and the counts and
state updates the rest (34 ns a node-view test, one thread, on the shared machine).

Affine boxes (issue 15, session 7). For a camera without distortion, a parent's 8 children get
the boxes of the first-order expansion of the projection about the parent's centre, grown by a
bound on the second-order rest (:func:`engine.voxels.carve_kernels._affine_frame` has the
derivation: the pixel error is at most ``sum_a |du_a| T / (1 - T)``, T the parent's depth
spread over its depth), used when that bound is at most ``affine_max_px`` (opt-in, 1/4 px =
``AFFINE_MAX_PX``; about 0.03 px for 2 mm children at 500 mm), so one division per parent and
view instead of 27 (the default stays exact: ``DEFAULT_AFFINE_MAX_PX`` says why).
The grown box holds the exact box of the corners, so every EMPTY or FULL answer is one the
exact projection gives too: the hull is a superset of the exact one (every exact voxel kept;
``partial="drop"`` a subset), larger by 0.8 % of the voxels at level 7, 0.3 % at 8 and 0.1 %
at 9 on the benchmark hand (``affine_max_px=0`` gives the exact hull, bit for bit the naive twin's);
``certify=True`` (the default when ``affine_max_px`` > 0) re-decides exactly each child whose fast
box might answer otherwise, so that the hull is the exact one. The finest level, when no camera
has distortion and the default pads, runs parent by parent, exact boxes included
(:func:`engine.voxels.carve_kernels._classify_leaves`): the children's states stay in two bit
masks over the parent's views, and the count's outcome updates them without a data-dependent
branch. Measured in one process alternating the exact kernels, the affine ones and ``cv2.integral``
(one thread's CPU time, load average 20-30 from the other sessions): the finest level of a
level-8 carve went from 5.5x to 3.0x ``cv2.integral`` and of a level-9 one from 17x to 9x; the
whole carve from 11.3x to 8.4x at level 8 (0.75 the old time), 36x to 22x at level 9 (0.62),
4.6x to 3.6x at level 7 (0.78), and 2.4x to 2.6x at level 6 (exact there: its bound exceeds the
default, and the finest level pays for trying). What remains at level
8: the levels above the finest (about 40 %, view by view as before), the finest level's
rectangle counts, and the tables (0.6x). Tried and not kept: a parent-by-parent kernel for every
level (each child's views in memory: slower than view by view, at 1/8 px also at level 7). Not
tried: float32 (the affine boxes already removed the divisions it would have sped up). Levels with
fewer than ``PARALLEL_MIN_PARENTS`` partial parents run on one thread, so coarse levels never
pay a parallel launch; the larger ones schedule one block of ``CHUNK_PARENTS`` parents per
chunk, so a thread that loses its core holds the others up by one block.

Session 12 (same measure, load average 4-8): the exact boxes parent by parent at the finest level
took a level-8 carve from 9.5x to 8.7x ``cv2.integral`` and a level-9 one from 39x to 36x; the
certified second-order boxes are no faster than the exact ones (9.3x at level 8). The camera
preparation (the default origin, the packed per-camera arrays, the edge vectors: a fifth of
``cv2.integral`` at every level) is kept for the last ``RIG_CACHE_SIZE`` rigs of read-only cameras
(:func:`engine.voxels.carve_rig._prepared_rig`), and masks of 0 and 255 are summed as they are
(:mod:`engine.voxels.sat`): a level-1 carve went from 1.0-1.5x to 0.5-0.7x ``cv2.integral``,
mostly the tables (0.33x, from 0.41x). The whole carve, 8 views, medians of 3 such runs: level 6
2.5x -> 1.9x, 7 4.9x -> 4.0x, 8 13.3x -> 12.1x, 9 41x -> 39.5x (the load made the ratios at
level 8 higher than a quieter run's 9.5x).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np

from ..cameras.camera import Camera
from ..cameras.projection import NEAR_MM
from ..capture.masks import validate_masks
from ..errors import CameraError, MaskError
from .carve_kernels import AFFINE_MAX_PX, carve_octree  # noqa: F401 (AFFINE_MAX_PX: the opt-in value)
from .carve_rig import (  # noqa: F401 (default_origin, _distortion_info: the carve's API, the tests' twin)
    DEFAULT_ROOT_EDGE_MM,
    _distortion_info,
    _prepared_rig,
    default_origin,
)
from .hull import Hull, HullError
from .sat import cropped_tables

#: Finest levels accepted by :func:`carve`: 1 (256 mm) to 10 (0.5 mm for a 512 mm root).
MIN_LEVEL, MAX_LEVEL = 1, 10
#: Root cube edges accepted, mm: 10^-3 mm (a 1 um cube, for tests at the near plane) to 10^5 mm
#: (a 100 m room), and its min corner within 10^6 mm of the world origin (the cameras' bound).
ROOT_EDGE_RANGE_MM, MAX_ORIGIN_MM = (1.0e-3, 1.0e5), 1.0e6
#: Finest level by default: 2 mm voxels, the paper's working resolution.
DEFAULT_LEVEL = 8
#: Partial-leaf policies (see the module doc).
PARTIAL_POLICIES = ("keep", "drop")
#: Padding of the empty test, px: 1 keeps every pixel centre within a pixel of the corners' box,
#: the 4 centres around each of its points, so a node on the silhouette's outline is never
#: emptied by pixel sampling (0.5, every cell touching the box, lost outline vertices: module doc).
DEFAULT_PAD_PX = 1.0
#: Padding of the full test, px: 1 takes the pixel centres enclosing the corners' box, so a full
#: node projects inside the lattice polygon of foreground centres (inside the true silhouette of
#: a convex shape), not merely into foreground pixel cells.
FULL_PAD_PX = 1.0
#: Parents per parallel work item of a level (scratch is per item, so results do not depend on
#: the thread count); 256 parents = 2048 children, tested view by view.
CHUNK_PARENTS = 256
#: Levels with fewer partial parents than this run on one thread: a parallel launch costs more
#: than the work (tens of microseconds, far more when the cores are shared).
PARALLEL_MIN_PARENTS = 1024
#: ``parallel_min`` that runs every level on the calling thread (a carve beside other work, e.g.
#: the tracker's read-ahead thread: no parallel launch competes with the caller's own kernels).
SERIAL_PARENTS = 1 << 62
#: Views are tracked as bits of an int64: at most 64 cameras (as make_layout).
MAX_CAMERAS = 64
#: ``affine_max_px`` by default: 0, every corner projected (the exact hull). The affine boxes
#: (``affine_max_px=AFFINE_MAX_PX``, 1/4 px) carve in 0.75x / 0.62x the time at levels 8 / 9,
#: but their 0.3 % larger hull turned one fit from rest of ``bench accuracy --subjects rig
#: --poses 8 --seed 3`` (pose 7) from 7.4 to 21 deg worst finger error (mean over the 8 poses
#: 1.31 -> 1.46 deg, median 0.99 -> 0.91; tracking rows within 0.01), so they are opt-in.
DEFAULT_AFFINE_MAX_PX = 0.0


def _check_args(cameras, level, partial, root_edge_mm, origin_mm, pad_px):
    if not isinstance(cameras, (list, tuple)) or not cameras:
        raise CameraError("no cameras given: pass the list from engine.load_cameras(path)")
    if not all(isinstance(c, Camera) for c in cameras):
        raise CameraError("cameras must be engine.cameras.Camera objects (from load_cameras/make_layout)")
    if len(cameras) > MAX_CAMERAS:
        raise CameraError(f"{len(cameras)} cameras: carving handles at most {MAX_CAMERAS}")
    if (
        isinstance(level, bool)
        or not isinstance(level, (int, np.integer))
        or not (MIN_LEVEL <= level <= MAX_LEVEL)
    ):
        raise HullError(
            f"level must be an integer from {MIN_LEVEL} to {MAX_LEVEL} "
            f"(voxel = root edge / 2^level), got {level!r}"
        )
    if partial not in PARTIAL_POLICIES:
        raise HullError(
            f"partial policy {partial!r} is unknown: use 'keep' (conservative, default) or 'drop'"
        )
    if (
        isinstance(root_edge_mm, bool)
        or not isinstance(root_edge_mm, (int, float, np.floating))
        or not (
            math.isfinite(root_edge_mm) and ROOT_EDGE_RANGE_MM[0] <= root_edge_mm <= ROOT_EDGE_RANGE_MM[1]
        )
    ):
        raise HullError(
            f"root edge must be {ROOT_EDGE_RANGE_MM[0]:g}..{ROOT_EDGE_RANGE_MM[1]:g} mm, got {root_edge_mm!r}"
        )
    if isinstance(pad_px, bool) or not isinstance(pad_px, (int, float)) or not 0.5 <= pad_px <= 64:
        raise HullError(f"pad_px must be a number from 0.5 to 64 px, got {pad_px!r}")
    if origin_mm is None:
        return None  # the default, placed by _prepared_rig
    try:
        origin = np.array(origin_mm, dtype=np.float64)
    except (TypeError, ValueError):
        raise HullError(f"origin_mm must be 3 numbers (x, y, z mm), got {origin_mm!r}") from None
    if origin.shape != (3,) or not np.isfinite(origin).all():
        raise HullError(f"origin_mm must be 3 finite numbers (x, y, z mm), got {origin_mm!r}")
    if np.abs(origin).max() > MAX_ORIGIN_MM:
        raise HullError(f"origin_mm {origin.tolist()} is beyond {MAX_ORIGIN_MM:g} mm of the world origin")
    return origin


def carve(
    masks,
    cameras,
    level: int = DEFAULT_LEVEL,
    partial: str = "keep",
    root_edge_mm: float = DEFAULT_ROOT_EDGE_MM,
    origin_mm=None,
    *,
    pad_px: float = DEFAULT_PAD_PX,
    chunk: int = CHUNK_PARENTS,
    parallel_min: int = PARALLEL_MIN_PARENTS,
    affine_max_px: float = DEFAULT_AFFINE_MAX_PX,
    certify: bool = True,
) -> Hull:
    """Carve the visual hull of silhouettes with an octree.

    Parameters
    ----------
    masks : list of (height, width) arrays, bool or integer, non-zero = hand
        One per camera, in camera order (``engine.load_masks(folder, cameras)``).
    cameras : list of Camera
        Calibrations (``engine.load_cameras(path)``), at most 64.
    level : int
        Finest level, 1..10; voxel edge = ``root_edge_mm / 2**level`` (8 -> 2 mm).
    partial : {"keep", "drop"}
        What happens to partial nodes at the finest level (see the module doc).
    root_edge_mm : float
        Root cube edge, mm.
    origin_mm : (3,) float, mm, optional
        Root cube min corner; default :func:`default_origin` (centred on the cameras' common view).
    pad_px : float
        Rectangle padding of the node test, px (see the module doc), at least 0.5.
    chunk : int
        Partial parents per parallel work item (speed only; results do not depend on it).
    parallel_min : int
        Levels with fewer partial parents run on one thread (speed only, as ``chunk``).
    affine_max_px : float
        Largest bound (px, 0 to 1) on the error of a node's affine projection for which its
        box is the affine one grown by the bound (see the module doc; ``AFFINE_MAX_PX`` = 1/4 is
        the measured choice); 0 (default) projects every corner exactly. The affine hull holds
        the exact one and exceeds it by a fraction of a percent.
    certify : bool
        With ``affine_max_px`` > 0: re-decide exactly every child whose fast box (second-order at
        the finest level, affine above) might answer otherwise than its projected corners, so the
        hull is the exact one bit for bit (True, default); False keeps the affine superset.
        Without effect at ``affine_max_px=0``.

    Returns
    -------
    Hull
        ``is_empty`` when no node survives (the hand was not seen by every camera).

    Raises
    ------
    MaskError, CameraError, HullError
        Wrong mask count, size or dtype, unusable cameras, bad level/policy/root/origin.
    """
    origin = _check_args(cameras, level, partial, root_edge_mm, origin_mm, pad_px)  # None: the default
    for name, v in (("chunk", chunk), ("parallel_min", parallel_min)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise HullError(f"{name} must be a positive integer, got {v!r}")
    if (
        isinstance(affine_max_px, bool)
        or not isinstance(affine_max_px, (int, float))
        or not 0.0 <= affine_max_px <= 1.0
    ):
        raise HullError(f"affine_max_px must be a number from 0 to 1 px, got {affine_max_px!r}")
    if not isinstance(certify, (bool, np.bool_)):
        raise HullError(f"certify must be True or False, got {certify!r}")
    level = int(level)
    root_edge_mm = float(root_edge_mm)
    if not isinstance(masks, (list, tuple)):
        raise MaskError("masks must be a list of (height, width) arrays, one per camera")
    t_start = time.perf_counter()
    origin, cams, E = _prepared_rig(cameras, origin, level, root_edge_mm, float(pad_px))
    masks = validate_masks(masks, cameras)
    t_sat = time.perf_counter()
    sats, boxes = cropped_tables(masks)
    sizes = np.ascontiguousarray(np.concatenate([cams["sizes"], boxes], axis=1))
    t_levels = time.perf_counter()
    # one work item (``chunk`` parents) per scheduling chunk: a thread that loses its core holds
    # the others up by one block, not by the engine's default 16 of them (engine.runtime)
    outer_chunk = numba.get_parallel_chunksize()
    numba.set_parallel_chunksize(1)
    try:
        node_ijk, node_state, node_child, level_start, voxels, counts = carve_octree(
            cams["base"],
            E,
            cams["intr"],
            cams["dist"],
            cams["dinfo"],
            sizes,
            sats,
            float(pad_px),
            max(float(pad_px), FULL_PAD_PX),
            NEAR_MM,
            float(affine_max_px),
            bool(certify),
            level,
            int(chunk),
            int(parallel_min),
            partial == "keep",
        )
    finally:
        numba.set_parallel_chunksize(outer_chunk)
    t_out = time.perf_counter()
    node_level = np.repeat(np.arange(level + 1, dtype=np.int8), np.diff(level_start))
    stats = {
        k: counts[:, j].tolist() for j, k in enumerate(("tests", "camera_tests", "full", "partial", "empty"))
    }
    t_end = time.perf_counter()
    stats.update(
        n_cameras=len(cameras),
        pad_px=float(pad_px),
        seconds=t_end - t_start,
        phase_ms={
            "check": 1e3 * (t_sat - t_start),
            "sat": 1e3 * (t_levels - t_sat),
            "octree": 1e3 * (t_out - t_levels),
            "output": 1e3 * (t_end - t_out),
        },
    )
    return Hull(
        voxel_size_mm=root_edge_mm / (1 << level),
        origin_mm=origin,
        level=level,
        root_edge_mm=root_edge_mm,
        partial=partial,
        ijk=voxels,
        node_level=node_level,
        node_ijk=node_ijk,
        node_state=node_state,
        node_child=node_child,
        level_start=level_start,
        stats=stats,
    )


def carve_files(
    cameras_path,
    masks_folder,
    level: int = DEFAULT_LEVEL,
    partial: str = "keep",
    root_edge_mm: float = DEFAULT_ROOT_EDGE_MM,
    origin_mm=None,
    frame: int | None = None,
) -> Hull:
    """:func:`carve` of ``cameras.json`` and a masks folder (``<folder>/<camera name>.png``)."""
    from ..cameras.camera import load_cameras
    from ..capture.masks import load_masks

    cameras = load_cameras(cameras_path)
    masks = load_masks(masks_folder, cameras, frame=frame)
    return carve(masks, cameras, level=level, partial=partial, root_edge_mm=root_edge_mm, origin_mm=origin_mm)


def warmup() -> None:
    """Compile (or load from the cache) every carving and hull kernel on tiny inputs."""
    from ..cameras.camera import make_camera

    K = [[40.0, 0, 15.5], [0, 40.0, 11.5], [0, 0, 1]]
    cams = [
        make_camera("a", 32, 24, K, np.eye(3), [0, 0, 300.0]),
        make_camera("b", 32, 24, K, [[0, 0, -1.0], [0, 1, 0], [1, 0, 0]], [0, 0, 300.0], [0.01, 0, 0, 0, 0]),
    ]
    m = np.zeros((24, 32), np.uint8)
    m[8:16, 10:22] = 255
    for parallel_min in (1, PARALLEL_MIN_PARENTS):  # the parallel and the one-thread level kernel
        hull = carve(
            [m, m],
            cams,
            level=3,
            root_edge_mm=64.0,
            origin_mm=(-32.0, -32.0, -32.0),
            parallel_min=parallel_min,
        )
    hull.contains(np.zeros((1, 3)))
    if not hull.is_empty:
        hull.distance(np.zeros((1, 3)))
