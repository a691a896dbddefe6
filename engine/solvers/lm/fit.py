"""The two-sided Levenberg-Marquardt fit (solver ``"lm"``): all DOFs jointly, analytic Jacobians.

Owns :class:`LMFit` (a steppable job like :class:`engine.solvers.torque.TorqueFit`: its
``__init__``, the LM iteration, the schedule and the steppable interface) and :class:`LMResult`.
The objective is :mod:`engine.solvers.lm.objective` (why it is two-sided, push and pull), the
initialisation from rest :mod:`engine.solvers.lm.search`, the fit's own lost rule (its result's
``lost``) :mod:`engine.solvers.lm.lost`, the widened search of a fit from rest that looks lost
:mod:`engine.solvers.lm.widen`, the data preparation :mod:`engine.solvers.lm.prepare`, every
default :mod:`engine.solvers.lm.config`. Units: mm,
degrees; world = the cameras' frame; images in the OpenCV convention (see :mod:`engine.cameras`).

The solver: Levenberg-Marquardt with Marquardt's diagonal scaling over all 31 DOFs at once
(optionally 32 with the hand scale), the root rotation parametrised by world-frame increments
(no gimbal lock; written back as the rig's XYZ Euler angles), joint limits as bounds (projected
steps with an active set: a DOF on a bound whose gradient points outwards is held), IRLS for the
Cauchy kernel, coarse-to-fine over an image pyramid (1/4, 1/2, full resolution: wide basin first,
precision last, with the Cauchy scale shrinking from level to level). Optional priors: DIP close to
2/3 of PIP (``dip_prior``) and the previous frame (``prior_pose``, ``prior_weight``).

Hand size (``estimate_scale=True``): one extra parameter scales every bone length, position and
radius about the wrist, which is exactly the rig loaded with ``hand_length_mm = scale *
rig.hand_length_mm`` when the root link's head is the rig origin (it is for hand31); its column
is ``d v / d s = (v - wrist) / s``. The result carries ``hand_length_mm``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...errors import FitError, HandHullError
from ...model.contact import FingerCapsules
from ...model.kinematics import forward_nb, pose_points_nb
from ...model.rig import KIND_LOCATION, Rig
from ...model.surface import build_surface, hand_vertices
from ...voxels.contain import contains_serial
from ..base import check_fit_inputs, check_frame_overlap, hull_lost, joint_sets
from . import config as C
from .config import Stage, silhouette_stage
from .kernels_fit import solve_spd
from .lost import final_gates, lost_measures, verdict
from .objective import Objective
from .prepare import hull_surface_points, model_arrays, prepare_silhouettes
from .result import LMResult
from .search import GlobalSearch, digit_pairs, digit_shapes
from .setup import hull_extent, inverse_transform, per_rig, row_buffers
from .slack import SlackStage
from .widen import Widening


class LMFit(SlackStage, Objective, GlobalSearch, Widening):
    """Steppable two-sided LM fit: ``while fit.step(): ...`` then ``fit.result()``.

    Parameters
    ----------
    hull : Hull
        The carved voxel model (initialisation; the objective too when no masks are given).
    rig : Rig
    init : (d,) float64, optional
        Start pose (degrees / mm). None or the rest pose with ``search="auto"``: global search.
    surface : Surface, optional
    base : (4, 4) float64, optional
        The rig frame in the world, mm.
    masks : list of (h, w) arrays, optional
        Silhouettes, one per camera (with ``cameras``): the silhouette objective.
    cameras : list of Camera, optional
    search : {"auto", "always", "never"}
        Global-pose search from the hull (module doc); "auto" searches from the rest pose only.
    estimate_scale : bool
        Also estimate the hand size (one global scale of the rig).
    dip_prior : float
        Weight (mm^2 per deg^2) of ``dip - 2/3 pip`` per finger; 0 disables it.
    prior_pose : (d,) float64, optional ; prior_weight : float
        Tracking prior: ``prior_weight * (q - prior_pose)^2`` (mm^2 per deg^2 or per mm^2) on every
        DOF but the root rotation.
    contact_weight : float
        Weight (per mm of overlap beyond CONTACT_FREE_MM) of the fingers' interpenetration rows
        (:mod:`engine.model.contact`; default W_CONTACT); 0 disables them.
    coupling_weight : float
        Weight (mm per deg) of the anatomical coupling of neighbouring fingers' MP flexion beyond
        COUPLING_FREE_DEG apart (COUPLING_PAIRS), and of a finger's MP abduction beyond what its
        MP flexion leaves (ABD_FLEXED_DEG at ABD_LOCK_FLEX_DEG; default W_COUPLING); 0 disables both.
    max_iter : int
        Cap on LM iterations in all (search and stages; a widened fit's slack stage on top).
    pyramid : tuple of int
        Pyramid factors of the silhouette mode, coarse to fine, ending in 1 (default PYRAMID).
    tracking_iters, rest_iters : dict, optional
        LM iterations per pyramid factor with an init pose / from the rest pose (defaults
        ITERS_TRACK, ITERS_REST); a factor not named gets none.
    history : bool
        The result's ``history`` holds every recorded iterate, each tested against the hull (the
        paper's plots, Table 1); False keeps the final state alone (a tracker reads nothing else,
        and the test of every iterate costs more than a tracking frame's LM step).
    prepared : dict, optional
        The silhouette pyramid's cache for these masks and cameras
        (:func:`~engine.solvers.lm.prepare.prepare_silhouettes`' ``cache``): a frame's fits share
        one, so a re-fit of the frame prepares only the levels the earlier fits did not.
    slack : bool
        Free a few bounded segment lengths and thicknesses in a last joint stage (the shape slack,
        :mod:`engine.solvers.lm.slack`; silhouettes only, not with ``estimate_scale``).
    slack_start : (n,) float64, optional
        A tracker's carried slack (a result's ``slack``), refined briefly (``_slack_begin``).
    """

    solver = "lm"

    def __init__(
        self,
        hull,
        rig: Rig,
        init=None,
        surface=None,
        base=None,
        masks=None,
        cameras=None,
        search="auto",
        estimate_scale=False,
        dip_prior=C.W_DIP,
        prior_pose=None,
        prior_weight=0.0,
        contact_weight=C.W_CONTACT,
        coupling_weight=C.W_COUPLING,
        max_iter=1500,
        pyramid=C.PYRAMID,
        tracking_iters=None,
        rest_iters=None,
        history=True,
        prepared=None,
        slack=True,
        slack_start=None,
    ):
        t_init = time.perf_counter()  # data preparation counts towards the time per frame
        if search not in ("auto", "always", "never"):
            raise FitError(f"search must be 'auto', 'always' or 'never', not {search!r}")
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise FitError(f"max_iter must be a positive integer, got {max_iter!r}")
        weights = dict(dip_prior=dip_prior, prior_weight=prior_weight, contact_weight=contact_weight)
        for name, v in (*weights.items(), ("coupling_weight", coupling_weight)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise FitError(f"{name} must be a number >= 0, got {v!r}")
        if rig.rotation_modes[0] != "XYZ":
            raise FitError("the LM fit writes the global rotation as XYZ Euler angles: root mode must be XYZ")
        self.hull, self.rig = hull, rig
        q0 = check_fit_inputs(hull, rig, init)
        self.surface = build_surface(rig) if surface is None else surface
        self.base = np.eye(4) if base is None else np.asarray(base, dtype=np.float64)
        self.max_iter = int(max_iter)
        self.keep_history = bool(history)
        self.estimate_scale, self.slack = bool(estimate_scale), bool(slack) and not estimate_scale
        self.dip_prior, self.prior_weight = float(dip_prior), float(prior_weight)
        self.contact_weight = float(contact_weight)
        self._contact = per_rig(rig, "contact", FingerCapsules)
        self.coupling_weight = float(coupling_weight)
        self._coupling_pairs = [
            (rig.dof_names.index(f"{a}.mp.flex"), rig.dof_names.index(f"{b}.mp.flex"))
            for a, b in C.COUPLING_PAIRS
            if f"{a}.mp.flex" in rig.dof_names and f"{b}.mp.flex" in rig.dof_names
        ]
        names, A = rig.dof_names, C.ABD_FLEXED_DEG  # (abd DOF, its MP flexion, its limits as > 0)
        fingers = [f for f in C.COUPLING_ABD_FINGERS if f"{f}.mp.abd" in names and f"{f}.mp.flex" in names]
        ks = [(names.index(f"{f}.mp.abd"), names.index(f"{f}.mp.flex")) for f in fingers]
        self._abd_limits = [(k, j, max(-rig.dof_min[k], A), max(rig.dof_max[k], A)) for k, j in ks]
        self.prior_pose = None
        if prior_pose is not None:
            self.prior_pose = np.asarray(prior_pose, dtype=np.float64)
            if self.prior_pose.shape != (rig.n_dofs,) or not np.isfinite(self.prior_pose).all():
                raise FitError(f"prior_pose must be {rig.n_dofs} finite numbers")
        self.P = rig.n_dofs + (1 if self.estimate_scale else 0)
        self._vlink = np.ascontiguousarray(self.surface.link, np.int64)
        self._vlink_sub = {
            k: np.ascontiguousarray(self._vlink[::k]) for k in {*C.MODEL_SUBSET.values(), C.FINGER_SUBSET}
        }
        self._nloc, self._chain, self._nchain = model_arrays(rig, self.surface, self.estimate_scale)
        self._root_rot = np.array(
            [k for k in range(rig.n_dofs) if rig.dof_link[k] == 0 and rig.dof_kind[k] != KIND_LOCATION],
            np.int64,
        )
        # the root's translation DOFs move along its parent frame's axes: constant for a fit
        self._root_loc = np.array(
            [k for k in range(rig.n_dofs) if rig.dof_link[k] == 0 and rig.dof_kind[k] == KIND_LOCATION],
            np.int64,
        )
        parent = self.base @ rig.rest_rel[0]
        self._root_parent_inv = inverse_transform(parent)
        self._root_loc_axes = np.array(
            [parent[:3, rig.dof_axis[k]] * rig.dof_sign[k] for k in self._root_loc]
        ).reshape(-1, 3)
        self._bounded = np.array(
            [rig.dof_link[k] != 0 for k in range(rig.n_dofs)] + [True] * (self.P - rig.n_dofs)
        )
        lo = list(rig.dof_min) + ([C.SCALE_BOUNDS[0]] if self.estimate_scale else [])
        hi = list(rig.dof_max) + ([C.SCALE_BOUNDS[1]] if self.estimate_scale else [])
        self._lo, self._hi = np.array(lo), np.array(hi)
        self._dip_pairs = []
        for k, name in enumerate(rig.dof_names):
            if name.endswith(".dip.flex"):
                pip = name.replace(".dip.", ".pip.")
                if pip in rig.dof_names:
                    self._dip_pairs.append((k, rig.dof_names.index(pip)))

        # the data
        self.mode = "hull"
        centre, bounds = hull_extent(hull)
        if masks is not None or cameras is not None:
            from ...cameras.camera import Camera
            from ...capture.masks import validate_masks

            if masks is None or cameras is None:
                raise HandHullError("give both masks and cameras (the silhouette objective) or neither")
            if (
                not isinstance(cameras, (list, tuple))
                or not cameras
                or not all(isinstance(c, Camera) for c in cameras)
            ):
                raise HandHullError("cameras must be a non-empty list of engine.cameras.Camera")
            if not isinstance(masks, (list, tuple)):
                raise HandHullError("masks must be a list of (height, width) arrays, one per camera")
            masks = validate_masks(masks, cameras)  # > 0 is hand where read: no bool copies
            self.mode = "silhouette"
            factors = tuple(int(f) for f in pyramid)
            if not factors or any(f not in (1, 2, 4, 8) for f in factors) or factors[-1] != 1:
                raise FitError(f"pyramid must be factors from (8, 4, 2, 1) ending in 1, got {pyramid!r}")
            self._factors_all = factors
            self._cams = {
                "Rc": np.ascontiguousarray([c.R for c in cameras], np.float64),
                "tc": np.ascontiguousarray([c.t for c in cameras], np.float64),
                "intr": np.ascontiguousarray([[c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]] for c in cameras]),
                "dist": np.ascontiguousarray([c.dist for c in cameras], np.float64),
                "centre": np.ascontiguousarray([c.center for c in cameras], np.float64),
            }
            self.cameras = list(cameras)
            nslot = len(cameras)
            maxc = max(C.CONTOUR_POINTS.get(f, C.CONTOUR_POINTS_OTHER) for f in factors)
        else:
            factors = (1,)
            g = hull._field()
            self._hull_g = g
            self._bpts = hull_surface_points(hull)
            nslot, maxc = 1, len(self._bpts)
        nv = self.surface.n_vertices
        self._rows = row_buffers(self, nslot, nv + maxc)  # (setup.py: reused from ended fits)
        self._ne = (np.zeros((nslot, self.P, self.P)), np.zeros((nslot, self.P)), np.zeros(nslot))

        # the schedule: (factor, iterations, cauchy mm, vertex stride) per stage
        q_is_rest = init is None or not np.any(q0)
        self.searching = search == "always" or (search == "auto" and q_is_rest)
        tr = dict(C.ITERS_TRACK if tracking_iters is None else tracking_iters)
        rs = dict(C.ITERS_REST if rest_iters is None else rest_iters)
        for name, d in (("tracking_iters", tr), ("rest_iters", rs)):
            if not all(
                isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0 for v in d.values()
            ):
                raise FitError(f"{name} must map pyramid factors to iteration counts >= 0, got {d!r}")
        iters = rs if self.searching else tr
        if self.mode == "silhouette":
            self.stages = [
                silhouette_stage(f, int(iters.get(f, 0))) for f in factors if int(iters.get(f, 0)) > 0
            ]
            self._search_stage = silhouette_stage(factors[0], 0)
            used = {st[0] for st in self.stages} | ({factors[0]} if self.searching else set())
            self._levels = prepare_silhouettes(
                masks, cameras, centre, tuple(f for f in factors if f in used), cache=prepared
            )
        else:
            h = hull.voxel_size_mm
            n_it = C.HULL_ITERS_REST if self.searching else C.HULL_ITERS_TRACK
            cauchy = [max(v * h, lo) for v, lo in zip(C.HULL_CAUCHY_VOXELS, C.HULL_CAUCHY_MIN_MM)]
            self.stages = [
                Stage(1, n_it[0], cauchy[0], C.HULL_STRIDE[0], 1, 0.0),
                Stage(1, n_it[1], cauchy[1], C.HULL_STRIDE[1], 1, 0.0),
            ]
            self._search_stage = Stage(1, 0, cauchy[0], C.HULL_SEARCH_STRIDE, 1, 0.0)
        # the search's gate and the final and polish gates, per observed contour point (silhouettes)
        self._gate = self._final_gate = self._polish_gate = self.noise_floor = None
        self._n_final = 1
        if self.mode == "silhouette" and self.searching:
            self._gate = C.SEARCH_GATE * max(int(self._levels[self._search_stage.factor]["c_off"][-1]), 1)
            lv = self._levels[self.stages[-1].factor]
            self._n_final = max(int(lv["c_off"][-1]), 1)
            self.noise_floor, final, polish = final_gates(masks, lv["mm_per_px"] * float(lv["inv_f"]))
            self._final_gate, self._polish_gate = final * self._n_final, polish * self._n_final
        self._digit_shapes = per_rig(rig, "digit_shapes", digit_shapes)
        self._digit_pairs = per_rig(rig, "digit_pairs", digit_pairs)
        self.widened = False  # the widened search ran (engine.solvers.lm.widen)
        self.iteration = 0
        self.elapsed = 0.0
        self.done = False
        self.converged = False
        self._hist_q = []
        if self.searching:
            self._candidates = self._search_candidates(q0, centre)
            self._begin_track(self._candidates[0][3], 1.0)
        else:
            frames = forward_nb(rig, q0, self.base)
            check_frame_overlap(hull, pose_points_nb(frames, self.surface.local, self._vlink), bounds=bounds)
            self._begin_track(q0, 1.0)
        self._slack_begin(slack_start)
        self._gen = self._run()
        try:
            next(self._gen)  # to the first iteration
        except StopIteration:
            self.done = True
        self.elapsed += time.perf_counter() - t_init

    # -- the LM track ------------------------------------------------------------------------------
    def _begin_track(self, q, s, free=None):
        self._q, self._s = q.copy(), float(s)
        self._lam = C.LAMBDA_START
        self._free = np.ones(self.P, bool) if free is None else free
        self._cur = None  # (cost, A, b) at the current point for the current stage
        self._cur_stage = None  # the stage self._cur was evaluated for

    def _lm_iteration(self, stage, last=False) -> bool:
        """One LM iteration on the current track; False when the stage has converged. ``last``:
        the stage's last iteration, whose trial point needs its cost alone (the next stage starts
        from new rows), so its rows are evaluated without their Jacobian."""
        if self._cur is None or self._cur[1] is None:  # (None: a point evaluated without Jacobian)
            self._cur = self._normal_equations(self._q, self._s, stage)
        self._cur_stage = stage
        cost, A, b = self._cur
        x = np.append(self._q, self._s) if self.estimate_scale else self._q
        free = self._free.copy()
        at_lo = self._bounded & (x <= self._lo + 1e-9) & (b > 0)
        at_hi = self._bounded & (x >= self._hi - 1e-9) & (b < 0)
        free &= ~(at_lo | at_hi)
        idx = np.flatnonzero(free)
        if idx.size == 0:
            return False
        Af = A[np.ix_(idx, idx)]
        d = np.diag(Af).copy()
        floor = 1e-9 * max(float(d.max()), 1e-12)
        while True:
            M = np.ascontiguousarray(Af + np.diag(self._lam * (d + floor) + floor))
            step = np.zeros(len(idx))
            if not solve_spd(M, np.ascontiguousarray(-b[idx]), step):
                self._lam *= C.LAMBDA_UP_SINGULAR
                if self._lam > C.MAX_LAMBDA:
                    return False
                continue
            delta = np.zeros(self.P)
            delta[idx] = step
            q2, s2 = self.apply_step(self._q, self._s, delta)
            self._rows_protect = self._rows_key_of(self._q, self._s, stage)  # (Objective._rows_at)
            new = self._normal_equations(q2, s2, stage, jacobian=not last)
            if last:
                new = (new[0], None, None)
            self.iteration += 1
            if new[0] <= cost:
                moved = float(np.abs(np.append(q2 - self._q, 100 * (s2 - self._s))).max())
                self._q, self._s, self._cur = q2, s2, new
                self._lam = max(self._lam / C.LAMBDA_DOWN, C.LAMBDA_MIN)
                return not ((cost - new[0]) <= C.STOP_REL * max(cost, 1e-12) and moved < C.STOP_STEP)
            self._lam *= C.LAMBDA_UP
            if self._lam > C.MAX_LAMBDA:
                return False
            return True  # rejected: try again with more damping on the next step

    def _refine(self, first=0):
        """Generator: the schedule's stages from ``first`` on, on the current track; returns the
        objective at the end (last stage)."""
        going = True
        for stage in self.stages[first:]:
            self._cur = None
            self._lam = C.LAMBDA_START
            going = True
            for i in range(stage.iters):
                yield
                going = self._lm_iteration(stage, last=i == stage.iters - 1)
                if not going:
                    break
        self.converged = not going
        last = self.stages[-1]
        if self._cur is None or self._cur_stage != last:
            self._cur = self._normal_equations(self._q, self._s, last)
            self._cur_stage = last
        return self._cur[0]

    def _run(self):
        """The whole fit, one LM iteration per ``next()``: the rigid model's, then the slack's."""
        yield from self._run_rigid()
        if self.slack and self.mode == "silhouette" and self.stages:
            yield from self._slack_stage()

    def _run_rigid(self):
        searched = self.searching
        if self.searching:
            best = yield from self._search()
            self.searching = False
            self._begin_track(best, 1.0)
        cost = yield from self._refine()
        if not (searched and self._final_gate is not None and len(self.stages) > 1):
            return
        if cost > self._final_gate:
            # still above the gate at full resolution: a digit is wrong that the coarse level could
            # not tell; the finger search again one level finer, refined from there, kept if better
            first = (self._q.copy(), self._s, self.converged, cost)
            k = len(self.stages) - 2
            st = self.stages[k]
            c0 = self._normal_equations(self._q, self._s, st, jacobian=False)[0]
            _, q2 = yield from self._finger_search(self._q.copy(), c0, st, s=self._s)
            self._begin_track(q2, first[1])
            cost = yield from self._refine(k)
            if cost >= first[3]:
                self._begin_track(first[0], first[1])
                self.converged, cost = first[2], first[3]
        if self._looks_lost(cost, self._q, self._s):  # the widened search (engine.solvers.lm.widen)
            yield from self._reserving(self._widen(cost))  # then the slack's iterations on top

    # -- steppable interface -------------------------------------------------------------------
    @property
    def progress(self) -> float:
        """0..1 for a progress bar."""
        return 1.0 if self.done else min(1.0, self.iteration / self.max_iter)

    @property
    def pose(self) -> np.ndarray:
        return self._q.copy()

    def step(self) -> bool:
        """One LM iteration; returns False once the fit has finished."""
        if self.done:
            return False
        t0 = time.perf_counter()
        self._hist_q.append(self._q.copy())
        try:
            next(self._gen)
        except StopIteration:
            self.done = True
        if self.iteration >= self.max_iter:
            self.done = True
        self.elapsed += time.perf_counter() - t0
        return not self.done

    def result(self) -> LMResult:
        q, s = self._q, self._s
        stage = self.stages[-1] if self.stages else Stage(1, 0, 3.0, 1, 1, 0.0)
        if self._cur is not None and self._cur_stage == stage:
            cost = self._cur[0]  # already evaluated at the final point by the last iteration
        else:  # (the buffers may hold these rows: Objective._rows_at)
            cost = self._normal_equations(q, s, stage, jacobian=False)[0]
        hist_q = np.array(self._hist_q + [q.copy()]) if self.keep_history else q.copy()[None]
        sets = joint_sets(self.rig, self.surface)
        vl = self._vlink
        jl = sets.descendant[sets.link].astype(np.int64)
        jl[0] = 1
        tot = np.maximum(jl @ np.bincount(vl, minlength=self.rig.n_links), 1)
        outside, ratio = [], []
        g0, occ = self.hull.occupancy_grid()
        hand = hand_vertices(self.rig, self.surface)  # the forearm leaves the pictures: not counted
        for qh in hist_q:  # the paper's bookkeeping of every recorded state, for comparison plots
            inside = np.empty(self.surface.n_vertices, np.bool_)
            contains_serial(self._vertices(qh, s), g0, float(self.hull.voxel_size_mm), occ, inside)
            outside.append(int((~inside[hand]).sum()))
            ratio.append((jl @ np.bincount(vl[inside], minlength=self.rig.n_links)) / tot)
        if self.mode == "silhouette":
            why = verdict(lost_measures(self, q, s), self.widened)
        else:
            why = hull_lost(self.hull, self.rig, self.surface, forward_nb(self.rig, q, self.base))
        return LMResult(
            pose=q.copy(),
            iterations=self.iteration,
            time_s=self.elapsed,
            converged=self.converged,
            outside_fraction=float((~inside[hand]).mean()),
            history={"angles": hist_q, "outside": np.array(outside), "ratio": np.array(ratio)},
            joint_names=sets.names,
            solver=self.solver,
            stop_reasons={
                n: ("converged" if self.converged else "iterations")
                for n in self.rig.dof_names
                if not n.startswith("global.")
            },
            lost=bool(why),
            lost_reason=why,
            fitted_to="silhouettes" if self.mode == "silhouette" else "hull",
            hand_length_mm=float(self.rig.hand_length_mm * s),
            cost=float(cost),
            widened=self.widened,
            slack=self.slack_theta,
        )
