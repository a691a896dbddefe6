"""Generated subjects: hands that are not the rig, for tests and benchmarks that must not be circular.

A fit scored on silhouettes of the very surface it fits says little about a person. A
:class:`Subject` differs from the rig in three documented ways, each optional:

- **proportions** (:func:`random_subject`): the rig scaled to a hand length of 160-210 mm, then
  every finger segment's length x U(0.90, 1.10) (so the subject's measured length, wrist crease to
  middle fingertip, moves with its middle finger's: 157-212 mm over seeds 0-59); every digit's
  thickness x U(0.85, 1.15) (one factor per digit, times U(0.97, 1.03) per link); palm width (the
  x of the metacarpal bases) x U(0.92, 1.08);
- **a forearm**: a tapered elliptic tube back along the hand's -Y for 2.2 hand lengths (about
  420 mm: it leaves the picture of the default layouts), half-width/half-thickness 27/17 mm at the
  wrist to 38/32 mm at the far end, turned by a wrist flexion (about the hand's X) and deviation
  (about its Z) in degrees about a pivot 8 mm proximal of the crease (all x hand length / 189).
  Its round end starts ``arm_start_mm`` proximal of the crease: within the carpus's own round end
  (6 mm proximal), so the wrist's outline is continuous, as a real wrist's is (the arm of sessions
  3-6 started at the pivot, 2 mm short of the carpus: a gap no wrist has, 7 mm behind the rig's
  arm). :func:`random_subject` draws the arm too, as people's arms differ: the start
  U(-4, 6) mm (the rig's arm: 1 mm), each wrist radius x U(0.90, 1.10) and each far radius
  x U(0.90, 1.10) (so the taper varies), from a stream of its own (the hand of a seed is the same
  with or without the arm);
- **an organic surface** (``organic=True``): not the rig's capsules at all, but the zero level set
  of a smooth union (polynomial smooth-min, blend ``BLEND_MM``) of the links' capsules, knuckle
  spheres at every finger joint (flesh), a palm pad and a thenar bulge on the palmar side, and
  the forearm; webbing between the finger roots comes from the blend. The mesh is extracted by
  marching cubes (scikit-image) at ``ORGANIC_VOXEL_MM``, in blocks of ``ORGANIC_BLOCK`` voxels
  evaluated only where a primitive reaches (a forearm across the box leaves most of it empty),
  welded at their shared faces: the triangles of one dense grid, at a block's memory.

Poses are the rig's pose vectors (the subject has the rig's DOF layout): ``q`` places the hand,
``wrist_deg`` only moves the forearm. Units: mm and degrees; world frame as the rig's.
The ground truth for scoring is :func:`subject_keypoints` (the subject's own 21 keypoints) and
the pose vector itself.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field

import numpy as np
from numba import njit, prange

from ..errors import HandHullError
from ..model.kinematics import forward_nb
from ..model.rig import Rig, parse_rig, rig_path
from ..model.surface import build_surface, capsule, posed_keypoints, posed_vertices

#: Documented ranges of :func:`random_subject`.
HAND_LENGTH_RANGE_MM = (160.0, 210.0)
SEGMENT_SCALE_RANGE = (0.90, 1.10)
THICKNESS_SCALE_RANGE = (0.85, 1.15)
PALM_WIDTH_RANGE = (0.92, 1.08)
#: Forearm geometry for a 189 mm hand (scales with hand length).
FOREARM_PIVOT_MM = 8.0
FOREARM_LENGTH_MM = 420.0
FOREARM_WRIST_RADII_MM = (27.0, 17.0)
FOREARM_FAR_RADII_MM = (38.0, 32.0)
FOREARM_PIECES = 4
#: Where the forearm's round end starts, proximal of the crease (mm for a 189 mm hand), and the
#: ranges of :func:`random_subject`'s arm (module doc): start, wrist radii and far radii factors.
FOREARM_START_MM = 1.0
FOREARM_START_RANGE_MM = (-4.0, 6.0)
FOREARM_WRIST_SCALE_RANGE = (0.90, 1.10)
FOREARM_FAR_SCALE_RANGE = (0.90, 1.10)
#: Wrist flexion and deviation limits (anatomical: flexion/extension about -70..80, deviation
#: about -30..20; a subject's forearm is drawn within these).
WRIST_LIMITS_DEG = ((-70.0, 80.0), (-30.0, 20.0))
#: Organic surface: smooth-union blend (mm; webbing and fleshy joints come from it) and the voxel
#: edge of the marching cubes (1 mm keeps the fingers' outline within about 0.3 mm).
BLEND_MM = 5.0
ORGANIC_VOXEL_MM = 1.0
#: The organic field is evaluated in blocks of this many voxels per edge, only where a primitive
#: reaches (the triangles are those of one dense grid; memory stays that of a block).
ORGANIC_BLOCK = 128
#: Most grid points an organic surface may take (its blocks hold the memory to one block's, so
#: this bounds the time: a forearm along the box's diagonal touches the most blocks; the held-out
#: peer benchmark's pose 33 takes 60.2 million).
ORGANIC_MAX_POINTS = 250_000_000
DIGITS = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True)
class Subject:
    """A generated hand (see the module doc). ``rig`` is its true skeleton and capsule radii."""

    name: str
    rig: Rig
    forearm: bool = True
    organic: bool = False
    segment_scale: dict = field(default_factory=dict)
    thickness_scale: dict = field(default_factory=dict)
    palm_width: float = 1.0
    #: the forearm (module doc): start of its round end proximal of the crease (mm at 189 mm), and
    #: factors on its (half-width, half-thickness) at the wrist and at the far end
    arm_start_mm: float = FOREARM_START_MM
    arm_wrist_scale: tuple = (1.0, 1.0)
    arm_far_scale: tuple = (1.0, 1.0)

    @property
    def hand_length_mm(self) -> float:
        return measured_hand_length(self.rig)


def _rig_data(base: str) -> dict:
    return tomllib.loads(rig_path(base).read_text(encoding="utf-8"))


def make_subject(
    *,
    base: str = "hand31",
    side: str = "R",
    hand_length_mm: float = 189.0,
    segment_scale: dict | None = None,
    thickness_scale: dict | None = None,
    palm_width: float = 1.0,
    forearm: bool = True,
    organic: bool = False,
    name: str = "subject",
    arm_start_mm: float = FOREARM_START_MM,
    arm_wrist_scale=(1.0, 1.0),
    arm_far_scale=(1.0, 1.0),
) -> Subject:
    """A subject from explicit factors (link name -> factor; links not named keep 1.0; the arm's
    start in mm at 189 mm and its (width, thickness) factors at the wrist and the far end)."""
    data = _rig_data(base)
    names = [lk["name"] for lk in data["link"]]
    seg = dict(segment_scale or {})
    thick = dict(thickness_scale or {})
    for what, table in (("segment_scale", seg), ("thickness_scale", thick)):
        unknown = sorted(set(table) - set(names))
        if unknown:
            raise HandHullError(f"{what}: unknown link {unknown[0]!r}; links are {', '.join(names)}")
        for k, v in table.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.5 <= v <= 2.0):
                raise HandHullError(f"{what}[{k!r}] = {v!r}: use a factor from 0.5 to 2")
    if not (math.isfinite(palm_width) and 0.5 <= palm_width <= 2.0):
        raise HandHullError(f"palm_width = {palm_width!r}: use a factor from 0.5 to 2")
    if not (isinstance(arm_start_mm, (int, float)) and -20.0 <= arm_start_mm <= 20.0):
        raise HandHullError(f"arm_start_mm = {arm_start_mm!r}: use -20 to 20 mm")
    arm_scales = []
    for what, v in (("arm_wrist_scale", arm_wrist_scale), ("arm_far_scale", arm_far_scale)):
        v = tuple(float(x) for x in np.ravel(v))
        if len(v) != 2 or not all(math.isfinite(x) and 0.5 <= x <= 2.0 for x in v):
            raise HandHullError(f"{what} = {v!r}: use two factors from 0.5 to 2")
        arm_scales.append(v)
    for lk in data["link"]:
        n = lk["name"]
        if "parent" not in lk:  # the palm's own width
            lk["radius"] = [float(lk["radius"][0]) * palm_width, float(lk["radius"][1])]
        f = float(seg.get(n, 1.0))
        lk["length"] = float(lk["length"]) * f
        if "span" in lk:
            lk["span"] = [float(s) * f for s in lk["span"]]
        g = float(thick.get(n, 1.0))
        lk["radius"] = [float(r) * g for r in lk["radius"]]
        if "head" in lk and "parent" in lk:  # the digits' bases on the palm: palm width
            h = [float(x) for x in lk["head"]]
            lk["head"] = [h[0] * palm_width, h[1], h[2]]
    rig = parse_rig(data, side=side, hand_length_mm=hand_length_mm, source=f"<subject {name}>")
    return Subject(
        name, rig, forearm, organic, seg, thick, float(palm_width), float(arm_start_mm), *arm_scales
    )


def random_subject(seed: int, *, forearm: bool = True, organic: bool = False, side: str = "R") -> Subject:
    """A subject drawn within the documented ranges (module doc); the same seed, the same hand."""
    rng = np.random.default_rng([7919, int(seed)])
    data = _rig_data("hand31")
    names = [lk["name"] for lk in data["link"]]
    seg, thick = {}, {}
    for d in DIGITS:
        g = rng.uniform(*THICKNESS_SCALE_RANGE)
        for n in names:
            if n.split(".")[0] == d:
                seg[n] = float(rng.uniform(*SEGMENT_SCALE_RANGE))
                thick[n] = float(g * rng.uniform(0.97, 1.03))
    arm = np.random.default_rng([7919, int(seed), 1])  # the arm's own stream: the same hand
    return make_subject(
        arm_start_mm=float(arm.uniform(*FOREARM_START_RANGE_MM)),
        arm_wrist_scale=arm.uniform(*FOREARM_WRIST_SCALE_RANGE, 2),
        arm_far_scale=arm.uniform(*FOREARM_FAR_SCALE_RANGE, 2),
        side=side,
        hand_length_mm=float(rng.uniform(*HAND_LENGTH_RANGE_MM)),
        segment_scale=seg,
        thickness_scale=thick,
        palm_width=float(rng.uniform(*PALM_WIDTH_RANGE)),
        forearm=forearm,
        organic=organic,
        name=f"subject{seed}" + ("-organic" if organic else "") + ("-forearm" if forearm else ""),
    )


def measured_hand_length(rig: Rig) -> float:
    """Wrist crease to the middle fingertip at rest (mm): the length a user measures."""
    s = build_surface(rig)
    kp = posed_keypoints(s, forward_nb(rig, rig.zero_pose()))
    return float(np.linalg.norm(kp[s.keypoint_names.index("middle.tip")] - kp[0]))


def matching_hand_length(subject: Subject, base: str = "hand31") -> float:
    """``hand_length_mm`` that makes the default rig as long as the subject (what a user would give)."""
    from ..model.rig import load_rig

    ref = load_rig(base, side=subject.rig.side)
    return ref.hand_length_mm * subject.hand_length_mm / measured_hand_length(ref)


def subject_keypoints(subject: Subject, q, base=None) -> np.ndarray:
    """The subject's 21 keypoints (21, 3) mm at pose ``q``: the ground truth of a benchmark."""
    s = build_surface(subject.rig)
    return posed_keypoints(s, forward_nb(subject.rig, np.asarray(q, float), base))


def _wrist_frame(rig: Rig, frames: np.ndarray, wrist_deg) -> np.ndarray:
    """The forearm's frame (4, 4): the hand root frame turned back about the wrist pivot."""
    from ..model.kinematics import axis_rotation

    flex, dev = (float(a) for a in wrist_deg)
    (f0, f1), (d0, d1) = WRIST_LIMITS_DEG
    if not (f0 <= flex <= f1 and d0 <= dev <= d1):
        raise HandHullError(
            f"wrist angles ({flex:g}, {dev:g}) deg are outside flexion {f0:g}..{f1:g}, "
            f"deviation {d0:g}..{d1:g}"
        )
    scale = rig.hand_length_mm / 189.0
    mirror = -1.0 if rig.side == "L" else 1.0
    pivot = np.eye(4)
    pivot[:3, 3] = (0.0, -FOREARM_PIVOT_MM * scale, 0.0)
    turn = np.eye(4)
    # the hand flexes (palmward, about +X) and deviates (about Z) relative to the forearm
    turn[:3, :3] = (axis_rotation(0, math.radians(flex)) @ axis_rotation(2, mirror * math.radians(dev))).T
    return frames[0] @ pivot @ turn


def _forearm_pieces(subject: Subject):
    """(y0, y1, rx, rz) of the forearm's capsules in its own frame (running along -Y from the
    pivot; the first one's round end reaches ``arm_start_mm`` proximal of the crease)."""
    s = subject.rig.hand_length_mm / 189.0
    L = FOREARM_LENGTH_MM * s
    w0 = np.multiply(FOREARM_WRIST_RADII_MM, subject.arm_wrist_scale)
    w1 = np.multiply(FOREARM_FAR_RADII_MM, subject.arm_far_scale)
    tip = (FOREARM_PIVOT_MM - subject.arm_start_mm) * s  # the round end's tip, from the pivot
    out = []
    for k in range(FOREARM_PIECES):
        a = (k + 0.5) / FOREARM_PIECES
        rx, rz = (float(w0[i] + a * (w1[i] - w0[i])) * s for i in range(2))
        y1 = -k * L / FOREARM_PIECES + (tip - min(rx, rz) if k == 0 else 0.0)
        out.append((-(k + 1) * L / FOREARM_PIECES, y1, rx, rz))
    return out


def _forearm_mesh(subject: Subject, F: np.ndarray):
    verts, faces, off = [], [], 0
    res = subject.rig.surface
    for y0, y1, rx, rz in _forearm_pieces(subject):
        v, f = capsule(rx, rz, y0, y1, res["segments"], res["cap_rings"], res["ring_spacing_mm"] * 2)
        verts.append(v @ F[:3, :3].T + F[:3, 3])
        faces.append(f + off)
        off += len(v)
    return np.concatenate(verts), np.concatenate(faces)


def subject_mesh(subject: Subject, q, wrist_deg=(0.0, 0.0), base=None):
    """The posed subject as a closed triangle mesh: (v, 3) float64 world mm, (f, 3) int32 faces."""
    rig = subject.rig
    q = np.asarray(q, dtype=np.float64)
    rig.check_limits(q)
    frames = forward_nb(rig, q, base)
    F = _wrist_frame(rig, frames, wrist_deg) if subject.forearm else None
    if subject.organic:
        return _organic_mesh(subject, frames, F)
    s = build_surface(rig)
    verts, faces = [posed_vertices(s, frames)], [s.faces.astype(np.int64)]
    if F is not None:
        fv, ff = _forearm_mesh(subject, F)
        faces.append(ff + len(verts[0]))
        verts.append(fv)
    return np.concatenate(verts), np.concatenate(faces).astype(np.int32)


def subject_masks(subject: Subject, q, cameras, wrist_deg=(0.0, 0.0), base=None, noise_px=0, rng=None):
    """Masks (one (h, w) uint8 per camera, 255 = subject) of the posed subject.

    ``noise_px`` > 0 moves the outline by up to that many pixels: per camera a random dilation or
    erosion of ``noise_px`` px and a random flip of the outline's pixels, seeded by ``rng``.
    """
    from ..synth.raster import rasterize

    verts, faces = subject_mesh(subject, q, wrist_deg, base)
    masks = rasterize(verts, faces, cameras)
    if noise_px:
        masks = boundary_noise(masks, int(noise_px), rng if rng is not None else np.random.default_rng(0))
    return masks


def boundary_noise(masks, px: int, rng) -> list:
    """Outline noise of about ``px`` pixels: random dilate/erode by ``px``, then flip a third of the
    pixels within ``px`` of the new outline (isolated specks away from it are not added)."""
    import cv2

    out = []
    kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    for m in masks:
        m8 = (np.asarray(m) > 0).astype(np.uint8)
        m8 = cv2.dilate(m8, kernel) if rng.random() < 0.5 else cv2.erode(m8, kernel)
        band = cv2.dilate(m8, kernel) - cv2.erode(m8, kernel)
        flip = (band > 0) & (rng.random(m8.shape) < 1.0 / 3.0)
        m8[flip] = 1 - m8[flip]
        out.append(m8 * 255)
    return out


# -- the organic surface ----------------------------------------------------------------------


def _primitives(subject: Subject, frames: np.ndarray, F):
    """Capsules (frame (4, 4), y0, y1, rx, rz) whose smooth union is the organic hand."""
    rig = subject.rig
    prims = []
    s = rig.hand_length_mm / 189.0
    for i in range(rig.n_links):
        rx, rz = rig.radius[i]
        y0, y1 = rig.span[i]
        prims.append((frames[i], y0, y1, rx, rz))
        digit = rig.link_names[i].split(".")[0]
        if rig.parents[i] >= 0 and digit in DIGITS and not rig.link_names[i].endswith("meta"):
            r = 1.08 * min(rx, rz)  # a fleshy joint at the link's head
            prims.append((frames[i], 0.0, 0.0, r, r))
    hand = rig.link_index("hand")
    mid = [i for i, n in enumerate(rig.link_names) if n.endswith(".meta") and not n.startswith("thumb")]
    if mid:
        # palm pad: a flat ellipsoid under the metacarpals, on the palmar side (-Z of the hand)
        centre = np.mean([frames[i][:3, 3] + frames[i][:3, 1] * rig.lengths[i] * 0.55 for i in mid], axis=0)
        pad = frames[hand].copy()
        pad[:3, 3] = centre - frames[hand][:3, 2] * 9.0 * s
        prims.append((pad, -22.0 * s, 22.0 * s, 34.0 * s, 9.0 * s))
    if "thumb.meta" in rig.link_names:
        t = rig.link_index("thumb.meta")
        bulge = frames[t].copy()
        bulge[:3, 3] = (
            frames[t][:3, 3] + frames[t][:3, 1] * rig.lengths[t] * 0.45 + frames[t][:3, 2] * 4.0 * s
        )
        prims.append((bulge, -12.0 * s, 12.0 * s, 15.0 * s, 13.0 * s))
    if F is not None:
        for y0, y1, rx, rz in _forearm_pieces(subject):
            prims.append((F, y0, y1, rx, rz))
    return prims


@njit(cache=True)
def _capsule_sdf(x, y, z, M, y0, y1, rx, rz):
    dx, dy, dz = x - M[0, 3], y - M[1, 3], z - M[2, 3]
    lx = M[0, 0] * dx + M[1, 0] * dy + M[2, 0] * dz
    ly = M[0, 1] * dx + M[1, 1] * dy + M[2, 1] * dz
    lz = M[0, 2] * dx + M[1, 2] * dy + M[2, 2] * dz
    yc = min(max(ly, y0), y1)
    r = min(rx, rz)
    e = math.sqrt((lx / rx) ** 2 + ((ly - yc) / r) ** 2 + (lz / rz) ** 2)
    return (e - 1.0) * r


@njit(parallel=True, cache=True)
def _blend_block(origin, h, box0, box1, touch, off, Ms, y0, y1, rx, rz, k, out):
    """Smooth-union the capsules ``touch`` (in that order) into ``out``, each over its index box
    [box0[p], box1[p]) of the grid (its reach plus the blend); ``out`` holds the grid's points from
    index ``off`` on (one block). Each point sees the capsules in the given order: deterministic."""
    n = out.shape
    for i in prange(off[0], off[0] + n[0]):
        x = origin[0] + i * h
        for t in range(touch.shape[0]):
            p = touch[t]
            if i < box0[p, 0] or i >= box1[p, 0]:
                continue
            M = Ms[p]
            for j in range(max(box0[p, 1], off[1]), min(box1[p, 1], off[1] + n[1])):
                y = origin[1] + j * h
                for m in range(max(box0[p, 2], off[2]), min(box1[p, 2], off[2] + n[2])):
                    z = origin[2] + m * h
                    d = out[i - off[0], j - off[1], m - off[2]]
                    b = _capsule_sdf(x, y, z, M, y0[p], y1[p], rx[p], rz[p])
                    g = max(k - abs(d - b), 0.0) / k
                    out[i - off[0], j - off[1], m - off[2]] = min(d, b) - g * g * k * 0.25


def _weld(verts, faces, seam):
    """Merge the vertices that two blocks made on one grid edge of their shared face (``seam``
    marks the candidates; equal positions are equal bit for bit) and drop the unused ones."""
    remap = np.arange(len(verts))
    cand = np.flatnonzero(seam)
    if len(cand):
        _, first, inverse = np.unique(verts[cand], axis=0, return_index=True, return_inverse=True)
        remap[cand] = cand[first][inverse.ravel()]
    faces = remap[faces]
    used = np.unique(faces)
    new = np.full(len(verts), -1, np.int64)
    new[used] = np.arange(len(used))
    return verts[used], new[faces]


def _organic_mesh(subject: Subject, frames: np.ndarray, F):
    from skimage.measure import marching_cubes

    prims = _primitives(subject, frames, F)
    Ms = np.ascontiguousarray([p[0] for p in prims], dtype=np.float64)
    y0, y1, rx, rz = (np.array([p[k] for p in prims], np.float64) for k in range(1, 5))
    # bounding box of every primitive's end points plus its largest radius and a margin
    ends = np.concatenate(
        [Ms[:, :3, 3] + Ms[:, :3, 1] * y0[:, None], Ms[:, :3, 3] + Ms[:, :3, 1] * y1[:, None]]
    )
    pad = np.concatenate([np.maximum(rx, rz)] * 2)[:, None] + 3.0 * ORGANIC_VOXEL_MM + BLEND_MM
    lo, hi = (ends - pad).min(0), (ends + pad).max(0)
    h = ORGANIC_VOXEL_MM
    shape = np.ceil((hi - lo) / h).astype(np.int64) + 1
    # far from every capsule the field stays "outside"; each capsule is blended in over its own
    # box (its reach plus the blend and two voxels), in a fixed order (deterministic)
    box0 = np.zeros((len(prims), 3), np.int64)
    box1 = np.zeros((len(prims), 3), np.int64)
    for p in range(len(prims)):
        reach = np.array([max(rx[p], rz[p])] * 3) + BLEND_MM + 2 * h
        a = Ms[p, :3, 3] + Ms[p, :3, 1] * y0[p]
        b = Ms[p, :3, 3] + Ms[p, :3, 1] * y1[p]
        box0[p] = np.clip(np.floor((np.minimum(a, b) - reach - lo) / h), 0, shape)
        box1[p] = np.clip(np.ceil((np.maximum(a, b) + reach - lo) / h) + 1, 0, shape)
    # the grid in blocks that share their boundary points, only where some capsule's box reaches
    # (a forearm across the box leaves most of it empty): each cube of the grid is in one block,
    # so the triangles are those of the whole grid, at a block's memory
    B = ORGANIC_BLOCK
    blocks = []
    for start in np.ndindex(*[max(1, -(-(int(n) - 1) // B)) for n in shape]):
        b0 = np.array(start, np.int64) * B
        b1 = np.minimum(b0 + B, shape - 1)  # last point, inclusive
        touch = np.flatnonzero(np.all(box0 <= b1, axis=1) & np.all(box1 > b0, axis=1))
        if len(touch):
            blocks.append((b0, b1, touch))
    points = sum(int(np.prod(b1 - b0 + 1)) for b0, b1, _ in blocks)
    if points > ORGANIC_MAX_POINTS:
        raise HandHullError(
            f"organic subject grid ({points} points, at most {ORGANIC_MAX_POINTS}) is too large; "
            "use a coarser voxel"
        )
    verts, faces, seam, n = [], [], [], 0
    for b0, b1, touch in blocks:
        out = np.full(tuple(b1 - b0 + 1), 1e3, np.float64)
        _blend_block(lo, h, box0, box1, touch, b0, Ms, y0, y1, rx, rz, BLEND_MM, out)
        if out.min() >= 0.0 or out.max() <= 0.0:
            continue  # no surface crosses this block
        v, f, _, _ = marching_cubes(out, level=0.0)  # in grid index units
        seam.append(((v == 0) | (v == np.array(out.shape) - 1)).any(axis=1))
        verts.append(v.astype(np.float64) + b0)  # the grid's index: exact, so seams match bit for bit
        faces.append(f.astype(np.int64) + n)
        n += len(v)
    verts, faces = _weld(np.concatenate(verts), np.concatenate(faces), np.concatenate(seam))
    verts = lo + verts * h
    faces = faces.astype(np.int32)
    # outward winding: the signed volume of a closed outward mesh is positive
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    if np.einsum("ij,ij->i", a, np.cross(b, c)).sum() < 0:
        faces = faces[:, ::-1].copy()
    return verts, faces
