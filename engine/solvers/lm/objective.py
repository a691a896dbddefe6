"""The LM fit's objective (engine/solvers/lm): residual rows, priors, normal equations, steps.

Owns :class:`Objective`, the part of :class:`engine.solvers.lm.fit.LMFit` that evaluates the
objective at a pose: posing the model, filling the residual rows with the kernels of
:mod:`engine.solvers.lm.kernels_objective`, the priors, the normal equations, the same objective
without a Jacobian (the search's quick score), and applying a parameter step. Units: mm and
degrees; world = the cameras' frame; images in the OpenCV convention (see :mod:`engine.cameras`).

Why this formulation. The paper only asks the model to lie inside the hull, so every pose that
fits inside is a fixed point: a finger may stop short or fold into phantom volume. Here the
objective is two-sided, a sum of squared residuals in millimetres:

* **push** (the model inside the observations, the paper's force as a continuous residual): for
  every model vertex and camera, its distance outside that camera's silhouette (the distance
  transform of the mask's background, bilinear, in px scaled to mm at the hand's depth); with
  only a hull, its distance outside the hull (the hull's exact distance field, gradient along
  ``v - nearest``). Zero inside, so the push alone is the paper's inclusion objective;
* **pull** (the observations explained by the model): every observed silhouette contour point
  (sampled) to the nearest projected model *outline* vertex (a vertex whose normal is
  perpendicular to the view ray), measured along the contour's normal (point-to-line, so the
  8 mm ring spacing of the mesh does not quantise it); with only a hull, every hull surface
  voxel to the nearest model vertex along that vertex's normal (point-to-plane). A pull row uses
  the Cauchy kernel, since the hull's phantom volume and mask noise produce outlines the model
  must not explain.

Silhouette terms are preferred whenever masks and cameras are given: the visual hull's phantom
volume and its voxel quantisation are not in them, and being inside every silhouette *is* being
inside the visual hull, continuously. The octree is then used for the initialisation only; the
hull-only objective (what ``fit(hull, rig)`` without masks gets) is the fallback.
"""

from __future__ import annotations

import math

import numpy as np

from ...cameras.projection import NEAR_MM
from ...model.kinematics import dof_axes_nb, forward_nb, pose_points_nb
from ...model.rig import KIND_LOCATION
from ...model.rotations import rotation_vector, set_root
from ..base import ArmCut
from . import config as C
from . import kernels_objective as K
from .config import Stage


class Objective:
    """The objective of :class:`~engine.solvers.lm.fit.LMFit` at a pose (a mixin: the fit's
    ``__init__`` sets what it reads).

    Reads ``rig``, ``surface``, ``base``, ``hull``, ``mode`` ("silhouette" or "hull"), ``P``
    (parameter count), ``estimate_scale``, the model arrays ``_nloc``, ``_vlink``, ``_vlink_sub``,
    ``_chain``, ``_nchain``, the root's columns ``_root_rot``, ``_root_loc``, ``_root_loc_axes``,
    ``_root_parent_inv``, the data ``_cams`` and ``_levels`` (silhouette mode) or ``_bpts`` and
    ``_hull_g`` (hull mode), the row buffers ``_rows`` and ``_ne``, the priors ``dip_prior``,
    ``_dip_pairs``, ``prior_pose``, ``prior_weight``, the fingers' capsules ``_contact`` and their
    ``contact_weight``, the neighbouring fingers' MP flexions ``_coupling_pairs`` and their
    ``coupling_weight`` (also the weight of the fingers' abduction in flexion, ``_abd_limits``;
    both off while ``_search_depth`` > 0: inside the global and the finger search), and
    ``_search_stage``.
    """

    def _vertices(self, q, s):
        """Posed vertices (v, 3) at (q, s) alone (no normals or parameter columns)."""
        frames = forward_nb(self.rig, q, self.base)
        verts = pose_points_nb(frames, self.surface.local, self._vlink)
        if self.estimate_scale:
            root = frames[0, :3, 3]
            verts = root + s * (verts - root)
        return verts

    def _posed(self, q, s):
        """Link frames, posed vertices and unit normals (v, 3) at (q, s)."""
        frames = forward_nb(self.rig, q, self.base)
        verts = pose_points_nb(frames, self.surface.local, self._vlink)
        if self.estimate_scale:
            verts = frames[0, :3, 3] + s * (verts - frames[0, :3, 3])
        rot = frames.copy()
        rot[:, :3, 3] = 0.0
        return frames, verts, pose_points_nb(rot, self._nloc, self._vlink)

    def _geometry(self, q, s):
        """Posed vertices, normals (v, 3) and the parameter columns at (q, s)."""
        rig = self.rig
        frames, verts, normals = self._posed(q, s)
        axes, pivots = dof_axes_nb(rig, q, frames, self.base)
        root = frames[0, :3, 3].copy()
        if self.estimate_scale:
            pivots = root + s * (pivots - root)
        kind = np.where(rig.dof_kind == KIND_LOCATION, K.LOC, K.ROT).astype(np.int64)
        for k in self._root_rot:  # world-frame rotation increments about the wrist
            axes[k] = np.eye(3)[rig.dof_axis[k]]
            pivots[k] = root
        if self.estimate_scale:
            kind = np.append(kind, K.SCALE)
            axes = np.vstack([axes, [1.0 / s, 0.0, 0.0]])
            pivots = np.vstack([pivots, root])
        return (
            frames,
            np.ascontiguousarray(verts),
            np.ascontiguousarray(normals),
            (np.ascontiguousarray(kind), np.ascontiguousarray(axes), np.ascontiguousarray(pivots)),
        )

    def _arm_beyond(self, frames, verts, link=None):
        """(v,) bool of the arm vertices beyond the hull's cut (:class:`~engine.solvers.base.ArmCut`:
        no evidence there, so no rows), or None without an arm."""
        cut = self.__dict__.get("_armcut")
        if cut is None:
            cut = self._armcut = ArmCut(self.rig, self.surface, self.hull)
        return cut.beyond(frames, verts, link)

    def _rows_at(self, q, s, stage, jacobian=True):
        """Fill the residual rows at (q, s) for a stage; returns (frames, verts). ``jacobian=False``
        fills the silhouette rows' values alone (no columns: ``silhouette_rows``). Two sets of row
        buffers: rows go into the set not holding the last evaluation, whose rows stay with their
        key (:meth:`_rows_key_of`) and are not evaluated again when asked for: the LM's current
        point while it tries a step (``_rows_protect``: a set holding it is not overwritten), which
        the slack stage, ``result()`` and the lost rule (:func:`~.lost.rule_rows`) read after a
        rejected last step; bit for bit the rows a new evaluation fills."""
        if self._holds_rows(q, s, stage, jacobian):
            return self._rows_out
        spare = getattr(self, "_rows_spare", None)
        if spare is None:  # the second set, taken at the second evaluation
            from .setup import row_buffers

            spare = (row_buffers(self, *self._rows["r"].shape),)
        key, jac, out = (getattr(self, name, None) for name in ("_rows_key", "_rows_jac", "_rows_out"))
        if len(spare) < 4 or spare[1] != getattr(self, "_rows_protect", None) or key == spare[1]:
            self._rows, self._rows_spare = spare[0], (self._rows, key, jac, out)  # the older set
        self._rows_key = None  # (else the other set holds the protected point's rows: this one)
        out = self._fill_rows(q, s, stage, jacobian)
        self._rows_key, self._rows_jac, self._rows_out = self._rows_key_of(q, s, stage), bool(jacobian), out
        return out

    def _fill_rows(self, q, s, stage, jacobian):
        """:meth:`_rows_at`'s evaluation, into ``self._rows``."""
        f, stride, msub = stage.factor, stage.stride, stage.subset
        frames, verts, normals, cols = self._geometry(q, s)
        R = self._rows
        beyond = self._arm_beyond(frames, verts)
        R["rowv"] = np.empty(0, np.int64)  # the kernel's vertex k is the surface's (residuals); with its set
        if self.mode == "silhouette":
            lv = self._levels[f]
            vlink = self._vlink
            nfull, rowv = len(verts), None
            if msub > 1:  # the stage's model subset (MODEL_SUBSET)
                verts = np.ascontiguousarray(verts[::msub])
                normals = np.ascontiguousarray(normals[::msub])
                vlink = self._vlink_sub[msub]
                stride = max(1, stride // msub)
                beyond = None if beyond is None else beyond[::msub]
                rowv = np.arange(0, nfull, msub)
            if beyond is not None and beyond.any():  # the arm beyond the hull's cut: no rows
                keep = ~beyond
                verts = np.ascontiguousarray(verts[keep])
                normals = np.ascontiguousarray(normals[keep])
                vlink = np.ascontiguousarray(vlink[keep])
                rowv = (np.arange(nfull) if rowv is None else rowv)[keep]
            if rowv is not None:  # the kernel's vertex k is the surface's rowv[k]
                R["rowv"] = np.concatenate([[nfull], rowv]).astype(np.int64)  # [n, surface's numbers]
            K.silhouette_rows(
                verts,
                normals,
                vlink,
                int(stride),
                self._chain,
                self._nchain,
                *cols,
                *self._silhouette_data(lv),
                bool(jacobian),
                R["r"],
                R["k"],
                R["cols"],
                R["J"],
                R["id"],
                R["n"],
            )
        else:
            dist, near = self._hull_nearest(verts)
            bsub = np.arange(0, len(verts), max(1, int(stride)), dtype=np.int64)
            if beyond is not None and beyond.any():  # the arm beyond the hull's cut: no rows
                dist[beyond] = 0.0
                bsub = bsub[~beyond[bsub]]
            K.hull_rows(
                verts,
                normals,
                self._vlink,
                int(stride),
                dist,
                near,
                self._bpts,
                bsub,
                C.HULL_OFFSET_VOXELS * float(self.hull.voxel_size_mm),
                self._chain,
                self._nchain,
                *cols,
                R["r"],
                R["k"],
                R["cols"],
                R["J"],
                R["id"],
                R["n"],
            )
        return frames, verts

    def _silhouette_data(self, lv):
        """The cameras' and one pyramid level's arrays (and the near plane ``NEAR_MM``), in the order
        the row kernels take them."""
        c = self._cams
        return (
            c["Rc"],
            c["tc"],
            c["intr"],
            c["dist"],
            NEAR_MM,
            c["centre"],
            lv["inv_f"],
            lv["mm_per_px"],
            lv["img_size"],
            lv["fields"],
            lv["f_off"],
            lv["f_size"],
            lv["f_org"],
            lv["cpts"],
            lv["cnrm"],
            lv["c_off"],
            C.OUTLINE_COS,
        )

    def _hull_nearest(self, verts):
        """(distance (v,) mm, nearest occupied point (v, 3)) from the hull's exact distance field."""
        from ...voxels.edt import _nearest

        g = self._hull_g
        dist = np.empty(len(verts))
        near = np.empty_like(verts)
        _nearest(
            verts, g["g0"], float(self.hull.voxel_size_mm), g["occ"], g["ax"], g["ay"], g["az"], dist, near
        )
        return dist, near

    def _prior_terms(self, q):
        """Prior residuals as (r (m,), J (m, P)) dense (a few dozen rows)."""
        rows, jac = [], []
        if self.dip_prior > 0:
            w = math.sqrt(self.dip_prior)
            for dip, pip in self._dip_pairs:
                j = np.zeros(self.P)
                j[dip], j[pip] = w, -w * 2.0 / 3.0
                rows.append(w * (q[dip] - 2.0 / 3.0 * q[pip]))
                jac.append(j)
        if self.contact_weight > 0 and len(self._contact.pair_a):
            frames = forward_nb(self.rig, q, self.base)
            axes, pivots = dof_axes_nb(self.rig, q, frames, self.base)
            r, J = self._contact.rows(frames, axes, pivots, C.CONTACT_FREE_MM, self.contact_weight, self.P)
            rows.extend(r)
            jac.extend(J)
        if self.coupling_weight > 0 and not getattr(self, "_search_depth", 0):
            w = self.coupling_weight
            for a, b in self._coupling_pairs:
                diff = q[a] - q[b]
                excess = abs(diff) - C.COUPLING_FREE_DEG
                if excess > 0:
                    j = np.zeros(self.P)
                    j[a], j[b] = w * math.copysign(1.0, diff), -w * math.copysign(1.0, diff)
                    rows.append(w * excess)
                    jac.append(j)
        if self.coupling_weight > 0 and not getattr(self, "_search_depth", 0):
            w = self.coupling_weight
            for abd, flex, lim_lo, lim_hi in self._abd_limits:
                a, f = q[abd], min(max(q[flex], 0.0), C.ABD_LOCK_FLEX_DEG) / C.ABD_LOCK_FLEX_DEG
                lim = lim_hi if a > 0 else lim_lo
                allowed = lim - (lim - C.ABD_FLEXED_DEG) * f
                excess = abs(a) - allowed
                if excess > 0:
                    j = np.zeros(self.P)
                    j[abd] = w * math.copysign(1.0, a)
                    if 0.0 < q[flex] < C.ABD_LOCK_FLEX_DEG:
                        j[flex] = w * (lim - C.ABD_FLEXED_DEG) / C.ABD_LOCK_FLEX_DEG
                    rows.append(w * excess)
                    jac.append(j)
        if self.prior_pose is not None and self.prior_weight > 0:
            w = math.sqrt(self.prior_weight)
            for k in range(self.rig.n_dofs):
                if k in self._root_rot:
                    continue
                j = np.zeros(self.P)
                j[k] = w
                rows.append(w * (q[k] - self.prior_pose[k]))
                jac.append(j)
        if not rows:
            return np.zeros(0), np.zeros((0, self.P))
        return np.array(rows), np.array(jac)

    def _reduce_rows(self, stage):
        """Per camera slot (JtJ, g, cost) of the rows in ``self._rows``, with the stage's kernels."""
        R = self._rows
        JtJ, g, cost = self._ne
        K.normal_equations(
            R["r"],
            R["k"],
            R["cols"],
            R["J"],
            R["n"],
            1.0,
            C.W_PULL,
            float(stage.cauchy),
            float(stage.cauchy_push),
            JtJ,
            g,
            cost,
        )
        return JtJ, g, cost

    def _normal_equations(self, q, s, stage, jacobian=True):
        """(cost, JtJ (P, P), g (P,)) at (q, s) for a stage; with ``jacobian=False`` the cost
        alone is right (JtJ and g hold the priors' terms only: rows without columns)."""
        self._rows_at(q, s, stage, jacobian)
        return self._equations(q, stage)

    def _rows_key_of(self, q, s, stage, theta=False) -> tuple:
        """What the row buffers' content depends on beyond the fit's fixed data: the point (q, s),
        the slack posing the model (``_theta``, None: the rigid model) and the stage's resolution,
        vertex stride and model subset (the Cauchy scales act in the reduction alone).
        ``theta``: that slack instead of ``_theta``."""
        theta = getattr(self, "_theta", None) if theta is False else theta
        th = None if theta is None else np.asarray(theta, np.float64).tobytes()
        return (np.asarray(q, np.float64).tobytes(), float(s), stage.factor, stage.stride, stage.subset, th)

    def _holds_rows(self, q, s, stage, jacobian=False) -> bool:
        """Does a row set hold the rows at (q, s) of ``stage`` (columns if ``jacobian``)? Made current."""
        key = self._rows_key_of(q, s, stage)
        if getattr(self, "_rows_key", None) == key and (self._rows_jac or not jacobian):
            return True
        spare = getattr(self, "_rows_spare", None)
        if spare is None or len(spare) < 4 or spare[1] != key or not (spare[2] or not jacobian):
            return False
        self._rows_spare = (self._rows, self._rows_key, self._rows_jac, self._rows_out)
        self._rows, self._rows_key, self._rows_jac, self._rows_out = spare
        return True

    def _equations(self, q, stage):
        """:meth:`_normal_equations` of the rows in the buffers (evaluated at q for the stage)."""
        JtJ, g, cost = self._reduce_rows(stage)
        A, b, c = JtJ.sum(axis=0), g.sum(axis=0), float(cost.sum())
        pr, pj = self._prior_terms(q)
        if len(pr):
            A = A + pj.T @ pj
            b = b + pj.T @ pr
            c += 0.5 * float(pr @ pr)
        return c, A, b

    def residuals(self, q, s=1.0, factor=1, stride=1, cauchy_mm=3.0, jacobian=True):
        """Dense residual rows and Jacobian at (q, s) (tests, diagnostics, the shape fit; with
        ``jacobian=False`` J is None).

        Returns
        -------
        r : (m,) float64, mm ; kind : (m,) int8 (0 push, 1 pull) ; J : (m, P) float64
            Columns per parameter (module doc of :mod:`~engine.solvers.lm.kernels_objective`:
            rotation columns per degree, the root's rotation columns as world-frame increments).
        ids : (m, 2) int64
            (camera slot, what the row measures; see ``silhouette_rows``), its vertex numbers the
            surface's whatever the stage's model subset or the arm's cut: rows of two evaluations
            with equal ids measure the same thing (finite differences, the shape fit's Jacobian).
        """
        self._rows_at(np.asarray(q, np.float64), float(s), Stage(factor, 0, cauchy_mm, stride, 1, 0.0))
        R = self._rows
        remap = R.get("rowv", ())
        r, kind, J, ids = [], [], [], []
        for c in range(len(R["n"])):
            n = int(R["n"][c])
            r.append(R["r"][c, :n].copy())
            kind.append(R["k"][c, :n].copy())
            what = R["id"][c, :n]
            if len(remap):  # the kernel's vertices were a subset: the surface's numbers
                nfull, rowv = remap[0], remap[1:]
                what = nfull * (what // len(rowv)) + rowv[what % len(rowv)]
            ids.append(np.column_stack([np.full(n, c), what]))
            if not jacobian:
                continue
            Jd = np.zeros((n, self.P + 1))
            cols = np.where(R["cols"][c, :n] < 0, self.P, R["cols"][c, :n])  # padding -> a spare column
            np.add.at(Jd, (np.repeat(np.arange(n), 12), cols.ravel()), R["J"][c, :n].ravel())
            J.append(Jd[:, : self.P])
        J = np.vstack(J) if jacobian else None
        return np.concatenate(r), np.concatenate(kind), J, np.vstack(ids)

    def apply_step(self, q, s, delta):
        """The pose after a parameter step ``delta`` (P,): root rotation increments applied in the
        world, everything clamped to its limits. Returns (q, s)."""
        rig = self.rig
        q = q.copy()
        finger = rig.dof_link != 0
        q[finger] = np.clip(q[finger] + delta[: rig.n_dofs][finger], rig.dof_min[finger], rig.dof_max[finger])
        M = forward_nb(rig, q, self.base)[0].copy()
        M[:3, 3] += delta[self._root_loc] @ self._root_loc_axes  # along the root's parent axes
        w = np.zeros(3)
        for k in self._root_rot:
            w[rig.dof_axis[k]] += math.radians(delta[k])
        M[:3, :3] = rotation_vector(w) @ M[:3, :3]
        q = set_root(rig, q, self.base, M, self._root_parent_inv)
        if self.estimate_scale:
            s = float(np.clip(s + delta[-1], *C.SCALE_BOUNDS))
        return q, s

    def _subset_cost(self, verts, normals, vlink, stage=None, vstride=1):
        """Objective of posed vertices alone at a stage (default the search's); no Jacobian."""
        stage = self._search_stage if stage is None else stage
        if self.mode == "silhouette":
            return K.silhouette_cost(
                verts,
                normals,
                vstride,
                *self._silhouette_data(self._levels[stage.factor]),
                1.0,
                C.W_PULL,
                float(stage.cauchy),
                float(stage.cauchy_push),
            )
        R = self._rows
        chain = np.zeros((self.rig.n_links, 12), np.int64) - 1
        nchain = np.zeros(self.rig.n_links, np.int64)
        dummy = (np.zeros(1, np.int64), np.zeros((1, 3)), np.zeros((1, 3)))
        dist, near = self._hull_nearest(verts)
        K.hull_rows(
            verts,
            normals,
            vlink,
            1,
            dist,
            near,
            self._bpts[::5].copy(),
            np.arange(len(verts), dtype=np.int64),
            0.0,
            chain,
            nchain,
            *dummy,
            R["r"],
            R["k"],
            R["cols"],
            R["J"],
            R["id"],
            R["n"],
        )
        return float(self._reduce_rows(stage)[2].sum())

    def _pose_cost(self, q, stage, s=1.0):
        """Objective at (q, s) for a stage, without the Jacobian (the search's quick score)."""
        frames, verts, normals = self._posed(q, s)
        k = stage.subset  # the stage's model subset and push stride: the rows of _normal_equations
        verts, normals, vlink = verts[::k], normals[::k], self._vlink_sub[k]
        beyond = self._arm_beyond(frames, verts, vlink)
        if beyond is not None and beyond.any():
            verts, normals, vlink = verts[~beyond], normals[~beyond], vlink[~beyond]
        c = self._subset_cost(
            np.ascontiguousarray(verts),
            np.ascontiguousarray(normals),
            np.ascontiguousarray(vlink),
            stage,
            max(1, stage.stride // k),
        )
        pr, _ = self._prior_terms(q)
        return c + 0.5 * float(pr @ pr)

    # -- another model on the same observations (the shape fit, engine.shape) ----------------------
    def use_model(self, rig, surface):
        """Evaluate a reshaped model from now on (:mod:`engine.shape`: the same DOFs and vertex
        links, other lengths and radii), keeping the prepared observations."""
        from .prepare import model_arrays

        same = rig.dof_names == self.rig.dof_names and surface.n_vertices == self.surface.n_vertices
        if not (same and np.array_equal(surface.link, self.surface.link)):
            raise ValueError("use_model: the model must have the same DOFs and vertex links")
        self.rig, self.surface = rig, surface
        self._nloc, self._chain, self._nchain = model_arrays(rig, surface, self.estimate_scale)
        self.__dict__.pop("_armcut", None)
        # the old model's rows forgotten, the second set's buffers kept (a 1-tuple: a free set; a set
        # is lent till its fit is collected: dropping it took 10-14 GB over one shape fit)
        self._cur = self._rows_key = None
        self._rows_spare = (s := getattr(self, "_rows_spare", None)) and (s[0],)

    def refine_from(self, q, factors=(1,), iters=6):
        """LM iterations from pose ``q`` at each prepared pyramid factor in turn (at most ``iters``
        each, stopping as a stage does); returns (pose, objective at the last factor)."""
        self._begin_track(np.asarray(q, np.float64), 1.0)
        stage = None
        for f in factors:
            stage = Stage(f, iters, C.CAUCHY_MM.get(f, 3.0), C.VERTEX_STRIDE.get(f, 1), 1, 0.0)
            self._cur = None
            self._lam = C.LAMBDA_START
            for _ in range(iters):
                if not self._lm_iteration(stage):
                    break
        if self._cur is None or self._cur_stage != stage:
            self._cur = self._normal_equations(self._q, self._s, stage)
            self._cur_stage = stage
        return self._q.copy(), float(self._cur[0])
