"""The paper's fitting (Ueda et al., Steps 3-7): torques from vertices outside the voxel model.

Each iteration:
1. pose the surface (forward kinematics) and find the vertices outside the hull;
2. (global stage) give each outside palm vertex a force ``f = nearest(v) - v`` towards the hull,
   ``nearest`` being the closest point of the nearest occupied voxel (searched in a window of
   ``WINDOW_CELLS`` cells, the hull's exact Euclidean distance field beyond it), so ``|f|`` is
   the vertex's distance to the hull in mm;
3. for every finger DOF with world axis ``a`` at its joint ``p``: ``T = sum (v - p) x f`` over the
   joint's related outside vertices (every vertex on the links distal to it), where ``f`` is
   perpendicular to the axis: the unit tangent of the vertex's circle about the axis, pointing
   the way round in which the vertex first meets an occupied voxel (searched in ``probe_deg``
   steps within the DOF's remaining range, at most ``search_deg``). The nearest-voxel force of
   step 2 points at whatever voxel is closest - for a straight finger over a bent one that is
   the neighbouring finger - and drove abduction to its limit in our trials; the circle search
   is the force "perpendicular to the joint axis, towards the voxel model" of the paper's
   Figure 4. The DOF steps by ``+-step_deg`` by the sign of ``T . a``, clamped to its limits;
4. the global pose (stage "global", the wrist and palm as the original estimated them apart
   from the fingers): the wrist translation steps ``step_mm`` along the summed force of the
   palm's outside vertices, the wrist rotation ``step_deg`` about their summed torque about the
   wrist. A 3-D direction reverses far more readily than a sign, so these two steps always
   halve on a reversal. This stage is weak: the dilated hull holds most of a shifted palm, so
   few palm vertices push (taking every vertex instead lets a bent finger drag the palm round,
   which ruined Table 1); the two-sided solver of engine/solvers/lm does better.

Ordering, as the original estimated global and finger pose separately: by default
(``schedule="sequential"``) the global stage runs first until it stops, then the finger stage;
``schedule="interleaved"`` steps both in every iteration.

Finger DOFs are estimated one at a time per digit, proximal to distal, flexion before
abduction (the paper's "focused joint"), all digits in parallel; each runs until it stops or
feels no torque. A sweep down every digit is repeated (``max_sweeps``) while the last one moved
anything, with the stop states reset. The palm arch (CM flexion of the palm links) is part of
the global stage, moved by the palm's vertices only.

A DOF stops at its limit (the step would leave the range), or when its torque direction
oscillates: two reversals in a row (+,-,+) in the faithful fixed-step mode; with
``adaptive=True`` every reversal halves its step and it stops when the step falls below
``min_step_deg``. A joint whose related vertices are all inside feels no torque and does not
move (the paper's "completed"); it moves again if a parent's motion pushes its vertices out.
The fit ends when no running DOF feels a torque, or at ``max_iter``.

Inside the hull means the engine's one containment test, that of :meth:`Hull.contains`
(:func:`engine.voxels.contain.point_in_grid` for the circle probes, ``contains_serial`` for the
posed vertices: serial, since a fit asks for a few thousand points at a time and a thread pool's
start-up costs more than that) on the hull's dense grid ``(g0, h, occ)``, mm. The kernels live in
:mod:`engine.solvers.torque_kernels`: each iteration's finger stage and the model's evaluation at
its new pose are one compiled call (``torque_iteration``); the global stage, the history and the
arm cut stay here (an iteration of the finger stage costs about 10 us of Python).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..errors import FitError
from ..model.kinematics import dof_axes_nb, forward_nb, kernel_args, pose_points_nb
from ..model.rig import KIND_LOCATION, Rig
from ..model.rotations import rigid_inverse, rotation_about, set_root
from ..model.surface import build_surface, hand_vertices
from ..voxels.contain import contains_serial
from .base import ArmCut, FitResult, check_fit_inputs, check_frame_overlap, hull_lost, joint_sets
from .torque_kernels import (
    _REASONS,
    OSCILLATION,
    RUNNING,
    WINDOW_CELLS,
    _joint_torques,
    _nearest_in_window,
    apply_steps,
    torque_iteration,
)


class TorqueFit:
    """Steppable torque fit: ``while fit.step(): ...`` then ``fit.result()``.

    Parameters
    ----------
    hull : Hull
        Needs ``contains(points)``, ``nearest(points)``, ``ijk`` (see engine/voxels/hull.py).
    rig : Rig
    init : (d,) float64, optional
        Start pose; the rest pose by default.
    surface : Surface, optional
    base : (4, 4) float64, optional
        The rig frame in the world (mm).
    step_deg, step_mm : float
        The paper's fixed steps (delta alpha) for rotations and for the wrist translation.
    max_iter : int
        Iteration cap (both stages together).
    adaptive : bool
        Halve a DOF's step when its torque reverses instead of stopping at the second reversal.
    min_step_deg : float
        With ``adaptive``: stop a DOF once its step is below this.
    schedule : {"sequential", "interleaved"}
        Global stage first, then fingers (the original's separation), or both every iteration.
    """

    solver = "torque"

    def __init__(
        self,
        hull,
        rig: Rig,
        init=None,
        surface=None,
        base=None,
        step_deg=1.0,
        step_mm=1.0,
        max_iter=400,
        adaptive=False,
        min_step_deg=0.0625,
        schedule="sequential",
        probe_deg=2.0,
        search_deg=90.0,
        joint_order="focused",
        max_sweeps=6,
    ):
        if schedule not in ("sequential", "interleaved"):
            raise FitError(f"schedule must be 'sequential' or 'interleaved', not {schedule!r}")
        for name, v in (("step_deg", step_deg), ("step_mm", step_mm), ("min_step_deg", min_step_deg)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FitError(f"{name} must be a positive number, got {v!r}")
        if not isinstance(max_iter, int) or max_iter < 1:
            raise FitError(f"max_iter must be a positive integer, got {max_iter!r}")
        if rig.rotation_modes[0] != "XYZ":
            raise FitError(
                "the torque fit writes the global rotation as XYZ Euler angles: "
                "the root's rotation mode must be XYZ"
            )
        self.hull, self.rig = hull, rig
        self.q = check_fit_inputs(hull, rig, init)
        self.surface = build_surface(rig) if surface is None else surface
        self.base = np.eye(4) if base is None else np.asarray(base, dtype=np.float64)
        self.sets = joint_sets(rig, self.surface)
        self.max_iter, self.adaptive, self.min_step = max_iter, adaptive, float(min_step_deg)
        self.schedule = schedule
        self.probe_deg, self.search_deg = float(probe_deg), float(search_deg)
        steps = np.radians(self.probe_deg) * np.arange(int(self.search_deg / self.probe_deg) + 2)
        self._cos_m, self._sin_m = np.cos(steps), np.sin(steps)
        if joint_order not in ("focused", "simultaneous"):
            raise FitError(f"joint_order must be 'focused' or 'simultaneous', not {joint_order!r}")
        self.joint_order = joint_order
        self.stage = "global" if schedule == "sequential" else "both"
        d = rig.n_dofs
        # the palm arch (rotation DOFs of the other palm links: CM flexion) belongs to the global
        # stage, moved by the palm's own vertices; everything else is a finger DOF
        self.palm_arch = (rig.dof_link != 0) & rig.palm[rig.dof_link] & (rig.dof_kind != KIND_LOCATION)
        self.finger = (rig.dof_link != 0) & ~self.palm_arch
        # one chain per digit: its DOFs proximal to distal, in the file's order within a joint
        # (flexion before abduction) - the paper's "focused joint", one DOF at a time
        digit_of = {}
        dof_link, parents = rig.dof_link.tolist(), rig.parents.tolist()  # (Python ints: faster)
        for k in np.flatnonzero(self.finger).tolist():
            link = dof_link[k]
            while parents[link] != 0:
                link = parents[link]
            digit_of.setdefault(link, []).append(k)
        self.chains = [sorted(ks, key=lambda k: (dof_link[k], k)) for _, ks in sorted(digit_of.items())]
        self._chain_len = np.array([len(c) for c in self.chains], np.int64)
        self._chains = np.zeros((len(self.chains), max(self._chain_len, default=0)), np.int64)
        for c, chain in enumerate(self.chains):
            self._chains[c, : len(chain)] = chain
        self.focus = np.zeros(len(self.chains), np.int64)  # each chain's focused position
        self.max_sweeps = int(max_sweeps)
        self._sweep = np.zeros(2, np.int64)  # sweeps done; whether the current one moved anything
        self.step_size = np.where(rig.dof_kind == KIND_LOCATION, float(step_mm), float(step_deg))
        self.state = np.full(d, RUNNING)
        self.last_sign = np.zeros(d)
        self.reversals = np.zeros(d, np.int64)
        # global stage: translation (index 0) and rotation (index 1) as two steppers
        self.g_step = np.array([float(step_mm), float(step_deg)])
        self.g_last = [None, None]
        self.g_rev = [0, 0]
        self.g_state = [RUNNING, RUNNING]
        self.palm = rig.palm[self.surface.link]
        self.iteration = 0
        self.done = False
        self.converged = False
        self.elapsed = 0.0
        self._hist_inside, self._hist_q = [], []  # per iteration; history() derives the rest
        self._vlink = np.ascontiguousarray(self.surface.link, np.int64)
        self._dof_link = np.ascontiguousarray(rig.dof_link, np.int64)
        self._desc = np.ascontiguousarray(self.sets.descendant)
        g0, occ = hull.occupancy_grid()
        self._grid = (g0, float(hull.voxel_size_mm), occ)
        self._arm_cut = ArmCut(rig, self.surface, hull)
        self._hand = hand_vertices(rig, self.surface)
        self._n_hand = int(self._hand.sum())
        # convergence ratio bookkeeping: which links each joint's related vertices lie on
        self._joint_links = self.sets.descendant[self.sets.link].astype(np.int64)
        self._joint_links[0] = 1
        per_link = np.bincount(self._vlink, minlength=rig.n_links)
        self._joint_totals = np.maximum(self._joint_links @ per_link, 1)
        frames, verts, inside = self._evaluate()
        check_frame_overlap(hull, verts)
        self._cache = (frames, verts, inside)
        self._q_evaluated = self.q.copy()  # the pose self._cache was evaluated at
        # the compiled iteration's fixed arguments (torque_iteration)
        self._const = (
            kernel_args(rig),
            np.ascontiguousarray(rig.dof_min, np.float64),
            np.ascontiguousarray(rig.dof_max, np.float64),
            np.ascontiguousarray(self.base),
            np.ascontiguousarray(self.surface.local, np.float64),
            self._vlink,
            self._desc,
            np.ascontiguousarray(self.finger),
            self._chains,
            self._chain_len,
            self._grid,
            (math.radians(self.probe_deg), float(np.radians(self.search_deg)), self._cos_m, self._sin_m),
            (bool(self.adaptive), self.min_step, self.max_sweeps, self.joint_order == "focused"),
        )

    # -- state -------------------------------------------------------------------------------
    def _evaluate(self):
        frames = forward_nb(self.rig, self.q, self.base)
        verts = pose_points_nb(frames, self.surface.local, self._vlink)
        inside = np.empty(len(verts), np.bool_)
        contains_serial(verts, *self._grid, inside)
        beyond = self._arm_cut.beyond(frames, verts)
        if beyond is not None:  # the arm beyond the hull's cut: no evidence, never "outside"
            inside |= beyond
        return frames, verts, inside

    def _nearest(self, points):
        """Closest point of the nearest occupied voxel: a window search of WINDOW_CELLS cells, the
        hull's exact distance field (built on first use, costly at fine levels) beyond."""
        g0, h, occ = self._grid
        near = np.empty_like(points)
        found = np.empty(len(points), np.bool_)
        _nearest_in_window(np.ascontiguousarray(points), g0, h, occ, WINDOW_CELLS, near, found)
        if not found.all():
            near[~found] = self.hull.nearest(points[~found])
        return near

    def _record(self, inside):
        # the containment array is fresh per evaluation and never written after: keep it, and
        # derive the outside counts and convergence ratios once, in _history (same integers)
        self._hist_inside.append(inside)
        self._hist_q.append(self.q.copy())

    def _history(self) -> dict:
        """outside (t,) int64 hand vertices outside, ratio (t, joints) float64 the share of each
        joint's related vertices inside, angles (t, d) float64 - one row per recorded iteration."""
        if not self._hist_inside:
            return {"outside": np.array([]), "ratio": np.array([]), "angles": np.array(self._hist_q)}
        ins = np.array(self._hist_inside)
        # inside vertices per link: each link's vertices as one slice of columns (a surface lists
        # its vertices in link order: no reordering then), summed by one reduceat over the
        # non-empty links (count_nonzero per link and axis took 4x longer)
        order = np.argsort(self._vlink, kind="stable")
        by_link = ins if (order == np.arange(len(order))).all() else ins[:, order]
        bounds = np.searchsorted(self._vlink[order], np.arange(self.rig.n_links + 1))
        filled = bounds[:-1] < bounds[1:]
        per_link = np.zeros((ins.shape[0], self.rig.n_links), np.int64)
        if filled.any():
            sums = np.add.reduceat(by_link.view(np.uint8), bounds[:-1][filled], axis=1, dtype=np.int32)
            per_link[:, filled] = sums
        hand_links = ~np.asarray(self.rig.arm)  # the hand's vertices are those of these links
        return {
            "outside": self._n_hand - per_link[:, hand_links].sum(axis=1),
            "ratio": (per_link @ self._joint_links.T) / self._joint_totals,
            "angles": np.array(self._hist_q),
        }

    @property
    def progress(self) -> float:
        """0..1 for a progress bar."""
        return 1.0 if self.done else self.iteration / self.max_iter

    # -- one iteration ------------------------------------------------------------------------
    def step(self) -> bool:
        """One iteration; returns False once the fit has finished."""
        if self.done:
            return False
        t0 = time.perf_counter()
        frames, verts, inside = self._cache
        self._record(inside)
        moved = False
        if self.stage in ("global", "both"):
            moved_g = self._global_step(frames, verts, ~inside)
            if self.stage == "global" and not moved_g:
                self.stage = "fingers"
            moved |= moved_g
        # the finger stage and the model's evaluation at the new pose, compiled (torque_iteration)
        fresh = np.empty(len(inside), np.bool_)
        moved_f, changed = torque_iteration(
            *self._const,
            self.q,
            self._q_evaluated,
            self.state,
            self.last_sign,
            self.reversals,
            self.step_size,
            self.focus,
            self._sweep,
            frames,
            verts,
            inside,
            self.stage != "global",
            fresh,
        )
        moved |= moved_f
        self.iteration += 1
        if changed:
            # an iteration whose steps all stopped (a focus moving down a chain with no torque)
            # leaves the pose, so the model's evaluation stands (about half of a late iteration)
            beyond = self._arm_cut.beyond(frames, verts)
            if beyond is not None:  # as in _evaluate
                fresh |= beyond
            self._cache = (frames, verts, fresh)
        if not moved and self.stage != "global":
            self.done, self.converged = True, True
        elif self.iteration >= self.max_iter:
            self.done = True
        if self.done:
            self._record(self._cache[2])
        self.elapsed += time.perf_counter() - t0
        return not self.done

    def _torques(self, frames, verts, outside, active):
        rig = self.rig
        torque = np.zeros(rig.n_dofs)
        outside_idx = np.flatnonzero(outside)
        if not len(outside_idx) or not active.any():  # no vertex, or no DOF, to feel a torque
            return torque
        axes, pivots = dof_axes_nb(rig, self.q, frames, self.base)
        reach = np.radians(self.search_deg)
        up = np.minimum(np.radians(rig.dof_max - self.q), reach)
        down = np.minimum(np.radians(self.q - rig.dof_min), reach)
        g0, h, occ = self._grid
        _joint_torques(
            verts,
            self._vlink,
            outside_idx,
            self._dof_link,
            axes,
            pivots,
            active,
            self._desc,
            up,
            down,
            math.radians(self.probe_deg),
            self._cos_m,
            self._sin_m,
            g0,
            h,
            occ,
            torque,
        )
        return torque

    def _apply_steps(self, active, torque) -> bool:
        """Step every active DOF by the sign of its torque; oscillation and limit bookkeeping
        (:func:`engine.solvers.torque_kernels.apply_steps`)."""
        return apply_steps(
            active,
            torque,
            self.q,
            self.state,
            self.last_sign,
            self.reversals,
            self.step_size,
            self._const[1],
            self._const[2],
            bool(self.adaptive),
            self.min_step,
        )

    def _global_step(self, frames, verts, outside) -> bool:
        sel = outside & self.palm
        if not sel.any():
            return False
        arch = self.palm_arch & (self.state == RUNNING)
        arch_moved = self._apply_steps(arch, self._torques(frames, verts, sel, arch)) if arch.any() else False
        f = self._nearest(verts[sel]) - verts[sel]  # each outside palm vertex's pull to the hull
        wrist = frames[0, :3, 3]
        F = f.sum(axis=0)
        T = np.cross(verts[sel] - wrist, f).sum(axis=0)
        root_world = frames[0].copy()
        moved = False
        for g, vec in ((0, F), (1, T)):
            n = np.linalg.norm(vec)
            if self.g_state[g] != RUNNING or n < 1e-12:
                continue
            u = vec / n
            if self.g_last[g] is not None and u @ self.g_last[g] < 0:
                # a 3-D direction reverses (u . u_prev < 0) far more readily than a 1-D sign, so
                # the global steppers always halve on a reversal and stop below min_step_deg
                self.g_rev[g] += 1
                self.g_step[g] *= 0.5
                if self.g_step[g] < self.min_step:
                    self.g_state[g] = OSCILLATION
            elif self.g_last[g] is not None:
                self.g_rev[g] = 0
            self.g_last[g] = u
            if self.g_state[g] != RUNNING:
                continue
            if g == 0:
                root_world[:3, 3] += self.g_step[0] * u
            else:
                root_world[:3, :3] = rotation_about(u, math.radians(self.g_step[1])) @ root_world[:3, :3]
            moved = True
        if moved:
            self._set_root(root_world)
        return moved or arch_moved

    def _set_root(self, root_world):
        """Write a world root frame back into the global DOFs (clamped to their limits)."""
        # the root's parent frame is rigid: its inverse is (R^T, -R^T t)
        parent_inv = rigid_inverse(self.base @ self.rig.rest_rel[0])
        self.q = set_root(self.rig, self.q, self.base, root_world, parent_inv)

    # -- result -------------------------------------------------------------------------------
    def result(self) -> FitResult:
        inside = self._cache[2]
        reasons = {}
        for k, name in enumerate(self.rig.dof_names):
            if self.rig.dof_link[k] == 0:
                continue
            st = self.state[k]
            reasons[name] = "inside" if st == RUNNING and self.converged else _REASONS[int(st)]
        why = hull_lost(self.hull, self.rig, self.surface, forward_nb(self.rig, self.q, self.base))
        return FitResult(
            pose=self.q.copy(),
            iterations=self.iteration,
            time_s=self.elapsed,
            converged=self.converged,
            outside_fraction=float((~inside[self._hand]).mean()),
            history=self._history(),
            joint_names=self.sets.names,
            solver=self.solver,
            stop_reasons=reasons,
            lost=bool(why),
            lost_reason=why,
        )
