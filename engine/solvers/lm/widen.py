"""The LM fit's widened search (engine/solvers/lm): what runs when a fit from rest looks lost.

Owns :class:`Widening`, the part of :class:`engine.solvers.lm.fit.LMFit` that takes over when
the normal search and refinement (:mod:`engine.solvers.lm.search`) end on a fit whose own
quality says it is lost (the rule of :mod:`engine.solvers.lm.lost`), and the fingers' joint
hypotheses it tries. Units: mm and degrees; world = the cameras' frame.

The main failure from rest is neighbouring fingers tangled: each took part of another's
silhouette (a middle finger curled into the ring finger's place, the ring finger half straight
beside it, the little finger abducted to fill the gap). The per-digit finger search cannot undo
that one finger at a time: with the other fingers wrong, even the true shape of one scores worse
than the tangle the LM has settled in. Natural hands curl their fingers together, so the widened
search, within a budget of WIDEN_FACTOR times the LM iterations the normal path used (at least
WIDEN_MIN_ITERS, never past the fit's ``max_iter``), tries in order:

0a. *with a forearm, the hand slid along it* (when the normal path's fit is misplaced: a digit
   far outside a silhouette or the outline unexplained, the lost rule's LOST_FAR_OUTSIDE and
   LOST_UNEXPLAINED; a fit lost only by its fingers' anatomy is a tangle, not a misplaced hand,
   and on such fits the 0a and 0c attempts took budget the polish needed: training seed 3,
   forearm pose 0, finger mean 2.86 -> 4.87 deg): a fist with its arm is found with the orientation
   right but the hand up the arm, its fingers stretched into the fist's place (training seed 7,
   forearm natural poses 4 and 15: 38 and 34 mm along the hand's own axis, the truth's objective
   about half the fit's); the kept fit slid ARM_SLIDES_MM towards the fingers along its fitted
   forearm's axis (the arm stays on the arm's silhouette), the fingers curled alike (every finger
   one of HAND_CURLS, or as they were: 5 objective evaluations), HAND_ITERS LM iterations on
   everything; each slide is then refined like every attempt (about 30 LM iterations a slide);
0b. *the hand turned over*: the kept fit turned 180 deg about each of its own axes (palm for back
   has nearly the same outline), each given the search's short coarse fit; the best of the three
   gets the finger search only if its coarse objective is within TURN_KEEP times the kept fit's
   (a right orientation's turns score several times worse, so this costs about 30 coarse LM
   iterations when it finds nothing);
0d. *the hand turned over about an oblique axis* (a rig without a forearm, the fit misplaced as
   for 0a, and only while the best fit still looks lost after 0b): fists turned over about an
   axis between the hand's own
   (training seeds 7 and 11, the rig's and other hands, natural poses 6 and 15: 87-168 deg off,
   no candidate of the normal search within 46 deg), which no turn of 0b reaches. The kept fit,
   its fingers as they were and as a fist, is turned by every rotation of the search's fixed set
   at least SEARCH_SEPARATION_DEG from it (in the hand's own frame, about the hand's centroid);
   per finger start the FLIP_SCORED best-scored get FLIP_GLOBAL_ITERS coarse iterations on the
   global DOFs, the FLIP_TRY best distinct the search's short fit on everything, and the best of
   those the finger search if within TURN_KEEP of the kept fit. The pose's score alone ranks the
   right orientation anywhere from 1st to 82nd of 140; two global iterations 2nd-29th. Its
   screening's iterations are added to the budget (within ``max_iter``), so that the later
   attempts keep theirs;
0c. *with a forearm and misplaced, the fingers curled alike at the other orientations*: the normal search's
   finger search ran on up to FINGER_CANDIDATES orientations; at each one more than
   SEARCH_SEPARATION_DEG from the kept fit's, the fingers curled alike as in 0a (without the
   slide) and refined. A fist turned over (training seed 5, forearm natural pose 10, 127 deg off)
   had its right orientation searched finger by finger (33 deg wrong: one finger at a time
   cannot close a fist), and the joint hypotheses of step 1 go to the best fit only;
1. *the fingers' joint hypotheses* in the place of the best fit so far (the turn's, when it
   refined to a lower objective: a hand fitted turned over has its fingers wrong too, and the
   hypotheses placed on the normal path's fit could not find them): every combination of HAND_CURLS
   (straight, a third, two thirds, fully curled; DIP about 2/3 PIP) for the four fingers at once,
   abductions 0, is scored (256 objective evaluations without a Jacobian, about the time of 80 LM
   iterations); each of the HAND_TRY best gets a short LM on everything (HAND_ITERS), then the
   per-digit finger search (with its swaps of neighbouring fingers) at the level before full
   resolution;
2. *more orientations*: the finger search (:meth:`GlobalSearch._finger_search`) from the next
   WIDEN_ORIENTATIONS distinct orientations the normal search kept but did not search (several
   starts; a start it never reached gets its short coarse fit first).

Every attempt ends in a refinement to full resolution and is compared by the final objective; the
lowest is kept, or one that no longer looks lost (:meth:`Widening._looks_lost` with the lost
rule's bounds after a widening) at most ACCEPT_MARGIN above a kept fit that does: another person's
hand is off everywhere by a little, and a tangle can score a shade below the right fingers
(training seed 7, organic pose 1: 2.576 against 2.592 per contour point, finger mean 12.1 against
9.7 deg). The widening stops early when the kept fit's final objective passes the final gate
(FINAL_GATE, :func:`engine.solvers.lm.lost.final_gates`), and before step 2 (and between its
orientations) when the kept fit no longer looks lost: the joint hypotheses have then run from it.
Not before: no longer looking lost is not enough after the turn alone (training seed 7, organic
natural pose 20: turned back, 18 deg off and not looking lost, the hypotheses find 3.5). Step 2's
orientations are the budget's largest share on a fit that was right all along (a pinch with its
arm, training seed 5, pose 8: 3 deg, widened for its objective concentrated on a few contour
points, CONCENTRATED_RATIO; each orientation refined to 4-8 times its objective), so one gets the
finger search only when its short coarse fit is within ORIENT_KEEP times the kept fit's objective
at that level.
Otherwise the widening runs every attempt the budget allows, and when the budget runs out the
best finished attempt (or the normal path's fit) is restored.

3. *the polish*: unless the kept fit is less than POLISH_MARGIN above the noise floor, the finger
   search once more from it at the level before full resolution, refined, kept if its final
   objective is lower. A digit hidden in a fist can only be found once its neighbours are right: in
   issue 12's half-fist the first joint hypothesis ends with every digit right but the ring (its
   DIP 40 deg off, the objective 4 times the truth's, yet below the absolute gate of 0.4 used until
   session 7); the polish finds it (the truth's objective, every finger within 1.3 deg).

The widening runs on a fit that looks lost, and on one whose final objective is above the final
gate with its fingers' anatomy suspect (:func:`engine.solvers.lm.lost.suspect`) or with that
objective concentrated on a few contour points (:func:`engine.solvers.lm.lost.concentrated`: a
digit wrong inside the silhouette, which neither sticks out nor leaves an outline unexplained);
any other fit never gets here, so its result is the normal path's, unchanged.
"""

from __future__ import annotations

import itertools

import numpy as np

from ...model.kinematics import forward_nb, pose_points_nb
from ...model.rig import Rig
from ...model.rotations import angle_between_deg, set_root
from ...model.shapes import SEARCH_FIST, apply_shape
from . import config as C
from .lost import concentrated, lost_measures, suspect, verdict
from .search import search_rotations

#: The slides along the forearm (module doc, step 0a): the kept fit moved this far (mm) towards the
#: fingers along its own forearm's axis, its fingers curled alike (one of HAND_CURLS for every
#: finger) or left as they were, whichever scores best. Training seed 7, forearm natural poses 4 and
#: 15 (fists found 38 and 34 mm up the arm): slid 30-45 mm they refine to the hand, 15 mm does not.
ARM_SLIDES_MM = (25.0, 45.0)


_FLIP_ROTATIONS = []


def flip_rotations() -> list:
    """The flip search's rotations (module doc, step 0d): the search's fixed set (SEARCH_DIRECTIONS
    x SEARCH_ROLLS), built once."""
    if not _FLIP_ROTATIONS:
        _FLIP_ROTATIONS.extend(search_rotations(C.SEARCH_DIRECTIONS, C.SEARCH_ROLLS))
    return _FLIP_ROTATIONS


def hand_hypotheses(rig: Rig):
    """The fingers' joint hypotheses (module doc, step 1): (the DOFs they set (k,), the grid
    (h, k)): every combination of HAND_CURLS for every finger (the digits but the thumb, in the
    rig's order; the forearm's DOFs are none) as its (MP, PIP, DIP) flexions, each finger's
    abduction 0. DOFs a rig lacks are left out."""
    hand = rig.hand_dofs  # the forearm's DOFs are no finger
    digits = [
        d
        for d in dict.fromkeys(n.split(".")[0] for k, n in enumerate(rig.dof_names) if hand[k])
        if d not in ("global", "thumb")
    ]
    names = [f"{d}.{j}" for d in digits for j in ("mp.flex", "pip.flex", "dip.flex", "mp.abd")]
    rows = [
        [v for curl in combo for v in (*curl, 0.0)]
        for combo in itertools.product(C.HAND_CURLS, repeat=len(digits))
    ]
    keep = [i for i, n in enumerate(names) if n in rig.dof_names]
    dofs = np.array([rig.dof_names.index(names[i]) for i in keep], np.int64)
    return dofs, np.array(rows).reshape(len(rows), len(names))[:, keep]


class Widening:
    """The widened search of :class:`~engine.solvers.lm.fit.LMFit` (a mixin: generators the fit's
    ``_run`` drives, one LM iteration per ``next()``; module doc).

    Uses the fit's LM track (``_begin_track``, ``_q``, ``_s``, ``converged``, ``iteration``,
    ``max_iter``), the search (``_short_fit``, ``_finger_search``, ``_search_finals``), the
    schedule (``stages``, ``_refine``), the objective (``_pose_cost``, ``_normal_equations``) and
    the gates (``_final_gate``, ``_polish_gate``).
    """

    def _looks_lost(self, cost, q, s, widened=False) -> bool:
        """Does the fit from rest need the widened search: the fit's own lost rule
        (:mod:`engine.solvers.lm.lost`) at (q, s), or a final objective above the final gate
        (FINAL_GATE) with the fingers' anatomy suspect
        (:func:`~engine.solvers.lm.lost.suspect`) or the objective concentrated on a few contour
        points (:func:`~engine.solvers.lm.lost.concentrated`); the hull mode has none of its own
        (its result takes the hull rule). ``widened``: judged as a widened fit's result (the
        lost rule's stricter bounds after a widening, :func:`~engine.solvers.lm.lost.verdict`)."""
        if self.mode != "silhouette":
            return False
        m = lost_measures(self, q, s)
        above = self._final_gate is not None and cost > self._final_gate
        if bool(verdict(m, widened)):
            return True
        return above and (bool(suspect(m)) or concentrated(m, cost / self._n_final))

    def _takes(self, new, best) -> bool:
        """Does the widened search keep attempt ``new`` over ``best`` (both (final objective,
        q, s, converged, looks lost)): a lower objective, or one that no longer looks lost
        within ACCEPT_MARGIN above a best that does (the objective of another person's hand is
        off everywhere by a little: a tangle can score a shade lower than the right fingers,
        training seed 7, organic pose 1: 2.576 against 2.592 per contour point, finger mean
        12.1 against 9.7 deg)."""
        if new[0] < best[0]:
            return True
        return best[4] and not new[4] and new[0] <= (1.0 + C.ACCEPT_MARGIN) * best[0]

    def _within(self, gen):
        """Generator: drive ``gen`` (yielding as it does) until it returns, -> (True, its value),
        or until the iteration count reaches the widening's budget (``_widen_limit``), -> (False,
        None)."""
        while True:
            if self.iteration >= self._widen_limit:
                gen.close()
                return False, None
            try:
                next(gen)
            except StopIteration as stop:
                return True, stop.value
            yield

    def _hand_starts(self, q, stage, s):
        """The HAND_TRY best-scored fingers' hypotheses (module doc, step 1) in ``q``'s place,
        scored at ``stage`` on the finger search's model subset: a list of poses, best first."""
        fst = stage._replace(subset=max(stage.subset, C.FINGER_SUBSET))
        dofs, grid = hand_hypotheses(self.rig)
        scored = []
        for h, values in enumerate(grid):
            q2 = q.copy()
            q2[dofs] = values
            q2 = self.rig.clamp(q2)
            scored.append((self._pose_cost(q2, fst, s), h, q2))
        scored.sort(key=lambda t: (t[0], t[1]))
        return [q2 for _, _, q2 in scored[: C.HAND_TRY]]

    def _hand_search(self, q, stage, s):
        """Generator: one fingers' hypothesis (module doc, step 1): a short LM on everything, then
        the finger search, at ``stage``; returns the pose it ends at."""
        fst = stage._replace(subset=max(stage.subset, C.FINGER_SUBSET))
        held = np.ones(self.P, bool)
        held[self.rig.n_dofs :] = False
        c, q2, _ = yield from self._short_fit(q, fst, free=held, iters=C.HAND_ITERS, s=s)
        c = self._normal_equations(q2, s, stage)[0]
        _, q3 = yield from self._finger_search(q2, c, stage, s=s)
        return q3

    def _orientation_search(self, q, cost, stage, c_kept):
        """Generator: the finger search from one more orientation (module doc, step 2), after
        the short coarse fit if the normal search did not give it one (``cost`` None); returns the
        pose it ends at, or None when that coarse objective is more than ORIENT_KEEP times the
        kept fit's ``c_kept`` at ``stage`` (a wrong orientation: nothing worth refining)."""
        if cost is None:
            cost, q, _ = yield from self._short_fit(q, stage, held_iters=C.SEARCH_GLOBAL_ITERS)
        if cost > C.ORIENT_KEEP * c_kept:
            return None
        _, q2 = yield from self._finger_search(q, cost, stage, gate=self._gate)
        return q2

    def _turn_search(self, q, stage, s):
        """Generator: the kept fit ``q`` turned 180 deg about each of its own axes (a hand turned
        over has nearly the same outline), each given the short coarse fit at ``stage``; the best
        turn gets the finger search if its objective is within TURN_KEEP times the kept fit's at
        ``stage``. Returns the pose it ends at, or None (no turn came near)."""
        c_kept = self._normal_equations(q, s, stage)[0]
        best = None
        for axis in range(3):
            c, q2, _ = yield from self._short_fit(
                self._turned(q, axis), stage, held_iters=C.SEARCH_GLOBAL_ITERS, s=s
            )
            if best is None or c < best[0]:
                best = (c, q2)
        if best[0] > C.TURN_KEEP * c_kept:
            return None
        _, q3 = yield from self._finger_search(best[1], best[0], stage, s=s, gate=self._gate)
        return q3

    def _flip_search(self, q, stage, s):
        """Generator: the kept fit ``q`` turned by every rotation of the search's fixed set at
        least SEARCH_SEPARATION_DEG from it, with its own fingers and with a fist's (module doc,
        step 0d; FLIP_SCORED, FLIP_GLOBAL_ITERS, FLIP_TRY); the best gets the finger search if its
        coarse objective is within TURN_KEEP times the kept fit's at ``stage``. Adds its screening's
        iterations to the widening's budget. Returns the pose it ends at, or None."""
        n_try = 2 * C.FLIP_SCORED * C.FLIP_GLOBAL_ITERS + C.FLIP_TRY * C.SEARCH_ALL_ITERS
        self._widen_extra += n_try  # the budget's growth (the widening's tests read it)
        self._widen_limit = min(self._widen_limit + n_try, self.max_iter - 1)
        c_kept = self._normal_equations(q, s, stage)[0]
        rots = [A for A in flip_rotations() if angle_between_deg(np.eye(3), A) >= C.SEARCH_SEPARATION_DEG]
        fist = self.rig.clamp(apply_shape(self.rig, q, SEARCH_FIST))
        screened = []
        for qf in (q, fist):
            R0 = forward_nb(self.rig, qf, self.base)[0, :3, :3]
            scored = []
            for A in rots:  # A in the hand's own frame: the world turn R0 A R0^T
                q2 = self._rotated(qf, R0 @ A @ R0.T)
                scored.append((self._pose_cost(q2, stage, s), len(scored), q2))
            scored.sort(key=lambda t: (t[0], t[1]))
            for _, _, q2 in scored[: C.FLIP_SCORED]:
                c, q3, _ = yield from self._short_fit(q2, stage, held_iters=C.FLIP_GLOBAL_ITERS, iters=0, s=s)
                screened.append((c, len(screened), q3))
        screened.sort(key=lambda t: (t[0], t[1]))
        tries = []
        for _, q2 in self._distinct(screened, C.FLIP_TRY, []):
            c, q3, _ = yield from self._short_fit(q2, stage, iters=C.SEARCH_ALL_ITERS, s=s)
            tries.append((c, len(tries), q3))
        tries.sort(key=lambda t: (t[0], t[1]))
        self._flip_pool = [(c, q3) for c, _, q3 in tries if c <= C.TURN_KEEP * c_kept]
        return (yield from self._flip_next(0, stage, s))

    def _flip_next(self, i, stage, s):
        """Generator: the finger search from the flip search's ``i``-th best try (FLIP_REFINE: the
        refined objective ranks turned hands that the coarse one cannot; training seed 5, the
        organic hand without its arm, pose 15: the try 18 deg from the truth scored 4 % above one
        119 deg off); returns the pose it ends at, or None (no such try, or the fit no longer looks
        lost)."""
        pool = getattr(self, "_flip_pool", [])
        if i >= len(pool) or (i and not self._widen_best[4]):
            return None
        _, q4 = yield from self._finger_search(pool[i][1], pool[i][0], stage, s=s, gate=self._gate)
        return q4

    def _polish(self, k):
        """Generator: the finger search at stage ``k`` from the track's pose, refined from there;
        returns the final objective (the track holds the polished fit)."""
        st = self.stages[k]
        q, s = self._q.copy(), self._s
        c0 = self._normal_equations(q, s, st)[0]
        _, q2 = yield from self._finger_search(q, c0, st, s=s)
        self._begin_track(q2, s)
        return (yield from self._refine(k))

    def _arm_axis(self, q):
        """The unit direction (wrist towards elbow) of the fitted forearm at ``q``: from its
        link's origin to its vertices' centroid; None for a rig without a forearm."""
        if not self.rig.has_forearm:
            return None
        arm_k = np.flatnonzero(~self.rig.hand_dofs)
        link = int(self.rig.dof_link[arm_k[0]])
        frames = forward_nb(self.rig, q, self.base)
        on = self._vlink == link
        v = pose_points_nb(frames, self.surface.local[on], self._vlink[on])
        d = v.mean(axis=0) - frames[link, :3, 3]
        n = float(np.linalg.norm(d))
        return d / n if n > 1e-9 else None

    def _slide_start(self, q, axis, mm, stage, s):
        """Generator: ``q`` moved ``mm`` towards the fingers along ``axis`` (its forearm's),
        the fingers' curls (every finger alike, HAND_CURLS, or as they were) scored at ``stage``
        on the finger search's model subset, the best given HAND_ITERS LM iterations on
        everything; returns the pose it ends at (module doc, steps 0a and 0c: ``mm`` 0)."""
        qs = q
        if mm:
            frames = forward_nb(self.rig, q, self.base)
            M = frames[0].copy()
            M[:3, 3] -= mm * axis
            qs = set_root(self.rig, q, self.base, M, self._root_parent_inv)
        fst = stage._replace(subset=max(stage.subset, C.FINGER_SUBSET))
        held = np.ones(self.P, bool)
        held[self.rig.n_dofs :] = False
        q2 = self._curled_alike(qs, stage, s)
        _, q3, _ = yield from self._short_fit(q2, fst, free=held, iters=C.HAND_ITERS, s=s)
        return q3

    def _curled_alike(self, q, stage, s):
        """``q`` with its fingers as they were or all curled alike (one of HAND_CURLS for every
        finger), whichever scores best at ``stage`` on the finger search's model subset."""
        fst = stage._replace(subset=max(stage.subset, C.FINGER_SUBSET))
        dofs, grid = hand_hypotheses(self.rig)
        n = len(C.HAND_CURLS)  # the grid is HAND_CURLS ** fingers in product order: the rows
        step = (len(grid) - 1) // (n - 1)  # of one curl for every finger are h * (1 + n + n^2 ..)
        alike = [q]  # the fingers as they were, then each curl for all of them
        for h in range(n):
            q2 = q.copy()
            q2[dofs] = grid[h * step]
            alike.append(self.rig.clamp(q2))
        return min((self._pose_cost(q2, fst, s), h, q2) for h, q2 in enumerate(alike))[2]

    def _attempts(self):
        """The widened search's attempts in order: (generator returning a start pose, the stage
        of the schedule its refinement starts from, whether it is one of step 2's orientations)."""
        k = max(len(self.stages) - 2, 0)
        st, s, kept = self.stages[k], self._s, self._q.copy()  # each attempt moves the track
        # with a forearm, and the normal path's fit misplaced (a digit far outside a silhouette or
        # the outline unexplained, not only the fingers' anatomy): a fist found up its arm
        m = lost_measures(self, kept, s)
        misplaced = m["far_outside"] > C.LOST_FAR_OUTSIDE or m["unexplained"] > C.LOST_UNEXPLAINED
        axis = self._arm_axis(kept) if misplaced else None
        if axis is not None:
            for mm in ARM_SLIDES_MM:
                yield self._slide_start(kept, axis, mm, st, s), k, False
        yield self._turn_search(kept, self._search_stage, s), 0, False
        # still lost and misplaced, without a forearm: turned over obliquely (a fit lost only for
        # its fingers' anatomy, the demo's among them, skips it: 280 iterations that found nothing)
        if not self.rig.has_forearm and misplaced and self._widen_best[4]:
            yield self._flip_search(kept, self._search_stage, s), 0, False
            for i in range(1, C.FLIP_REFINE):  # the next tries, while the fit still looks lost
                yield self._flip_next(i, self._search_stage, s), 0, False
        if axis is not None:  # ... or turned: the fingers curled alike at every other
            R_kept = forward_nb(self.rig, kept, self.base)[0, :3, :3]  # orientation the normal
            for q in getattr(self, "_search_fingered", []):  # search's finger search ran on
                Rq = forward_nb(self.rig, q, self.base)[0, :3, :3]
                if angle_between_deg(R_kept, Rq) >= C.SEARCH_SEPARATION_DEG:
                    yield self._slide_start(q, None, 0.0, st, s), k, False
        # the joint hypotheses in the place of the best fit so far: the turn may have righted the
        # orientation (a hand turned over, fingers wrong: seed 7 organic pose 20)
        at, s_at = self._widen_best[1].copy(), self._widen_best[2]
        for q in self._hand_starts(at, st, s_at):
            yield self._hand_search(q, st, s_at), k, False
        # the normal search's short fits by objective, then the kept starts it never reached
        pool = [(c, q) for c, _, q in sorted(self._search_finals, key=lambda t: (t[0], t[1]))]
        pool += [(None, q) for _, _, _, q in self._candidates[self._search_reached :]]
        tried = list(self._search_tried)
        c_kept = self._normal_equations(kept, s, self._search_stage)[0]
        n = 0
        for c, q in pool:
            if n >= C.WIDEN_ORIENTATIONS:
                break
            Rq = forward_nb(self.rig, q, self.base)[0, :3, :3]
            if any(angle_between_deg(Rk, Rq) < C.SEARCH_SEPARATION_DEG for Rk in tried):
                continue
            tried.append(Rq)
            n += 1
            yield self._orientation_search(q, c, self._search_stage, c_kept), 0, True

    def _widen(self, cost):
        """Generator: the widened search (module doc) from the normal path's refined fit, whose
        final objective is ``cost``. Leaves the best fit found on the track."""
        used = self.iteration
        self._widen_limit = min(used + max(C.WIDEN_MIN_ITERS, int(C.WIDEN_FACTOR * used)), self.max_iter - 1)
        self._widen_extra = 0  # iterations the flip search added to that budget
        best = (cost, self._q.copy(), self._s, self.converged, True)  # it looked lost
        self.widened = True
        self._widen_best = best  # what the attempts that start from the best so far read
        self._widen_from = (used, cost, best[1].copy())  # the normal path's end (tests, benchmarks)
        for start, k, further in self._attempts():
            if further and not best[4]:
                break  # the joint hypotheses ran from a fit that no longer looks lost: found
            ok, q = yield from self._within(start)
            if not ok:
                break
            if q is None:  # an attempt that found nothing worth refining (no turn came near)
                continue
            self._begin_track(q, best[2])
            ok, c = yield from self._within(self._refine(k))
            if not ok:
                break
            new = (c, self._q.copy(), self._s, self.converged)
            new += (self._looks_lost(c, new[1], new[2], widened=True),)
            if self._takes(new, best):
                best = self._widen_best = new
            if self._final_gate is not None and best[0] <= self._final_gate:
                break  # found: the final objective of a hand that fits (the final gate)
        # the polish: the kept fit's fingers searched once more one level below full resolution,
        # the others now right (a digit hidden in a fist, wrong by less than the gate sees); not
        # for a fit already near the noise floor (POLISH_MARGIN: the hand found)
        polish = self._polish_gate is None or best[0] > self._polish_gate
        if polish:
            k = max(len(self.stages) - 2, 0)
            self._begin_track(best[1], best[2])
            ok, c = yield from self._within(self._polish(k))
            if ok and c < best[0]:
                best = (c, self._q.copy(), self._s, self.converged, False)
        self._begin_track(best[1], best[2])
        self.converged = best[3]
        return best[0]
