"""The LM fit's global search from the rest pose (engine/solvers/lm): candidates, turns, fingers.

Owns :class:`GlobalSearch`, the part of :class:`engine.solvers.lm.fit.LMFit` that finds the pose
to refine when the fit starts from rest, and the per-digit hypotheses it tries. Units: mm and
degrees; world = the cameras' frame.

Initialisation. From the rest pose (``init`` None or all zeros, ``search="auto"``) the pose is
searched, in this order, each step ending the search as soon as a candidate passes the quality
gate (SEARCH_GATE: the coarse objective per observed contour point, which separates a found hand
from a wrong one by a factor of 4 or more on exact masks):

1. *candidates*: for five finger starts (the init's fingers, a half-curled hand, a fist, the thumb
   folded in, a pointing hand), the hull's principal axes against the model's (8 proper sign/axis
   choices) and a fixed quasi-uniform set of 144 rotations (24 long-axis directions x 6 rolls),
   each centred on the hull's centroid, are scored by the objective without its Jacobian
   (``kernels_objective.score_rotations``) on every 23rd vertex at the coarsest level. Per finger start
   the best SEARCH_PER_START that differ by 45 deg are kept: ranked together, a compact start (the
   fist) fits inside any silhouette at any orientation and would crowd out the others;
2. each candidate, in score order, gets a short coarse LM (global DOFs first, then all);
3. the best so far is tried turned 180 deg about each of its own axes (a hand turned
   palm-for-back has nearly the same outline);
4. *finger search* on the FINGER_CANDIDATES best distinct orientations: per digit, a coarse grid
   of shapes over its range (FINGER_SHAPES, THUMB_SHAPES) replaces that digit's DOFs, and for a
   finger its PIP and DIP are curled anew with its root kept (FINGER_CURLS); the best two
   get a short LM on that digit alone, and the lowest objective is kept; neighbouring fingers are
   also tried swapped (two fingers that took each other's place cannot be undone one at a time).
   Up to two sweeps over the digits, then a short LM on everything.

The lowest objective is refined coarse to fine. If the final objective is still above the final
gate (the masks' noise floor and a margin, :func:`engine.solvers.lm.lost.noise_floor`) the finger
search runs once more at the next coarser level from the refined pose, and the better of the two
refined fits is kept. The gates only end work early: a fit that never meets them runs every step
(noisy masks do; the search then costs more time, not accuracy). With an init pose (tracking) no
search is made. The benchmark reports how often the search still fails (``failed_gt20mm``): mostly
random poses whose fingers cross each other.
"""

from __future__ import annotations

import math

import numpy as np

from ...model.kinematics import forward_nb, pose_points_nb
from ...model.rig import Rig
from ...model.rotations import angle_between_deg, rotation_vector, set_root
from ...model.shapes import SEARCH_STARTS, apply_shape
from ...model.surface import hand_vertices
from . import config as C
from .arm import arm_scores, hand_region
from .kernels_objective import score_rotations


def digit_shapes(rig: Rig):
    """Per digit, (its DOF indices (k,), shapes (h, k)): the finger search's hypotheses
    (FINGER_SHAPES, THUMB_SHAPES); DOFs a shape does not name stay 0. Digits are the DOF
    names' first part (``index.mp.flex`` -> ``index``); the arm's DOFs (the forearm) are no digit."""
    out = []
    hand = rig.hand_dofs
    for digit in dict.fromkeys(
        n.split(".")[0] for k, n in enumerate(rig.dof_names) if hand[k] and not n.startswith("global.")
    ):
        dofs = [k for k, n in enumerate(rig.dof_names) if n.split(".")[0] == digit]
        table = C.THUMB_SHAPES if digit == "thumb" else C.FINGER_SHAPES
        names = [rig.dof_names[k].split(".", 1)[1] for k in dofs]
        shapes = np.zeros((len(table), len(dofs)))
        for h, shape in enumerate(table):
            for key, v in shape.items():
                if key in names:
                    shapes[h, names.index(key)] = v
        out.append((np.array(dofs, np.int64), shapes))
    return out


def digit_curls(rig: Rig, dofs) -> tuple:
    """For one digit of :func:`digit_shapes` (its DOF indices ``dofs``), the finger search's
    curls: (the positions in ``dofs`` of its PIP and DIP flexions (2,), FINGER_CURLS (h, 2));
    empty for a digit without both (the thumb)."""
    names = [rig.dof_names[k].split(".", 1)[1] for k in dofs]
    if "pip.flex" not in names or "dip.flex" not in names:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    return np.array([names.index("pip.flex"), names.index("dip.flex")], np.int64), np.array(C.FINGER_CURLS)


def digit_pairs(rig: Rig):
    """Neighbouring fingers (consecutive digits in the rig's order, the thumb excepted) as
    (DOFs of the first (k,), the matching DOFs of the second (k,), both fingers' abduction DOFs):
    the finger search's swap moves. Matching DOFs share a name after the digit (``mp.flex``)."""
    digits = [
        d for d in dict.fromkeys(n.split(".")[0] for n in rig.dof_names) if d not in ("global", "thumb")
    ]
    out = []
    for d1, d2 in zip(digits, digits[1:]):
        a, b, abd = [], [], []
        for k, n in enumerate(rig.dof_names):
            digit, rest = n.split(".", 1)
            if digit == d1 and f"{d2}.{rest}" in rig.dof_names:
                if rest.endswith(".abd"):
                    abd += [k, rig.dof_names.index(f"{d2}.{rest}")]
                else:
                    a.append(k)
                    b.append(rig.dof_names.index(f"{d2}.{rest}"))
        if a:
            out.append((np.array(a, np.int64), np.array(b, np.int64), np.array(abd, np.int64)))
    return out


def search_rotations(directions: int, rolls: int) -> list:
    """The search's fixed rotation set: ``directions`` x ``rolls`` (3, 3) rotations taking the
    hand's long axis (+y) to a quasi-uniform direction (a Fibonacci sphere), each with ``rolls``
    turns about that axis, evenly spaced."""
    rots = []
    n = directions
    for i in range(n):
        z = 1 - 2 * (i + 0.5) / n
        phi = i * math.pi * (3 - math.sqrt(5))
        d = np.array([math.sqrt(1 - z * z) * math.cos(phi), math.sqrt(1 - z * z) * math.sin(phi), z])
        axis = np.cross([0.0, 1.0, 0.0], d)
        ang = math.acos(max(-1.0, min(1.0, d[1])))
        align = (
            rotation_vector(axis / np.linalg.norm(axis) * ang)
            if np.linalg.norm(axis) > 1e-9
            else (np.eye(3) if d[1] > 0 else np.diag([1.0, -1.0, -1.0]))
        )
        for j in range(rolls):
            rots.append(align @ rotation_vector([0.0, 2 * math.pi * j / rolls, 0.0]))
    return rots


class GlobalSearch:
    """The global search of :class:`~engine.solvers.lm.fit.LMFit` (a mixin: generators the fit's
    ``_run`` drives, one LM iteration per ``next()``).

    Uses the objective (:class:`~engine.solvers.lm.objective.Objective`), the fit's LM track
    (``_begin_track``, ``_lm_iteration``, ``_q``, ``_s``, ``_free``, ``_cur``) and reads ``_gate``,
    ``_search_stage``, ``_candidates``, ``_digit_shapes`` and ``_digit_pairs``.
    """

    def _search_candidates(self, q0, centre):
        """Global start poses (module doc): for each finger start, the hull's principal axes
        against the model's (8) and a fixed quasi-uniform set of rotations (SEARCH_DIRECTIONS x
        SEARCH_ROLLS), each centred on the hull; ranked by the objective on a vertex subset at the
        coarsest level. Returns the kept ones (SEARCH_PER_START per finger start, at least
        SEARCH_SEPARATION_DEG apart) as (score, order, start index, pose), best first."""
        rig = self.rig
        c = self.hull.centers()
        if len(c) > C.SEARCH_AXES_POINTS:
            c = c[np.linspace(0, len(c) - 1, C.SEARCH_AXES_POINTS).astype(np.int64)]
        centres = [np.asarray(centre, np.float64)]
        hand_v = hand_vertices(rig, self.surface)
        scored_v = np.ones(self.surface.n_vertices, bool)
        arm_dir = None
        if rig.has_forearm and self.mode == "silhouette":  # the hand's end of the hull (lm/arm.py)
            found = hand_region(c, self.cameras, rig.hand_length_mm)
            if found is not None:
                centres, c, arm_dir, cut = found
                arm_dir = (arm_dir, cut)
                centre = c.mean(axis=0)
            else:  # no arm at a cut (a sleeve, a crop): the candidates are scored on the hand alone
                scored_v = hand_v
        Eh = np.linalg.eigh(np.cov((c - centre).T))[1][:, ::-1]
        starts = [q0.copy()]
        for shape in SEARCH_STARTS:  # a full DOF name wins over a finger-generic key
            starts.append(rig.clamp(apply_shape(rig, q0, shape)))
        rots = search_rotations(C.SEARCH_DIRECTIONS, C.SEARCH_ROLLS)
        sub = np.arange(0, self.surface.n_vertices, C.SEARCH_VERTEX_STRIDE)
        sub = sub[scored_v[sub]]
        scored = []
        for si, qz in enumerate(starts):
            qz = qz.copy()
            qz[rig.dof_link == 0] = 0.0
            frames = forward_nb(rig, qz, self.base)
            v = pose_points_nb(frames, self.surface.local, self._vlink)
            cm = v[hand_v].mean(axis=0)
            Em = np.linalg.eigh(np.cov((v[hand_v] - cm).T))[1][:, ::-1]
            cands = []
            for perm in ((0, 1, 2), (1, 0, 2)):
                Ep = Eh[:, list(perm)]
                for s1, s2 in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                    S = np.diag([s1, s2, 1.0])
                    A = Ep @ S @ Em.T
                    if np.linalg.det(A) < 0:
                        S[2, 2] = -1.0
                        A = Ep @ S @ Em.T
                    cands.append(A)
            R0 = frames[0, :3, :3]
            cands += [Rw @ R0.T for Rw in rots]  # absolute orientations of the hand
            _, _, nrm, _ = self._geometry(qz, 1.0)
            vs, ns, ls = v[sub], nrm[sub], self._vlink[sub]
            cands = np.ascontiguousarray(cands)
            for ctr in centres:  # one centre, or the hand's end of a hull with an arm (lm/arm.py)
                ctr = np.ascontiguousarray(ctr, np.float64)
                qs = [qz] * len(cands)
                if arm_dir is not None:  # the forearm turned towards the hull's arm (lm/arm.py)
                    costs, qs = arm_scores(self, qz, cands, cm, ctr, arm_dir, sub, hand_v)
                elif self.mode == "silhouette":  # one kernel call for all of them
                    costs = np.empty(len(cands))
                    score_rotations(
                        np.ascontiguousarray(vs),
                        np.ascontiguousarray(ns),
                        cm,
                        ctr,
                        cands,
                        *self._silhouette_data(self._levels[self._search_stage.factor]),
                        1.0,
                        C.W_PULL,
                        float(self._search_stage.cauchy),
                        float(self._search_stage.cauchy_push),
                        costs,
                    )
                else:
                    costs = [
                        self._subset_cost(
                            np.ascontiguousarray((vs - cm) @ A.T + ctr), np.ascontiguousarray(ns @ A.T), ls
                        )
                        for A in cands
                    ]
                for cost, A, qa in zip(costs, cands, qs):
                    scored.append((float(cost), len(scored), si, A, qa, frames[0], cm, ctr))
        scored.sort(key=lambda t: (t[0], t[1]))
        # per finger start the best SEARCH_PER_START that differ by SEARCH_SEPARATION_DEG: a start
        # whose fingers match the hand's scores far better at the right orientation than the others,
        # and a compact start (the fist) fits inside any silhouette at any orientation
        ranked, rots_kept = [], {}
        for cost, order, si, A, qz, F0, cm, ctr in scored:
            kept = rots_kept.setdefault(si, [])
            if len(kept) >= C.SEARCH_PER_START:
                continue
            M = F0.copy()
            M[:3, :3] = A @ M[:3, :3]
            M[:3, 3] = A @ (M[:3, 3] - cm) + ctr
            if any(angle_between_deg(Rk, M[:3, :3]) < C.SEARCH_SEPARATION_DEG for Rk in kept):
                continue
            kept.append(M[:3, :3])
            ranked.append((cost, order, si, set_root(rig, qz, self.base, M, self._root_parent_inv)))
        return ranked

    def _turned(self, q, axis):
        """``q`` with the hand turned 180 deg about its root's ``axis`` through its vertex centroid."""
        frames = forward_nb(self.rig, q, self.base)
        u = frames[0, :3, axis] / np.linalg.norm(frames[0, :3, axis])
        return self._rotated(q, 2.0 * np.outer(u, u) - np.eye(3))  # rotation by pi about u

    def _distinct(self, ranked, limit, seen):
        """Yield (c, q) of ``ranked`` ((c, tie-break, q), best first) whose root orientation is at
        least SEARCH_SEPARATION_DEG from every one in ``seen`` (a list of (3, 3), appended to),
        until ``seen`` holds ``limit``."""
        for c, _, q in ranked:
            if len(seen) >= limit:
                return
            R = forward_nb(self.rig, q, self.base)[0, :3, :3]
            if any(angle_between_deg(Rk, R) < C.SEARCH_SEPARATION_DEG for Rk in seen):
                continue
            seen.append(R)
            yield c, q

    def _rotated(self, q, A):
        """``q`` with the hand turned by the world rotation ``A`` (3, 3) about its vertex centroid."""
        frames = forward_nb(self.rig, q, self.base)
        v = pose_points_nb(frames, self.surface.local, self._vlink)
        c = v[hand_vertices(self.rig, self.surface)].mean(axis=0)  # the hand's, not the arm's
        M = frames[0].copy()
        M[:3, :3] = A @ M[:3, :3]
        M[:3, 3] = A @ (M[:3, 3] - c) + c
        return set_root(self.rig, q, self.base, M, self._root_parent_inv)

    def _good(self, cost) -> bool:
        """The search's gate (SEARCH_GATE): is a coarse objective that of a found hand?"""
        return self._gate is not None and cost < self._gate

    def _short_fit(self, q, stage, free=None, held_iters=0, iters=None, s=1.0):
        """Generator: a short LM at ``stage`` from (q, s), the first ``held_iters`` iterations with
        only the global DOFs free, then ``iters`` (default SEARCH_ALL_ITERS) with ``free`` (default
        all). Returns (cost, q, s)."""
        iters = C.SEARCH_ALL_ITERS if iters is None else iters
        if held_iters:
            # the global DOFs, and the hand's scale when it is estimated (a size, as global as
            # the placement): the free mask spans every parameter, the scale's included
            held = np.zeros(self.P, bool)
            held[: self.rig.n_dofs] = self.rig.dof_link == 0
            held[self.rig.n_dofs :] = True
            self._begin_track(q, s, held)
        else:
            self._begin_track(q, s, free)
        for it in range(held_iters + iters):
            if held_iters and it == held_iters:
                self._free = np.ones(self.P, bool) if free is None else free
            yield
            if not self._lm_iteration(stage) and it >= held_iters:
                break
        if self._cur is None:
            self._cur = self._normal_equations(self._q, self._s, stage)
        return self._cur[0], self._q.copy(), self._s

    def _finger_search(self, *args, **kwargs):
        """Generator: :meth:`_finger_search_body` with the anatomical priors off (they would bar a
        digit's hypothesis beside neighbours still at their old shape; the refinement has them)."""
        self._search_depth = getattr(self, "_search_depth", 0) + 1
        try:
            return (yield from self._finger_search_body(*args, **kwargs))
        finally:
            self._search_depth -= 1

    def _search(self):
        """Generator: :meth:`_search_body` with the anatomical priors off (as the finger search)."""
        self._search_depth = getattr(self, "_search_depth", 0) + 1
        try:
            return (yield from self._search_body())
        finally:
            self._search_depth -= 1

    def _finger_search_body(self, q, cost, stage, s=1.0, gate=None):
        """Generator: per-digit shape hypotheses (module doc) from (q, its cost at ``stage``).
        For each digit in turn, every shape of FINGER_SHAPES / THUMB_SHAPES replaces that digit's
        DOFs and is scored; the best FINGER_TRY run a short LM on that digit's DOFs alone, and the
        lowest objective (the current fingers included) is kept. Up to FINGER_SWEEPS sweeps over
        the digits (fewer once the objective is below ``gate``), on the FINGER_SUBSET model; then a
        short LM on everything at ``stage``. The hand scale ``s`` is held. Returns (cost, q) at
        ``stage``, the input's if nothing was better."""
        q_in, c_in = q, cost
        fst = stage._replace(subset=max(stage.subset, C.FINGER_SUBSET))
        cost = self._pose_cost(q, fst, s)
        for _ in range(C.FINGER_SWEEPS):
            improved = False
            for dofs, shapes in self._digit_shapes:
                free = np.zeros(self.P, bool)
                free[dofs] = True
                scored = []
                for h, values in enumerate(shapes):
                    q2 = q.copy()
                    q2[dofs] = values
                    q2 = self.rig.clamp(q2)
                    scored.append((self._pose_cost(q2, fst, s), h, q2))
                # the digit's own MP and abduction kept, its PIP and DIP curled anew (a finger
                # whose root is right and whose tip the LM bent the wrong way, hidden in a fist)
                at, curls = digit_curls(self.rig, dofs)
                for h, values in enumerate(curls):
                    q2 = q.copy()
                    q2[dofs[at]] = values
                    q2 = self.rig.clamp(q2)
                    scored.append((self._pose_cost(q2, fst, s), len(shapes) + h, q2))
                scored.sort(key=lambda t: (t[0], t[1]))
                for _, _, q2 in scored[: C.FINGER_TRY]:
                    c2, q3, _ = yield from self._short_fit(q2, fst, free=free, iters=C.FINGER_ITERS, s=s)
                    if c2 < cost:
                        cost, q, improved = c2, q3, True
            # neighbouring fingers that took each other's place: swap their flexions
            for a, b, abd in self._digit_pairs:
                q2 = q.copy()
                q2[a], q2[b] = q[b], q[a]
                q2[abd] = 0.0
                free = np.zeros(self.P, bool)
                free[a] = free[b] = free[abd] = True
                c2, q3, _ = yield from self._short_fit(
                    self.rig.clamp(q2), fst, free=free, iters=C.FINGER_ITERS, s=s
                )
                if c2 < cost:
                    cost, q, improved = c2, q3, True
            if not improved or (gate is not None and cost < gate):
                break
        held = np.ones(self.P, bool)
        held[self.rig.n_dofs :] = False
        c2, q2, _ = yield from self._short_fit(q, stage, free=held, s=s)
        return (c2, q2) if c2 < c_in else (c_in, q_in)

    def _search_body(self):
        """Generator: the global search from the hull (module doc); returns the pose to refine."""
        stage = self._search_stage
        finals = []  # (coarse cost, order, pose)
        tried = []  # orientations the finger search ran on
        # what the widened search (engine.solvers.lm.widen) starts from if the fit looks lost
        self._search_finals, self._search_tried, self._search_reached = finals, tried, 0
        self._search_fingered = []  # the finger search's fits, one per orientation it ran on

        def best():
            return min(finals, key=lambda t: (t[0], t[1]))

        kept = [q for _, _, _, q in self._candidates]
        for qc in kept:  # the kept starts: global DOFs first, then everything
            c, q, _ = yield from self._short_fit(qc, stage, held_iters=C.SEARCH_GLOBAL_ITERS)
            finals.append((c, len(finals), q))
            self._search_reached += 1
            if self._good(c):
                return q
        # a hand turned 180 deg about one of its own axes has nearly the same outline: try the
        # best so far turned so, through the same short fit
        for q in [self._turned(best()[2], axis) for axis in range(3)]:
            c, q, _ = yield from self._short_fit(q, stage, held_iters=C.SEARCH_GLOBAL_ITERS)
            finals.append((c, len(finals), q))
            if self._good(c):
                return q
        if self._gate is not None:  # the orientation may be right and some fingers wrong
            ranked = sorted(finals, key=lambda t: (t[0], t[1]))
            for c, q in self._distinct(ranked, C.FINGER_CANDIDATES, tried):
                c, q = yield from self._finger_search(q, c, stage, gate=self._gate)
                finals.append((c, len(finals), q))
                self._search_fingered.append(q)
                if self._good(c):
                    return q
        return best()[2]
