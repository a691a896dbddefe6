"""Fingers through fingers: the interpenetration of the rig's phalanges (engine/model).

Owns :class:`FingerCapsules` (the phalanges of the four fingers as segments with a radius, and
the pairs of links of different fingers), :func:`penetration` (how deep each pair overlaps at a
pose) and :meth:`FingerCapsules.rows` (that depth beyond a free margin as residual rows with
their Jacobian, for a solver). Units: mm and degrees; world = the frame of the link frames given.

Why. The silhouettes cannot tell which finger fills which part of a fist's outline: neighbouring
fingers tangled (a middle finger curled into the ring finger's place, the ring finger abducted
into the middle's) explain the images almost as well as the true pose, and both solvers settle
there (issue 12: 2 to 9 of 105 natural poses from rest). A real finger never passes through its
neighbour, so the depth by which two fingers' capsules overlap is a measure the images do not
give: measured on 105 natural poses of the rig's own hand (``engine.synth.poses``, seed 0) the
true poses overlap by at most 3.5 mm (fingers pressed together in a fist; the capsules are
round where a finger's flesh gives), the tangled fits by 13 mm.

Geometry. Each phalanx (a finger's ``prox``, ``mid`` and ``dist`` links; the metacarpals are
the palm's, the thumb is left out: a pinch presses it onto the index) is the segment of its
capsule's span on the link's Y axis, with the mean of its two radii. Two links of different
fingers overlap by ``r_a + r_b - d``, with ``d`` the distance between their segments (closest
points, clamped to both segments). A pair of the same finger never counts.
"""

from __future__ import annotations

import math

import numpy as np

from .rig import Rig

#: The fingers whose phalanges are tested (the thumb is left out: module doc).
FINGERS = ("index", "middle", "ring", "little")
PHALANGES = ("prox", "mid", "dist")


class FingerCapsules:
    """The four fingers' phalanges of ``rig`` as capsules, and their pairs (module doc)."""

    def __init__(self, rig: Rig):
        self.rig = rig
        links, digit = [], []
        for i, name in enumerate(rig.link_names):
            parts = name.split(".")
            if len(parts) == 2 and parts[0] in FINGERS and parts[1] in PHALANGES:
                links.append(i)
                digit.append(FINGERS.index(parts[0]))
        self.links = np.array(links, np.int64)
        self.digit = np.array(digit, np.int64)
        self.radius = rig.radius[self.links].mean(axis=1) if len(links) else np.zeros(0)
        self.span = rig.span[self.links] if len(links) else np.zeros((0, 2))
        a, b = np.triu_indices(len(links), 1)
        keep = self.digit[a] != self.digit[b]
        self.pair_a, self.pair_b = a[keep], b[keep]
        # which DOFs move each tested link: its own and its ancestors' (rotations only; the root's
        # move both links of a pair alike and never change their overlap)
        anc = np.eye(rig.n_links, dtype=bool)
        for i in range(1, rig.n_links):  # parents come before children
            anc[i] |= anc[rig.parents[i]]
        moves = anc[:, rig.dof_link]  # (links, dofs): dof k moves link i
        moves &= (rig.dof_link != 0)[None, :]
        self.moves = moves[self.links]

    def segments(self, frames: np.ndarray):
        """World end points (n, 3) and (n, 3) of the tested phalanges' segments at ``frames``."""
        F = frames[self.links]
        y = F[:, :3, 1]
        o = F[:, :3, 3]
        return o + y * self.span[:, :1], o + y * self.span[:, 1:]

    def depths(self, frames: np.ndarray):
        """Per pair (pair_a, pair_b): overlap depth (m,) mm (negative: apart), and the closest
        points on a's and b's segments (m, 3) each."""
        p0, p1 = self.segments(frames)
        pa, pb = _closest_points(p0[self.pair_a], p1[self.pair_a], p0[self.pair_b], p1[self.pair_b])
        d = np.linalg.norm(pa - pb, axis=1)
        return self.radius[self.pair_a] + self.radius[self.pair_b] - d, pa, pb

    def max_depth(self, frames: np.ndarray) -> tuple:
        """(the deepest overlap in mm, its two link names); (-inf, "", "") with no pairs."""
        if not len(self.pair_a):
            return -math.inf, "", ""
        depth, _, _ = self.depths(frames)
        k = int(np.argmax(depth))
        names = self.rig.link_names
        return float(depth[k]), names[self.links[self.pair_a[k]]], names[self.links[self.pair_b[k]]]

    def rows(self, frames, axes, pivots, free_mm: float, weight: float, n_params: int):
        """Residual rows ``weight * (depth - free_mm)`` of the pairs deeper than ``free_mm`` and
        their Jacobian (m, n_params) per degree of each rotation DOF (frames from
        :func:`engine.model.kinematics.forward_nb`, axes and pivots from ``dof_axes_nb``)."""
        if not len(self.pair_a):
            return np.zeros(0), np.zeros((0, n_params))
        depth, pa, pb = self.depths(frames)
        hit = np.flatnonzero(depth > free_mm)
        if not len(hit):
            return np.zeros(0), np.zeros((0, n_params))
        r = weight * (depth[hit] - free_mm)
        J = np.zeros((len(hit), n_params))
        to_rad = math.pi / 180.0
        for row, m in enumerate(hit):
            gap = pa[m] - pb[m]
            length = float(np.linalg.norm(gap))
            if length < 1e-9:
                continue  # segments crossing exactly: no direction to push apart (measure-zero)
            n = gap / length
            for side, p, sign in ((self.pair_a[m], pa[m], 1.0), (self.pair_b[m], pb[m], -1.0)):
                ks = np.flatnonzero(self.moves[side])
                if not len(ks):
                    continue
                v = np.cross(axes[ks], p[None, :] - pivots[ks])  # d p / d q_k per radian
                # depth = ra + rb - |pa - pb|: d depth = -n . (d pa - d pb)
                J[row, ks] += -sign * weight * to_rad * (v @ n)
        return r, J


def _closest_points(p0, p1, q0, q1):
    """Closest points (m, 3), (m, 3) between segments p0-p1 and q0-q1, row by row (clamped)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    den = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 1e-12, np.clip((b * f - c * e) / den, 0.0, 1.0), 0.0)
        t = np.where(e > 1e-12, (b * s + f) / e, 0.0)
        s = np.where(t < 0.0, np.where(a > 1e-12, np.clip(-c / a, 0.0, 1.0), 0.0), s)
        s = np.where(t > 1.0, np.where(a > 1e-12, np.clip((b - c) / a, 0.0, 1.0), 0.0), s)
    t = np.clip(t, 0.0, 1.0)
    return p0 + d1 * s[:, None], q0 + d2 * t[:, None]


def penetration(rig: Rig, q, base=None) -> tuple:
    """(the deepest overlap of two fingers at pose ``q``, mm; its two link names): module doc."""
    from .kinematics import forward

    return FingerCapsules(rig).max_depth(forward(rig, np.asarray(q, np.float64), base))
