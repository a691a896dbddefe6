"""The LM fit's own lost rule (engine/solvers/lm): does its final pose explain the silhouettes?

Owns :func:`lost_measures` and :func:`verdict`, read by :class:`engine.solvers.lm.fit.LMFit` at
the end of a fit (its result's ``lost``) and by the widened search (:mod:`.widen`), which runs only
on a fit from rest that looks lost. Units: mm at the hand's depth (a camera's pixel scaled as the
objective's rows are), full resolution; world = the cameras' frame.

The measures are the objective's own rows at full resolution (the model's every vertex, the push
rows on every LOST_VERTEX_STRIDE-th as at the final stage: one evaluation, about 2 ms for 8
cameras of 640x480), counted only where they are far beyond what a correct fit leaves (the
thresholds of :mod:`.config`):

- ``far_outside``: per digit, the share of its phalanges' vertices more than LOST_PUSH_MM outside
  the silhouette of some camera that sees them (a finger where the images show none), the
  largest over the digits (a wrong finger is a few per cent of the whole surface);
- ``unexplained``: the share of observed contour points, on the hand's side of the model's wrist,
  farther than LOST_PULL_MM from the model's outline (a finger in the images the model does not
  cover). A forearm in the picture is not the hand's to explain: contour points more than
  LOST_WRIST_MM proximal of the model's wrist along the hand's projected long axis are left out,
  and so is every contour point of a camera that looks along the hand's axis (less than
  LOST_AXIS_MIN_SIN of its length seen: the arm's outline surrounds the hand's there).

Why these and not the objective, the outside fraction or the IoU. Measured on fits from rest
(8 cameras, 640x480, level 8; 37 poses of ``engine.synth.poses`` seed 0 (4 per class), 8 natural
grasps and the half-fist, exact and with 1 px boundary noise; 12 generated subjects, seeds 1-3,
capsule or organic, with and without a forearm, 1 px noise: 182 fits). A fit is *good* with a
finger mean error at most 6 deg, no digit's mean error over 12 deg and MPJPE at most 8 mm, *bad*
with MPJPE over 20 mm or a digit over 25 deg off (the rig's own hand: over 20 deg, or a finger
mean over 10), the rest is in between:

============================  ============  ===============  ============  ============
                              objective/pt  outside the hull  far_outside   unexplained
============================  ============  ===============  ============  ============
good, the rig's hand (55)     0.08-0.44     0-2 %            0 (max)       0 (max)
good, other hands (22)        0.63-1.98     0-9 %            0 (max)       2.7 % (max)
good, with a forearm (17)     2.44-5.05     0-8 %            0 (max)       3.7 % (max)
bad, the rig's hand (10)      1.03-7.31     6-29 %           3.9 % (med)   1.8 % (med)
bad, other hands (6)          1.03-6.30     4-14 %           1.5 % (med)   6.7 % (med)
bad, with a forearm (26)      3.84-8.36     3-20 %           0.6 % (med)   13 % (med)
============================  ============  ===============  ============  ============

The objective separates the rig's own hand (good at most 0.44, bad from 1.03) and nothing else: a
hand of other proportions fitted correctly is off everywhere by a millimetre or two, and a forearm
adds its whole outline. The share outside the hull of a correct fit reaches 9 % for a hand
thinner than the rig. A correct fit of another person's hand is off everywhere by a little, a lost
one somewhere by a lot, and the rule counts the latter: with LOST_FAR_OUTSIDE 1 % and
LOST_UNEXPLAINED 5 % it flags none of the 94 good fits, 8 of the 10 bad fits of the rig's hand
(both half-fists among them), 27 of the 32 bad fits of other hands and 4 of the 46 in between.
No good fit has a vertex more than 6 mm out (at 5 mm: 3 of 94 do), so the margin is about a
millimetre; the unexplained share has 1.35 times the largest good value. On a held-out set (pose
seed 7 and subjects 101-102, 148 fits, forearm subjects fitted with and without the rig's forearm)
it flagged none of 88 good fits, 23 of 29 bad ones and 2 of 31 in between. At 200x150 pixels
(1.8 mm a pixel) the same rule flags 4 of 12 bad fits of the rig's hand and no good one: the
silhouettes are too coarse to tell a finger that is 5 mm off. Missed, at every resolution:
fingers curled wrongly inside a fist's silhouette (the ring or little finger's DIP straight for
60 deg, abducted to its limit), which neither sticks out nor leaves an outline unexplained.

Anatomy covers part of that (:func:`lost_measures`' other keys, thresholds in :mod:`.config`):
two fingers' capsules overlapping by more than LOST_CONTACT_MM (``overlap_mm``), neighbouring
MP flexions more than COUPLING_FREE_DEG + LOST_COUPLING_DEG apart (``coupling_deg``, the excess
over the free band), and a finger's MP abducted more than LOST_ABD_DEG beyond what its flexion
allows (``abd_deg``: the collateral ligaments, :data:`~.config.ABD_FLEXED_DEG`): the finger
pushed sideways into the gap a tangle left. The straight DIP is the DIP prior's
(:data:`~.config.W_DIP`), not the rule's: a DIP off its PIP is common in fits that are otherwise
right, and the prior puts it back where the images say nothing.
"""

from __future__ import annotations

import math

import numpy as np

from ...model.kinematics import forward_nb
from . import config as C
from .config import Stage


def lost_measures(fit, q, s=1.0) -> dict:
    """The rule's measures (module doc) of ``fit`` (an LMFit in silhouette mode) at (q, s).

    Returns
    -------
    dict
        ``far_outside`` (the largest share over the digits), ``digit`` (which digit that is),
        ``unexplained`` (share of the counted contour points), ``counted`` (how many counted),
        ``pull_median2`` (the median of their squared distances to the model's outline, mm^2:
        what a fit leaves on most of the outline, :func:`concentrated`),
        ``overlap_mm`` and ``overlap`` (the deepest pair), ``coupling_deg``, ``abd_deg`` and
        ``abd_digit`` (the anatomical tests of the module doc).
    """
    push, pull, counted, _, tested = rule_rows(fit, q, s)
    worst, digit = 0.0, ""
    for name, sel in _digit_vertices(fit).items():
        share = float((push[sel & tested] > C.LOST_PUSH_MM).mean())
        if share > worst:
            worst, digit = share, name
    n = int(counted.sum())
    pull2 = pull[counted] ** 2
    depth, link_a, link_b = fit._contact.max_depth(forward_nb(fit.rig, np.asarray(q, np.float64), fit.base))
    return {
        "far_outside": worst,
        "digit": digit,
        "unexplained": float((pull[counted] > C.LOST_PULL_MM).sum() / max(n, 1)),
        "counted": n,
        "pull_median2": float(np.median(pull2)) if n else 0.0,
        "overlap_mm": depth,
        "overlap": (link_a, link_b),
        "coupling_deg": max(
            (abs(float(q[a]) - float(q[b])) - C.COUPLING_FREE_DEG for a, b in fit._coupling_pairs),
            default=-C.COUPLING_FREE_DEG,
        ),
        **_abduction(fit, q),
    }


def _abduction(fit, q) -> dict:
    """``abd_deg``: the largest excess of a finger's MP abduction over what its flexion allows
    (the rule of :data:`~.config.ABD_FLEXED_DEG`; <= 0 within it) and ``abd_digit``, whose."""
    worst, digit = -np.inf, ""
    for abd, flex, lim_lo, lim_hi in fit._abd_limits:
        a = float(q[abd])
        f = min(max(float(q[flex]), 0.0), C.ABD_LOCK_FLEX_DEG) / C.ABD_LOCK_FLEX_DEG
        lim = lim_hi if a > 0 else lim_lo
        excess = abs(a) - (lim - (lim - C.ABD_FLEXED_DEG) * f)
        if excess > worst:
            worst, digit = excess, fit.rig.dof_names[abd].split(".")[0]
    return {"abd_deg": float(worst) if digit else 0.0, "abd_digit": digit}


def _digit_vertices(fit) -> dict:
    """Per digit with an MP joint (``<digit>.mp.flex``), a (v,) bool mask of the vertices on the
    links that joint moves (the phalanges; the metacarpals are the palm's). Cached on the fit."""
    cached = getattr(fit, "_lost_digits", None)
    if cached is None:
        rig = fit.rig
        desc = np.eye(rig.n_links, dtype=bool)
        for i in range(rig.n_links - 1, 0, -1):  # parents come before children
            desc[rig.parents[i]] |= desc[i]
        cached = {}
        for k, name in enumerate(rig.dof_names):
            if name.endswith(".mp.flex"):
                cached[name.split(".")[0]] = desc[rig.dof_link[k]][fit.surface.link]
        fit._lost_digits = cached
    return cached


def rule_rows(fit, q, s=1.0):
    """What the rule counts, at (q, s), full resolution, every vertex.

    Returns
    -------
    push : (v,) float64, mm
        Per surface vertex, how far it lies outside the silhouette of the cameras that see it (the
        largest over them; 0 inside every one, and for a vertex not tested).
    pull : (k,) float64, mm
        Per observed contour point (all cameras, in order), its distance to the model's outline
        (0 for a point the objective did not match to an outline vertex).
    counted : (k,) bool
        The contour points on the hand's side of the model's wrist (module doc).
    matched : (k,) int64
        The surface vertex each contour point was matched to (-1 for none).
    tested : (v,) bool
        The vertices the push was tested on: every LOST_VERTEX_STRIDE-th of those with rows (the
        forearm beyond the hull's cut has none, :class:`engine.solvers.base.ArmCut`).
    """
    factor = min(fit._levels)  # the finest level prepared (1 unless the schedule skips it)
    stage = Stage(factor, 0, 3.0, C.LOST_VERTEX_STRIDE, 1, 0.0)
    q = np.asarray(q, np.float64)
    frames, verts = fit._rows_at(q, float(s), stage, jacobian=False)  # (often result()'s: Objective._rows_at)
    R = fit._rows
    lv = fit._levels[factor]
    nv, n_all = verts.shape[0], fit.surface.n_vertices
    index = np.arange(n_all)  # the surface vertex of each of the kernel's vertices
    if nv != n_all:  # the arm beyond the hull's cut got no rows (objective's _rows_at)
        index = np.flatnonzero(~fit._arm_beyond(frames, fit._vertices(q, float(s))))
    tested = np.zeros(n_all, bool)
    tested[index[:: int(stage.stride)]] = True
    push = np.zeros(n_all)
    pull = np.zeros(int(lv["c_off"][-1]))
    counted = np.ones(len(pull), bool)
    matched = np.full(len(pull), -1, np.int64)
    wrist = frames[0, :3, 3]
    axis = frames[0, :3, 1] * C.LOST_AXIS_MM
    for c, cam in enumerate(fit.cameras):
        n = int(R["n"][c])
        r, kind, ids = R["r"][c, :n], R["k"][c, :n], R["id"][c, :n]
        out = kind == 0
        np.maximum.at(push, index[ids[out]], r[out])
        lo, hi = int(lv["c_off"][c]), int(lv["c_off"][c + 1])
        point = lo + ids[~out] // nv - 1  # the kernel's id: nv * (1 + point) + vertex
        pull[point] = np.abs(r[~out])
        matched[point] = index[ids[~out] % nv]
        a, b = _pixel(cam, wrist), _pixel(cam, wrist + axis)
        depth = float((cam.R @ wrist + cam.t)[2])
        if a is None or b is None:
            counted[lo:hi] = False
            continue
        d = b - a
        length = float(np.hypot(*d))
        if length < C.LOST_AXIS_MIN_SIN * C.LOST_AXIS_MM * float(cam.K[0, 0]) / depth:
            counted[lo:hi] = False  # a view along the arm: its outline may be all forearm
            continue
        pts = lv["cpts"][lo:hi] / float(lv["inv_f"])  # full-resolution px
        counted[lo:hi] = (pts - a) @ (d / length) * (C.LOST_AXIS_MM / length) > -C.LOST_WRIST_MM
    return push, pull, counted, matched, tested


def _pixel(cam, X):
    """Full-resolution pixel (2,) of a world point (mm), None behind the camera (no distortion:
    the rule needs a direction in the image, not a precise point)."""
    x = cam.R @ X + cam.t
    if x[2] <= 1.0:
        return None
    return np.array([cam.K[0, 0] * x[0] / x[2] + cam.K[0, 2], cam.K[1, 1] * x[1] / x[2] + cam.K[1, 2]])


def verdict(measures: dict, widened: bool = False) -> str:
    """Why a fit with these measures looks lost (the module doc's rule), ``""`` if it does not.
    ``widened``: the fit's widened search ran (engine.solvers.lm.widen) and this is what it kept;
    then a finger still abducted beyond what its flexion allows by more than SUSPECT_ABD_DEG, or
    coupled fingers' MP flexions still past the coupling's free band (SUSPECT_COUPLING_DEG), is
    lost too: the widening ran to resolve that suspicion and did not (training seed 7, organic
    hand without its arm, pose 5, a fist from rest: mean finger error 15.2 deg, a finger abducted
    8 deg beyond the rule, under LOST_ABD_DEG, silent; correct fits of the rig's hand stay within
    1.4 deg of it, those of the organic hand's seen at -1.1 or less)."""
    why = []
    if (
        widened
        and measures.get("abd_deg", 0.0) > C.SUSPECT_ABD_DEG
        and not measures.get("abd_deg", 0.0) > C.LOST_ABD_DEG
    ):
        why.append(
            f"the {measures['abd_digit']} finger abducted {measures['abd_deg']:.0f} deg beyond what its "
            "flexion allows after the widened search"
        )
    if widened and C.SUSPECT_COUPLING_DEG < measures.get("coupling_deg", -1.0) <= C.LOST_COUPLING_DEG:
        why.append(
            f"neighbouring fingers' MP flexions {measures['coupling_deg'] + C.COUPLING_FREE_DEG:.0f} deg "
            "apart after the widened search"
        )
    if measures["far_outside"] > C.LOST_FAR_OUTSIDE:
        why.append(
            f"{100 * measures['far_outside']:.0f} % of the {measures['digit']} finger more than "
            f"{C.LOST_PUSH_MM:g} mm outside a silhouette"
        )
    if measures["unexplained"] > C.LOST_UNEXPLAINED:
        why.append(
            f"{100 * measures['unexplained']:.1f} % of the outline more than {C.LOST_PULL_MM:g} mm "
            "from the hand"
        )
    if measures.get("overlap_mm", 0.0) > C.LOST_CONTACT_MM:
        a, b = measures["overlap"]
        why.append(f"the {a} and {b} links overlap by {measures['overlap_mm']:.0f} mm (fingers tangled)")
    if measures.get("coupling_deg", 0.0) > C.LOST_COUPLING_DEG:
        why.append(
            f"neighbouring fingers' MP flexions {measures['coupling_deg'] + C.COUPLING_FREE_DEG:.0f} deg "
            "apart (fingers tangled)"
        )
    if measures.get("abd_deg", 0.0) > C.LOST_ABD_DEG:
        why.append(
            f"the {measures['abd_digit']} finger abducted {measures['abd_deg']:.0f} deg beyond what its "
            "flexion allows (fingers tangled)"
        )
    return ", ".join(why)


def suspect(measures: dict) -> str:
    """Why a fit with these measures may have tangled fingers although it does not look lost
    (the anatomical measures past the softer SUSPECT_* bounds of :mod:`.config`), ``""`` if not.
    Read by the fit only when its final objective is also above the final gate: then the
    widened search runs (it keeps the lowest objective, so a false suspicion costs time only)."""
    why = []
    if measures.get("overlap_mm", 0.0) > C.SUSPECT_CONTACT_MM:
        why.append("overlap")
    if measures.get("coupling_deg", -1.0) > C.SUSPECT_COUPLING_DEG:
        why.append("coupling")
    if measures.get("abd_deg", -1.0) > C.SUSPECT_ABD_DEG:
        why.append("abduction")
    return ", ".join(why)


def outline_roughness(masks, sigma_px=None) -> np.ndarray:
    """Per mask, how rough its outline is: the area (px) by which it differs from itself smoothed
    (a Gaussian of ``sigma_px``, default ROUGH_SIGMA_PX, thresholded at one half) over the length
    (px) of the smoothed outline, i.e. the mean distance (full-resolution px) of the outline from
    a smooth one. A rasterised silhouette gives about 0.01, 1 px of outline noise
    (:func:`engine.synth.subjects.boundary_noise`) about 0.58, 2 px about 1.0.

    Parameters
    ----------
    masks : list of (h, w) arrays (nonzero = hand)

    Returns
    -------
    (c,) float64, px
    """
    import cv2

    sigma = C.ROUGH_SIGMA_PX if sigma_px is None else float(sigma_px)
    pad = int(math.ceil(4 * sigma)) + 1
    out = np.zeros(len(masks))
    for c, m in enumerate(masks):
        m8 = (np.asarray(m) > 0).astype(np.uint8)
        x, y, w, h = cv2.boundingRect(m8)
        if w == 0 or h == 0:
            continue
        y0, x0 = max(y - pad, 0), max(x - pad, 0)
        crop = m8[y0 : y + h + pad, x0 : x + w + pad].astype(np.float32)
        smooth = (cv2.GaussianBlur(crop, (0, 0), sigma) > 0.5).astype(np.uint8)
        contours, _ = cv2.findContours(smooth, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        length = sum(cv2.arcLength(k, True) for k in contours)
        out[c] = float(np.abs(smooth.astype(np.float32) - crop).sum()) / max(length, 1.0)
    return out


def noise_floor(masks, mm_per_px) -> float:
    """The final objective per observed contour point (mm^2) that a correct fit of the rig's own
    hand leaves on these silhouettes: FLOOR_EXACT (the rasterised outline against the model's) plus
    FLOOR_ROUGH times the mean over the cameras of the outline's roughness
    (:func:`outline_roughness`) squared in mm (``mm_per_px`` (c,): full-resolution pixel size at
    the hand). The polish's gate is this plus POLISH_MARGIN (config)."""
    r = outline_roughness(masks) * np.asarray(mm_per_px, np.float64)
    return float(C.FLOOR_EXACT + C.FLOOR_ROUGH * np.mean(r * r))


def final_gates(masks, mm_per_px) -> tuple[float, float, float]:
    """(noise floor, final gate, polish gate) per contour point (mm^2) for these silhouettes: the
    final gate is the absolute FINAL_GATE (config says why it does not follow the floor); the
    polish runs POLISH_MARGIN above the floor (:func:`noise_floor`)."""
    floor = noise_floor(masks, mm_per_px)
    return floor, C.FINAL_GATE, floor + C.POLISH_MARGIN


def concentrated(measures: dict, cost_per_point: float) -> bool:
    """Is the fit's objective carried by a few contour points (a digit wrong) rather than spread
    over the whole outline (noise, another hand's shape): its final objective per contour point
    more than CONCENTRATED_RATIO times the median squared distance of the outline from the model
    (``pull_median2``). Correct fits of the rig's hand stay at or below 2.7, with exact masks or
    1 px of outline noise."""
    return cost_per_point > C.CONCENTRATED_RATIO * max(measures.get("pull_median2", 0.0), 1e-9)
