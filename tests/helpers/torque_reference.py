"""The torque fit's iteration in plain Python (tests only): the code that
:func:`engine.solvers.torque_kernels.torque_iteration` replaced, kept as its slow twin.

:class:`PythonTorqueFit` is :class:`engine.solvers.torque.TorqueFit` with ``step`` (the finger
stage, the DOF steps, the focus and sweep bookkeeping, the model's evaluation through
``TorqueFit._evaluate``) written as the numpy and Python it was before issue 15's compiled
iteration; the global stage, the torques' kernel and the history are the product's. The same fit
run both ways must agree bit for bit (poses, iterations, histories, stop reasons).
"""

from __future__ import annotations

import time

import numpy as np

from engine.solvers.torque import TorqueFit
from engine.solvers.torque_kernels import AT_LIMIT, OSCILLATION, RUNNING


class PythonTorqueFit(TorqueFit):
    """:class:`TorqueFit` iterating in Python (module doc)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.focus = [0] * len(self.chains)
        self.sweep = 0
        self._sweep_moved = False

    def step(self) -> bool:
        if self.done:
            return False
        t0 = time.perf_counter()
        frames, verts, inside = self._cache
        self._record(inside)
        outside = ~inside
        moved = False
        if self.stage in ("global", "both"):
            moved_g = self._global_step(frames, verts, outside)
            if self.stage == "global" and not moved_g:
                self.stage = "fingers"
            moved |= moved_g
        if self.stage in ("fingers", "both"):
            moved |= self._finger_step(frames, verts, outside)
        self.iteration += 1
        if not np.array_equal(self.q, self._q_evaluated):
            self._cache = self._evaluate()
            self._q_evaluated = self.q.copy()
        if not moved and self.stage != "global":
            self.done, self.converged = True, True
        elif self.iteration >= self.max_iter:
            self.done = True
        if self.done:
            self._record(self._cache[2])
        self.elapsed += time.perf_counter() - t0
        return not self.done

    def _apply_steps(self, active, torque) -> bool:
        rig = self.rig
        moved = False
        for k in np.flatnonzero(active & (torque != 0.0)):
            s = 1.0 if torque[k] > 0 else -1.0
            if self.last_sign[k] != 0 and s != self.last_sign[k]:
                self.reversals[k] += 1
                if self.adaptive:
                    self.step_size[k] *= 0.5
                    if self.step_size[k] < self.min_step:
                        self.state[k] = OSCILLATION
                elif self.reversals[k] >= 2:
                    self.state[k] = OSCILLATION
            elif self.last_sign[k] != 0:
                self.reversals[k] = 0
            self.last_sign[k] = s
            if self.state[k] != RUNNING:
                continue
            new = self.q[k] + s * self.step_size[k]
            lo, hi = rig.dof_min[k], rig.dof_max[k]
            if new <= lo or new >= hi:
                new = min(max(new, lo), hi)
                self.state[k] = AT_LIMIT
            moved |= new != self.q[k]
            self.q[k] = new
        return moved

    def _finger_step(self, frames, verts, outside) -> bool:
        running = self.finger & (self.state == RUNNING)
        if self.joint_order == "focused":
            focus = [chain[pos] for chain, pos in zip(self.chains, self.focus) if pos < len(chain)]
            active = np.zeros_like(running)
            active[focus] = True
            active &= running
        else:
            active = running
        torque = self._torques(frames, verts, outside, active)
        moved = self._apply_steps(active, torque)
        if self.joint_order == "focused":
            self._sweep_moved |= moved
            for c, chain in enumerate(self.chains):
                pos = self.focus[c]
                if pos < len(chain) and (self.state[chain[pos]] != RUNNING or torque[chain[pos]] == 0.0):
                    self.focus[c] += 1
                    moved = True
            if all(pos >= len(chain) for chain, pos in zip(self.chains, self.focus)):
                self.sweep += 1
                if self._sweep_moved and self.sweep < self.max_sweeps:
                    self.focus = [0] * len(self.chains)
                    self.state[self.finger] = RUNNING
                    self.last_sign[self.finger] = 0.0
                    self.reversals[self.finger] = 0
                    self._sweep_moved = False
                    moved = True
                else:
                    moved = False
        return moved
