"""Pieces every fitting solver shares: joints, related-vertex sets, the fit result, input checks.

The arm (a rig loaded with its forearm, ``rig.arm``) leaves the pictures, and the visual hull is
cut where it leaves any camera's frustum (or where a sleeve hides it): :class:`ArmCut` says which
arm vertices lie beyond the hull's reach along the arm, so that no solver pushes them towards it
or counts them as outside. Fit quality is the hand's (:func:`engine.model.surface.hand_vertices`).

A *joint* is a link with rotation DOFs (``index.mp`` = link ``index.prox``); its *related
vertices* are the surface vertices on that link and every link distal to it (the paper's V).
The *convergence ratio* of a joint is related vertices inside the hull / related vertices.

Imports run one way: the solvers import this module, never the reverse; choosing a solver by name
is :mod:`engine.solvers` (``make_fit``, ``fit``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import HandHullError
from ..model.rig import Rig
from ..model.surface import Surface

GLOBAL = "global"
#: An arm vertex farther along its link's axis than every hull point plus this (mm) is beyond the
#: hull's cut (:class:`ArmCut`): a voxel's diagonal and an oblique cut's spread at level 6-9.
ARM_CUT_MARGIN_MM = 10.0
#: The hull's reach is taken over about this many of its voxel centres, evenly subsampled (the
#: octree lists neighbours together, so the gaps stay a few voxels: well within the margin).
ARM_CUT_POINTS = 4000


class ArmCut:
    """Which vertices of the arm links lie beyond the hull's reach along the arm (a rule, not a fit).

    For each arm link (head ``p``, axis ``y`` posed), an arm vertex ``v`` is *beyond the cut* when
    ``(v - p) . y > max over the hull of (x - p) . y + ARM_CUT_MARGIN_MM``: the hull ends there,
    because the arm left a camera's picture, the root cube, or is not there at all (a sleeve, a
    crop). The maximum over the hull is taken over the convex hull's vertices of ARM_CUT_POINTS of
    its voxel centres (a few hundred points). Units: mm, world frame.

    Parameters
    ----------
    rig : Rig ; surface : Surface ; hull : Hull
    """

    def __init__(self, rig: Rig, surface: Surface, hull, margin_mm: float = ARM_CUT_MARGIN_MM):
        self.links = np.flatnonzero(np.asarray(rig.arm))
        self.margin = float(margin_mm)
        self.active = len(self.links) > 0 and len(hull.ijk) > 0
        self.link = np.asarray(surface.link)
        if not self.active:
            return
        h = float(hull.voxel_size_mm)
        ijk = hull.ijk[:: max(1, len(hull.ijk) // ARM_CUT_POINTS)]  # evenly: within the margin
        pts = np.asarray(hull.origin_mm) + (ijk + 0.5) * h
        try:
            from scipy.spatial import ConvexHull

            self.points = np.ascontiguousarray(pts[ConvexHull(pts).vertices])
        except Exception:  # degenerate (flat) hulls: every voxel centre
            self.points = np.ascontiguousarray(pts)
        self.margin += 0.5 * h * math.sqrt(3.0)  # voxel centres, not their cubes

    def beyond(self, frames, verts, link=None) -> np.ndarray | None:
        """(v,) bool: the arm vertices beyond the cut at posed ``frames`` (n, 4, 4) and ``verts``
        (v, 3) (the surface's vertices, or a subset of them on links ``link`` (v,)); None when the
        rig has no arm (nothing is ever beyond)."""
        if not self.active:
            return None
        link = self.link if link is None else np.asarray(link)
        out = np.zeros(len(verts), bool)
        for L in self.links:
            p, y = frames[L, :3, 3], frames[L, :3, 1]
            y = y / np.linalg.norm(y)
            reach = float(((self.points - p) @ y).max()) + self.margin
            on = link == L
            out[on] = (verts[on] - p) @ y > reach
        return out


@dataclass(frozen=True, eq=False)
class JointSets:
    """Joint bookkeeping derived from a rig (none of it written by hand).

    Attributes
    ----------
    names : tuple of str
        ``"global"`` first (the root's 6 DOFs), then one per jointed link (``"index.mp"``).
    link : (j,) int64
        The link each joint moves (0 for global).
    dof_joint : (d,) int64
        Joint of every DOF.
    descendant : (n, n) bool
        ``descendant[a, b]``: link b is a or lies distal to a.
    related : (j, v) bool
        Related vertices of each joint (all vertices for global).
    """

    names: tuple
    link: np.ndarray
    dof_joint: np.ndarray
    descendant: np.ndarray
    related: np.ndarray


def joint_sets(rig: Rig, surface: Surface) -> JointSets:
    n = rig.n_links
    desc = np.eye(n, dtype=bool)
    for i in range(n - 1, 0, -1):  # parents come before children: sweep from the leaves
        desc[rig.parents[i]] |= desc[i]
    names, links = [GLOBAL], [0]
    dof_joint = np.zeros(rig.n_dofs, np.int64)
    for k, name in enumerate(rig.dof_names):
        link = int(rig.dof_link[k])
        if link == 0:
            continue
        jname = name.rsplit(".", 1)[0]
        if jname not in names:
            names.append(jname)
            links.append(link)
        dof_joint[k] = names.index(jname)
    links = np.array(links, np.int64)
    related = desc[links].take(surface.link, axis=1)  # = desc[links][:, surface.link], 2x faster
    related[0] = True
    return JointSets(tuple(names), links, dof_joint, desc, related)


@dataclass
class FitResult:
    """What a fit returns.

    Attributes
    ----------
    pose : (d,) float64
        Estimated DOF vector (degrees / mm), within the rig's limits.
    iterations : int
    time_s : float
        Wall time of the fit itself (carving excluded).
    converged : bool
        Stopped by its own criterion rather than the iteration cap.
    outside_fraction : float
        Surface vertices outside the hull at the end.
    history : dict of arrays
        ``outside`` (it,) int, ``ratio`` (it, j) float, ``angles`` (it, d) float: the state
        *before* each iteration, plus the final state as the last row.
    joint_names : tuple of str
    solver : str
    stop_reasons : dict
        Per DOF name, why it stopped (``"inside"``, ``"limit"``, ``"oscillation"``, ``"running"``).
    lost : bool
        The fit's own verdict: its quality says it did not find the hand (the LM on silhouettes:
        :mod:`engine.solvers.lm.lost`; a fit of the hull alone: :func:`hull_lost`). A lost
        result is still the best pose the solver found, never a silent one: the pose file and
        ``poses.jsonl`` carry ``"lost": true`` and the command line warns.
    lost_reason : str
        Why, in a few words with the measured values (``""`` when not lost).
    fitted_to : {"hull", "silhouettes"}
        What the fit explained: the voxel hull, or the masks themselves (the LM with masks).
    """

    pose: np.ndarray
    iterations: int
    time_s: float
    converged: bool
    outside_fraction: float
    history: dict
    joint_names: tuple
    solver: str
    stop_reasons: dict = field(default_factory=dict)
    lost: bool = False
    lost_reason: str = ""
    fitted_to: str = "hull"

    def warning(self, frame=None) -> str:
        """The one-line warning of a lost fit (:func:`lost_warning`), ``""`` when not lost."""
        return lost_warning(self.lost_reason, frame) if self.lost else ""

    def stats(self) -> dict:
        return {
            "solver": self.solver,
            "iterations": self.iterations,
            "time_ms": round(1000 * self.time_s, 3),
            "converged": self.converged,
            "outside_fraction": round(self.outside_fraction, 6),
        }


def lost_warning(reason: str, frame=None) -> str:
    """The one-line warning the command line prints for a fit that looks lost."""
    where = "" if frame is None else f"frame {int(frame)}: "
    why = f" ({reason})" if reason else ""
    return f"warning: {where}the fit looks lost{why}; check the masks and cameras"


def hull_lost(hull, rig: Rig, surface: Surface, frames) -> str:
    """The verdict of a fit of the hull alone: the tracker's hull rule at its defaults
    (:func:`engine.tracking.quality.is_lost`: share of the hand's surface outside the hull, RMS
    distance to it; the forearm's vertices are not counted). Returns the reason, ``""`` when the fit
    does not look lost.

    frames : (n_links, 4, 4) float64, the posed link frames in the world (mm).
    """
    from ..model.surface import hand_only
    from ..tracking.quality import fit_quality, is_lost

    outside, residual = fit_quality(hull, hand_only(rig, surface), frames)
    if not is_lost(outside, residual):
        return ""
    return f"{100 * outside:.1f} % of the hand's surface outside the voxel model, {residual:.2f} mm RMS"


def check_fit_inputs(hull, rig: Rig, init):
    """Refuse an empty hull, a bad init pose, or a hull that does not overlap the hand's volume."""
    if getattr(hull, "is_empty", False) or len(hull.ijk) == 0:
        raise HandHullError(
            "the voxel model is empty: the hand is not seen by every camera (check the masks are "
            "not blank and the cameras look at the hand)"
        )
    q = rig.zero_pose() if init is None else np.asarray(init, dtype=np.float64)
    if q.shape != (rig.n_dofs,):
        raise HandHullError(f"init pose has shape {q.shape}; rig {rig.name} needs ({rig.n_dofs},)")
    rig.check_limits(q)
    return q.copy()


def check_frame_overlap(hull, vertices, what="the initial hand", bounds=None):
    """The hull and the posed hand must share space, or the fit cannot see the hand at all
    (``bounds``: ``hull.bounds_mm()`` when the caller has it already)."""
    lo, hi = hull.bounds_mm() if bounds is None else bounds
    # column by column: a reduction over axis 0 of an (n, 3) array is 10x slower
    vlo = np.array([vertices[:, a].min() for a in range(3)])
    vhi = np.array([vertices[:, a].max() for a in range(3)])
    gap = np.maximum(0.0, np.maximum(lo - vhi, vlo - hi))
    if np.linalg.norm(gap) > 0.5 * np.linalg.norm(vhi - vlo):
        raise HandHullError(
            f"{what} (bounds {np.round(vlo).tolist()}..{np.round(vhi).tolist()} mm) is far from the voxel "
            f"model ({np.round(lo).tolist()}..{np.round(hi).tolist()} mm): the rig and the cameras are not "
            "in the same world frame; pass an init pose near the hand (global.tx/ty/tz) or fix the "
            "calibration"
        )
