"""Shape slack of the LM fit (engine/solvers/lm): a few bounded segment lengths and thicknesses
free in the fit's last stage, under a prior, never reported as pose.

Owns :class:`ShapeSlack` (the model's slack parameters of one rig: their per-vertex
displacements) and :class:`SlackStage` (the mixin of :class:`~engine.solvers.lm.fit.LMFit` that
poses the model with them and runs the joint pose-and-slack LM stage). Units: mm, degrees,
unitless factors; world = the cameras' frame.

Why. With the default rig and only the right hand length, a person's segments are up to 10 %
longer or shorter than the rig's and their links 15 % thicker or thinner. A rigid model explains a
short phalanx by bending the joint before it: on training seed 3's proportions subjects, fitted
from the true pose, the MP error went with the metacarpal's length (-44 deg per unit factor), the
PIP's with the proximal phalanx's (-28) and the DIP's with the middle and distal ones' (-46, -28);
an open little finger whose distal phalanx is 12 % short came out 31 deg bent at the DIP. Given
a little freedom in the lengths the fit can shorten the phalanx instead.

The slack parameters (:data:`SLACK_BOUNDS`): per digit link (each digit's metacarpal and
phalanges, 19) ``f - 1`` of its length factor, per digit (5) ``g - 1`` of its thickness factor,
as :mod:`engine.shape.model` reshapes a rig: a length factor ``f`` scales the link's span (its
straight part; the caps move with its ends) and moves its children's joints along it; a thickness
factor ``g`` scales both capsule radii. Each is linear in the vertex positions of the link's
frame, so the posed vertices are ``v(q) + sum_p t_p d_p(q)`` (the combination of a length and a
thickness change of the same link, second order, is left out), their derivatives in the slack are
exact and rotate with the links, and the kinematic derivatives (the joints' pivots move with the
lengths) stay the kernels'. The normals are left as the rigid model's.

How. The residual rows are the kernels' own (:func:`~.kernels_objective.silhouette_rows`); a row's
derivative in its vertex's position is read from its root translation columns (the root's
parent axes are orthonormal), and its slack columns are that derivative times the vertex's
displacement directions. A fit's slack starts at 0, after the schedule (and the widened search)
has converged with the rigid model, and runs :data:`SLACK_ITERS` LM iterations at full resolution
jointly with the pose, under the prior :data:`W_SLACK` (mm^2 of objective per unit factor^2);
:data:`SLACK_ITERS_REST` after a search whose rigid fit ends above the final gate (another hand
than the rig's: the rigid fit from rest has bent joints to make up for the shape, further from the
slack's optimum than a tracking start near the truth; training seed 5, 21 poses each, from rest:
organic finger median 2.55 -> 2.07 deg, proportions 1.95 -> 1.21 on 10, the rig's own hand
unchanged). After a widened search these iterations come on top of ``max_iter`` (``_reserving``).

Tracking (``slack_start``): a tracked sequence shows one person, so the tracker
(:mod:`engine.tracking.sequence`) carries the last frame's slack into the next fit. That fit poses
the model with it from its first iteration (the rigid schedule fits the pose with the carried
shape held) and then refines it jointly with the pose in :data:`CARRIED_ITERS` accepted LM
iteration(s) (at most :data:`CARRIED_TRIES` trials, each rejected one a cost evaluation alone),
under the same prior: the same objective as the stage from 0, warm-started, so over the frames
the carry follows what the full stage would find. The last trial point of either stage is
evaluated without its Jacobian (only its cost decides), which leaves the stage from 0 bit for bit
as it was. A fit that searches (from rest) ignores a carried slack.
"""

from __future__ import annotations

import weakref

import numpy as np

from ...errors import FitError
from ...model.kinematics import forward_nb, pose_points_nb
from ...model.surface import DIGITS
from . import config as C
from .kernels_fit import solve_spd
from .kernels_slack import dense_pose_columns, frame_moves, root_gradient, shift_frames, slack_columns

#: Bounds of the slack (factor - 1): lengths and thickness, the generated subjects' ranges.
SLACK_BOUNDS = {"length": 0.12, "thickness": 0.15}
#: Prior of the slack, mm^2 of objective per unit factor^2 (module doc).
W_SLACK = {"length": 2000.0, "thickness": 2000.0}
#: Joint pose-and-slack LM iterations after the schedule (full resolution); SLACK_ITERS_REST for
#: a fit from rest (it searched: its rigid fit ends further from the slack's optimum).
SLACK_ITERS = 6
SLACK_ITERS_REST = 12
#: The same from a carried slack (``slack_start``: the tracker's, engine.tracking.sequence):
#: accepted iterations, and the trials they may take (a rejected trial costs a cost evaluation).
CARRIED_ITERS, CARRIED_TRIES = 1, 3


class ShapeSlack:
    """The slack parameters of one rig and surface (module doc), and their displacements.

    Attributes
    ----------
    n : int
        Slack parameters: the digit links' lengths, then the digits' thicknesses.
    names : tuple of str
        ``length.<link>`` and ``thickness.<digit>``.
    lo, hi : (n,) float64 ; prior : (n,) float64
    """

    def __init__(self, rig, surface):
        links = [
            i
            for i, nm in enumerate(rig.link_names)
            if rig.parents[i] >= 0 and not rig.arm[i] and nm.split(".")[0] in DIGITS
        ]
        digits = [d for d in DIGITS if any(rig.link_names[i].split(".")[0] == d for i in links)]
        self.n_len = len(links)
        self.n = self.n_len + len(digits)
        self.names = (
            *(f"length.{rig.link_names[i]}" for i in links),
            *(f"thickness.{d}" for d in digits),
        )
        kinds = ["length"] * self.n_len + ["thickness"] * len(digits)
        self.hi = np.array([SLACK_BOUNDS[k] for k in kinds])
        self.lo = -self.hi
        self.prior = np.array([W_SLACK[k] for k in kinds])
        nl = rig.n_links
        self.len_param = np.full(nl, -1, np.int64)  # link -> its length parameter
        self.len_param[links] = np.arange(self.n_len)
        self.th_param = np.full(nl, -1, np.int64)  # link -> its digit's thickness parameter
        for i in links:
            self.th_param[i] = self.n_len + digits.index(rig.link_names[i].split(".")[0])
        self.parents = np.ascontiguousarray(rig.parents, np.int64)
        self._local = None  # (key, surface_local, result) of the last local()
        # a link's head in its parent's frame: a length factor of the parent scales it
        self.offset = np.array([rig.rest_rel[i][:3, 3] for i in range(nl)])
        # per vertex, in its link's frame: the displacement per unit length / thickness factor
        loc = np.asarray(surface.local, np.float64)
        L = np.asarray(surface.link)
        a, b = rig.span[L, 0], rig.span[L, 1]
        yc = np.clip(loc[:, 1], a, b)
        self.v_len = np.zeros_like(loc)
        self.v_len[:, 1] = yc
        self.v_th = loc.copy()
        self.v_th[:, 1] = loc[:, 1] - yc
        self.v_lp = self.len_param[L]
        self.v_tp = self.th_param[L]
        self.v_len[self.v_lp < 0] = 0.0
        self.v_th[self.v_tp < 0] = 0.0
        # the length parameters each link's frame depends on: (link, ancestor's parameter, the
        # child of that ancestor on the way down)
        self.chain = []
        for i in range(nl):
            out, c, p = [], i, self.parents[i]
            while p >= 0:
                if self.len_param[p] >= 0:
                    out.append((int(self.len_param[p]), c, p))
                c, p = p, self.parents[p]
            self.chain.append(out)
        flat = np.array([(L, k, c, p) for L, ch in enumerate(self.chain) for k, c, p in ch], np.int64)
        self._ch = tuple(np.ascontiguousarray(a) for a in flat.reshape(-1, 4).T)  # the kernels' chains

    def local(self, surface_local, theta):
        """The vertices in their links' frames with the slack ``theta`` (n,) applied. The last
        result is kept (a stage poses the model several times at one slack): the same array
        for the same ``surface_local`` object and ``theta`` values; treat it as read-only."""
        key = (id(surface_local), np.asarray(theta, np.float64).tobytes())
        last = self._local
        if last is not None and last[0] == key and last[1] is surface_local:
            return last[2]
        t = np.append(theta, 0.0)  # index -1: no parameter
        out = surface_local + t[self.v_lp, None] * self.v_len + t[self.v_tp, None] * self.v_th
        self._local = (key, surface_local, out)
        return out

    def shift(self, frames, theta):
        """The link frames (n_links, 4, 4) with every joint moved by its ancestors' lengths."""
        frames = np.ascontiguousarray(frames, np.float64)
        out = np.empty_like(frames)
        shift_frames(frames, self.parents, self.len_param, self.offset, np.asarray(theta, np.float64), out)
        return out

    def columns(self, frames, vidx, vlink, grad):
        """Slack columns (m, n) of rows whose vertex ``vidx`` (m,) on link ``vlink`` (m,) has the
        position derivative ``grad`` (m, 3) (world), at the posed (shifted) ``frames``."""
        frames = np.ascontiguousarray(frames)
        T = np.empty((len(frames), self.n, 3))  # per link: how its frame moves per parameter
        frame_moves(frames, *self._ch, self.offset, T)
        Js = np.empty((len(vidx), self.n))
        slack_columns(
            frames,
            np.ascontiguousarray(vidx, np.int64),
            np.ascontiguousarray(vlink, np.int64),
            np.ascontiguousarray(grad, np.float64),
            T,
            self.v_lp,
            self.v_tp,
            self.v_len,
            self.v_th,
            Js,
        )
        return Js


_SLACK_CACHE = weakref.WeakKeyDictionary()


def shape_slack(rig, surface) -> ShapeSlack:
    """The :class:`ShapeSlack` of (rig, surface), built once per surface object and rig (a
    tracker makes a fit a frame; building it took about a millisecond). Its arrays are never
    written after it is built."""
    per = _SLACK_CACHE.setdefault(surface, {})
    key = id(rig)
    hit = per.get(key)
    if hit is None or hit[0] is not rig:
        hit = per[key] = (rig, ShapeSlack(rig, surface))
    return hit[1]


class SlackStage:
    """The joint pose-and-slack stage of :class:`~engine.solvers.lm.fit.LMFit` (a mixin placed
    before :class:`~engine.solvers.lm.objective.Objective`; module doc). The fit's ``slack`` (bool)
    turns it on; ``_theta`` is the current slack (None: the rigid model)."""

    _theta = None
    _slack_start = None
    slack_theta = None  # the slack stage's final factors - 1 (None before it ran)

    def _slack_begin(self, start):
        """Take the tracker's carried slack ``start`` ((n,) factors - 1, or None: the stage from 0).
        A carried slack poses the model from the first iteration (the rigid schedule fits the
        pose with it held), then :data:`CARRIED_ITERS` joint iterations refine it; ignored by a
        fit that searches (from rest) or has no slack stage."""
        if start is None or not self.slack or self.mode != "silhouette" or self.searching:
            return
        m = self._slack_model()
        t = np.asarray(start, np.float64)
        if t.shape != (m.n,) or not np.isfinite(t).all():
            raise FitError(f"slack_start must be {m.n} finite numbers (the slack's factors - 1)")
        self._slack_start = self._theta = np.clip(t, m.lo, m.hi)

    def _slack_model(self) -> ShapeSlack:
        m = self.__dict__.get("_slack_m")
        if m is None:
            m = self._slack_m = shape_slack(self.rig, self.surface)
        return m

    def use_model(self, rig, surface):
        """:meth:`Objective.use_model`, with the slack reset (its displacements are the old model's)."""
        super().use_model(rig, surface)
        self.__dict__.pop("_slack_m", None)
        self._theta = None

    def _vertices(self, q, s):
        if self._theta is None:
            return super()._vertices(q, s)
        return self._posed(q, s)[1]

    def _posed(self, q, s):
        if self._theta is None:
            return super()._posed(q, s)
        m = self._slack_model()
        frames = m.shift(forward_nb(self.rig, q, self.base), self._theta)
        verts = pose_points_nb(frames, m.local(self.surface.local, self._theta), self._vlink)
        rot = frames.copy()
        rot[:, :3, 3] = 0.0
        return frames, verts, pose_points_nb(rot, self._nloc, self._vlink)

    def _slack_normal_equations(self, q, theta, stage):
        """(cost, A (P + n, P + n), b) of the pose and the slack at (q, theta), with the prior."""
        m = self._slack_model()
        self._theta = theta
        frames, _ = self._rows_at(q, 1.0, stage)  # the first: often the rigid schedule's rows
        JtJ, g, cost = self._reduce_rows(stage)
        P, n = self.P, m.n
        A = np.zeros((P + n, P + n))
        b = np.zeros(P + n)
        A[:P, :P], b[:P], c = JtJ.sum(axis=0), g.sum(axis=0), float(cost.sum())
        vidx = self._slack_vertex_index(frames, stage)
        R = self._rows
        sel = [(cam, int(R["n"][cam])) for cam in range(len(R["n"])) if R["n"][cam] > 0]
        if sel:
            r = np.concatenate([R["r"][cam, :k] for cam, k in sel])
            kind = np.concatenate([R["k"][cam, :k] for cam, k in sel])
            cols = np.concatenate([R["cols"][cam, :k] for cam, k in sel])
            J = np.concatenate([R["J"][cam, :k] for cam, k in sel])
            ids = np.concatenate([R["id"][cam, :k] for cam, k in sel])
            v = vidx[np.where(kind == 0, ids, ids % len(vidx))]
            grad = np.empty((len(r), 3))  # d r / d vertex, from the root translation columns
            root_gradient(cols, J, self._root_loc, np.ascontiguousarray(self._root_loc_axes), grad)
            Js = m.columns(frames, v, self._vlink[v], grad)
            u = r * r
            cp2, c2 = float(stage.cauchy_push) ** 2, float(stage.cauchy) ** 2
            w_push = 1.0 / (1.0 + u / cp2) if cp2 > 0 else np.ones_like(u)
            w = np.where(kind == 0, w_push, C.W_PULL / (1.0 + u / c2))
            wJs = w[:, None] * Js
            A[P:, P:] += Js.T @ wJs
            b[P:] += wJs.T @ r
            # the cross block: the rows' sparse pose columns (unique within a row) against their
            # slack columns
            Jq = np.empty((len(r), P + 1))
            dense_pose_columns(cols, J, P, Jq)
            A[:P, P:] = Jq[:, :P].T @ wJs
        A[P:, :P] = A[:P, P:].T
        pr, pj = self._prior_terms(q)
        if len(pr):
            A[:P, :P] += pj.T @ pj
            b[:P] += pj.T @ pr
            c += 0.5 * float(pr @ pr)
        A[P:, P:] += np.diag(m.prior)
        b[P:] += m.prior * theta
        c += 0.5 * float(m.prior @ (theta * theta))
        return c, A, b

    def _slack_cost(self, q, theta, stage):
        """The objective of :meth:`_slack_normal_equations` at (q, theta), without the Jacobian."""
        self._theta = theta
        c = self._normal_equations(q, 1.0, stage, jacobian=False)[0]
        return c + 0.5 * float(self._slack_model().prior @ (theta * theta))

    def _slack_vertex_index(self, frames, stage):
        """The surface vertex of each of the kernel's vertices (the objective's ``_rows_at``: the
        stage's model subset, then the arm beyond the hull's cut left out)."""
        idx = np.arange(self.surface.n_vertices)[:: max(1, int(stage.subset))]
        beyond = self._arm_beyond(frames, self._slack_verts(frames))
        if beyond is not None:
            beyond = beyond[:: max(1, int(stage.subset))]
            if beyond.any():
                idx = idx[~beyond]
        return idx

    def _slack_verts(self, frames):
        m = self._slack_model()
        return pose_points_nb(frames, m.local(self.surface.local, self._theta), self._vlink)

    def _slack_reserve(self) -> int:
        """LM iterations the slack stage from 0 will take at the end of the fit (0 without it)."""
        on = self.slack and self.mode == "silhouette" and bool(self.stages)
        return self._slack_iters() if on and self._slack_start is None else (CARRIED_TRIES if on else 0)

    def _slack_iters(self, cost=None) -> int:
        """The stage from 0's iterations: SLACK_ITERS_REST after a search (a fit from rest has the
        final gate, :func:`engine.solvers.lm.lost.final_gates`) whose rigid fit's objective
        ``cost`` is above that gate (another hand than the rig's; None: assume so), else
        SLACK_ITERS (the rig's own hand, whose slack has only the masks' noise to fit)."""
        gate = getattr(self, "_final_gate", None)
        if gate is None or (cost is not None and cost <= gate):
            return SLACK_ITERS
        return SLACK_ITERS_REST

    def _reserving(self, gen):
        """Generator: drive ``gen`` (the widened search, which runs until ``max_iter - 1``), then
        raise the fit's ``max_iter`` by the slack stage's iterations (:meth:`_slack_reserve`), so
        that a fit whose widening used its whole budget still ends with the whole slack stage
        (before, it got 1 of its 6 iterations and the result was the rigid fit). The widening
        keeps its budget: cutting the reserve out of it instead lost issue 12's half-fist in
        Blender, whose ring and little fingers the widening finds in its last iterations.
        Returns what ``gen`` returns."""
        out = yield from gen
        self.max_iter += self._slack_reserve()
        return out

    def _slack_stage(self, iters=None):
        """Generator: the joint pose-and-slack LM (module doc) from the current pose and the
        carried slack (``_slack_start``) or 0, for ``iters`` iterations (default
        :data:`CARRIED_ITERS` or :data:`SLACK_ITERS`)."""
        carried = self._slack_start is not None
        m = self._slack_model()
        stage = self.stages[-1]
        theta = self._slack_start.copy() if carried else np.zeros(m.n)
        q = self._q.copy()
        P = self.P
        lo = np.concatenate([self._lo, m.lo])
        hi = np.concatenate([self._hi, m.hi])
        bounded = np.concatenate([self._bounded, np.ones(m.n, bool)])
        cur = self._slack_normal_equations(q, theta, stage)
        if iters is None:
            iters = CARRIED_ITERS if carried else self._slack_iters(cur[0])
        iters = int(iters)
        lam = C.LAMBDA_START
        it = tries = 0  # accepted (carried) or all (from 0) iterations; trials
        while it < iters and tries < (CARRIED_TRIES if carried else iters):
            yield
            tries += 1
            it += 0 if carried else 1
            cost, A, b = cur
            x = np.concatenate([q, theta])
            free = ~(bounded & (((x <= lo + 1e-9) & (b > 0)) | ((x >= hi - 1e-9) & (b < 0))))
            idx = np.flatnonzero(free)
            Af = A[np.ix_(idx, idx)]
            d = np.diag(Af).copy()
            floor = 1e-9 * max(float(d.max()), 1e-12)
            step = np.zeros(len(idx))
            M = np.ascontiguousarray(Af + np.diag(lam * (d + floor) + floor))
            if not solve_spd(M, np.ascontiguousarray(-b[idx]), step):
                lam *= C.LAMBDA_UP_SINGULAR
                continue
            delta = np.zeros(P + m.n)
            delta[idx] = step
            q2, _ = self.apply_step(q, 1.0, delta[:P])
            t2 = np.clip(theta + delta[P:], m.lo, m.hi)
            last = it + (1 if carried else 0) >= iters  # the last (accepted) iteration
            self._rows_protect = self._rows_key_of(q, 1.0, stage, theta)  # (Objective._rows_at)
            if last:  # its trial point needs its cost alone
                new = (self._slack_cost(q2, t2, stage), None, None)
            else:
                new = self._slack_normal_equations(q2, t2, stage)
            self.iteration += 1
            if new[0] <= cost:
                it += 1 if carried else 0
                moved = float(np.abs(q2 - q).max())
                rel = (cost - new[0]) / max(cost, 1e-12)
                q, theta, cur = q2, t2, new
                lam = max(lam / C.LAMBDA_DOWN, C.LAMBDA_MIN)
                if rel <= C.STOP_REL and moved < C.STOP_STEP:
                    break
            else:
                lam *= C.LAMBDA_UP
                if lam > C.MAX_LAMBDA:
                    break
        self._theta = theta
        self._q = q
        self._cur = None
        self.slack_values = dict(zip(m.names, (1.0 + theta).tolist()))
        self.slack_theta = theta.copy()
