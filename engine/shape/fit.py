"""The shape fit: a person's hand shape from a few frames of a calibration motion, jointly with the
poses of those frames.

Owns :func:`fit_shape` and :class:`ShapeResult`. Units: mm and degrees; world = the cameras'
frame. The objective is the LM solver's own (:mod:`engine.solvers.lm.objective`: push every
vertex inside every silhouette, pull every sampled contour point onto the model's outline, Cauchy
on the pull), summed over the frames, plus a weak prior of the factors towards 1.0
(:data:`PRIOR_WEIGHT`), the factors bounded (:data:`engine.shape.model.BOUNDS`).

The calibration motion (what the user does in front of the cameras, about 2 s): the open hand,
fingers spread, held still for a moment, then closed slowly into a fist (thumb last, outside the
fingers). Open and spread shows every digit's length and thickness from the side and the palm's
width; the slow fist bends every joint, which shows where each segment ends.

The method (after Tkach et al. 2017, "Online generative model personalization for hand tracking":
shape and pose estimated jointly; there per frame, the estimates and their certainty accumulated
over time as an iterated Kalman filter does, here over a batch of calibration frames at once):

1. the frames are tracked with the base rig at the given (or estimated) hand length
   (:class:`engine.tracking.sequence.SequenceJob`); up to ``max_frames`` that are not lost, spread
   over the motion, are kept;
2. Levenberg-Marquardt on the 45 factors (:meth:`engine.shape.model.HandShape.names`; a link's own
   thickness under a prior :data:`LINK_PRIOR` times the others'): the residual rows of every frame
   at the current poses, their Jacobian in the pose (analytic, the solver's) and in the factors
   (central differences on a surface of fixed topology, :func:`engine.shape.model.reshaped_surface`);
   each frame's pose is eliminated (Schur complement: a shape step is judged with the poses free
   to follow it, DOFs at a joint limit held); after a step every frame's pose is refitted from
   where it was (warm start) and the step is kept if the summed objective fell;
3. coarse to fine (:data:`SCHEDULE`): the silhouettes at 1/4, 1/2, then full resolution, with
   the LM's Cauchy scales of those levels (12, 6, 3 mm: segments 10 % off are still pulled); the
   distal phalanges' lengths are held at 1/4 resolution (:data:`COARSE_HELD`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import HandHullError
from ..model.rig import Rig
from ..model.surface import build_surface
from . import model as M

#: At least this many calibration frames (the open hand and two stages of the fist).
MIN_FRAMES = 3
#: Frames used by the shape step at most (spread over the motion): each costs one residual
#: evaluation per factor per iteration.
MAX_FRAMES = 8
#: Weak prior of the factors towards 1.0, mm^2 per unit factor^2 per frame: a 5 % deviation costs
#: about what one mm of outline misfit along 4 contour points does.
PRIOR_WEIGHT = 400.0
#: The prior of a link's own thickness factor (on top of its digit's) is this many times
#: PRIOR_WEIGHT: a segment departs from its digit's thickness only where its outline says so.
LINK_PRIOR = 6.0
#: The prior of the segment lengths is this many times PRIOR_WEIGHT.
LENGTH_PRIOR = 1.0
#: Finite-difference step of the factors, each side of a central difference (one side shorter where
#: a bound is within a step): the rows are kinked where an outline vertex appears or a push row
#: starts, so one side's secant is biased (on a training subject with a forearm the forward and the
#: backward ones differed in sign, and the fit stopped 17 % above the objective of the true shape).
#: 2 %: about 0.5-1 mm on a phalanx, the scale of the outline sampling (a secant over the matching
#: of contour points to outline vertices, which a smaller step sees as steps).
DIFF_STEP = 0.02
#: The shape's LM iterations per pyramid factor, coarse to fine (the coarse levels' wider Cauchy
#: scales pull segments that are 10 % off from afar), and the pose iterations of each frame's refit
#: after a shape step.
SCHEDULE = ((4, 4), (2, 4), (1, 8))
POSE_ITERS = 6
#: Pyramid factors at which the distal phalanges' lengths are held: at 1/4 resolution a thin
#: fingertip is a pixel or two across and the coarse objective shortens it (the distal factors went
#: to their lower bound, 15-17 % short, on training subjects); the finer levels set them.
COARSE_HELD = (4,)
#: Damping of a rejected shape step: the damping grows by LAMBDA_UP, at most STEP_TRIES steps per
#: iteration, and never falls below LAMBDA_MIN. The objective along the lengths is nearly flat and
#: its Gauss-Newton model poor (the poses refitted after a step, the rows kinked): after a run of
#: accepted steps the damping was at its old floor (1e-7) and four tries growing it by 4 ended at
#: 2.6e-5, still the undamped step, so the fit stopped where the first rejection came (on a
#: training organic subject 0.3 % above the objective of its true lengths, 4-8 % off on 6 links).
#: Measured against that rule (session 12, training seeds 5, 7, 11): the organic fits end a little
#: lower (4 of 6, e.g. 1.658 -> 1.656 mm^2), the capsule fits where they did; lengths and poses
#: about the same (organic: 55 against 56 of 114 links beyond 3 %).
STEP_TRIES = 6
LAMBDA_UP = 10.0
LAMBDA_MIN = 1e-5
#: Stop when an accepted step lowers the objective by less than this fraction.
STOP_REL = 1e-4


@dataclass
class ShapeResult:
    """What :func:`fit_shape` returns.

    Attributes
    ----------
    shape : HandShape
    rig : Rig
        The fitted rig (with the forearm when the fit had it).
    poses : list of (d,) float64
        The used frames' poses of ``rig``.
    frames : tuple of int
        Indices (into the frames given) of the frames used.
    cost_start, cost : float
        Objective per observed contour point (mm^2, full resolution) with the base rig and with
        the fitted shape, mean over the used frames.
    lost : list of bool
        Per used frame: the fitted rig's fit looks lost there (the LM's own rule).
    iterations : int ; time_s : float
    """

    shape: M.HandShape
    rig: Rig
    poses: list
    frames: tuple
    cost_start: float
    cost: float
    lost: list = field(default_factory=list)
    iterations: int = 0
    time_s: float = 0.0

    def factors(self) -> dict:
        """Parameter name -> factor."""
        return dict(zip(M.HandShape.names(self.shape.base), self.shape.vector()))

    def summary(self) -> str:
        """A few lines for a terminal: hand length, the factors, the fit quality."""
        from ..synth.subjects import measured_hand_length

        s, f = self.shape, self.factors()
        digits = ("thumb", "index", "middle", "ring", "little")
        lines = [
            f"hand length {measured_hand_length(self.rig):.1f} mm (wrist crease to middle tip; rig "
            f"hand_length_mm {s.hand_length_mm:.1f}), palm width x{s.palm_width:.3f}, palm "
            f"thickness x{s.thickness.get('palm', 1.0):.3f}"
        ]
        for d in digits:
            segs = " ".join(
                f"{k.split('.')[2]} x{v:.3f}" for k, v in f.items() if k.startswith(f"length.{d}.")
            )
            own = " ".join(
                f"{k.split('.')[2]} x{s.link_thickness(k[10:]):.3f}"
                for k in f
                if k.startswith(f"thickness.{d}.")
            )
            lines.append(f"  {d:<6} length {segs}; thickness x{s.thickness.get(d, 1.0):.3f} ({own})")
        lines.append(
            f"fit: {len(self.frames)} frames, {self.iterations} iterations in {self.time_s:.1f} s; objective "
            f"{self.cost_start:.3f} -> {self.cost:.3f} mm^2 per contour point; "
            f"{sum(self.lost)} of {len(self.lost)} frames look lost"
        )
        return "\n".join(lines)


def _check_frames(frames_masks, cameras):
    if not isinstance(frames_masks, (list, tuple)) or len(frames_masks) < MIN_FRAMES:
        n = len(frames_masks) if isinstance(frames_masks, (list, tuple)) else 0
        raise HandHullError(
            f"the shape fit needs at least {MIN_FRAMES} frames of the calibration motion, got {n}"
        )
    for k, masks in enumerate(frames_masks):
        if not isinstance(masks, (list, tuple)) or len(masks) != len(cameras):
            raise HandHullError(f"frame {k}: give one mask per camera ({len(cameras)})")


class _Frames:
    """The used frames' evaluators (one LM fit each, observations prepared once) and poses."""

    def __init__(self, evaluators, poses):
        self.ev, self.q = evaluators, [np.array(q, np.float64) for q in poses]

    def use(self, rig, surface):
        for ev in self.ev:
            ev.use_model(rig, surface)

    def refit(self, rig, surface, factor, iters=POSE_ITERS):
        """Refit every pose from its current value; returns (new poses, summed objective)."""
        self.use(rig, surface)
        out, total = [], 0.0
        for ev, q in zip(self.ev, self.q):
            q2, c = ev.refine_from(q, (factor,), iters)
            out.append(q2)
            total += c
        return out, total

    def rows(self, k, factor, jacobian=True):
        """(residuals, keys, kinds, pose Jacobian or None) of frame k at its pose with the current
        model; a key names what its row measures (camera, push vertex or pull contour point)."""
        from ..solvers.lm import config as C

        ev = self.ev[k]
        stride = C.VERTEX_STRIDE.get(factor, 1)
        r, kind, J, ids = ev.residuals(self.q[k], 1.0, factor, stride, jacobian=jacobian)
        nv = ev.surface.n_vertices
        what = np.where(kind == 0, ids[:, 1], ids[:, 1] // nv)  # push: the vertex; pull: the point
        keys = (ids[:, 0] * 2 + kind) * (1 << 40) + what
        return r, keys, kind, J, ids[:, 1]


class _Shape:
    """Factors -> (rig, reshaped surface) on the reference topology."""

    def __init__(self, hand_length_mm, base, side, forearm):
        self.L0, self.base, self.side, self.forearm = float(hand_length_mm), base, side, forearm
        self.ref_rig = M.HandShape(self.L0, base=base).rig(side, forearm)
        self.ref_surface = build_surface(self.ref_rig)
        self.lo, self.hi = M.HandShape.bounds(base)

    def shape(self, x):
        return M.HandShape.from_vector(x, self.L0, self.base)

    def model(self, x):
        rig = self.shape(x).rig(self.side, self.forearm)
        return rig, M.reshaped_surface(self.ref_rig, self.ref_surface, rig)


def _colours(names, rig, surface):
    """Groups of parameters perturbed together (each moves the vertices of another digit, or the
    palm's: a row's change is its vertex's digit's), and the group of every vertex."""
    groups = {d: k for k, d in enumerate((*M.DIGITS, "palm"))}
    vgroup = np.array([groups.get(rig.link_names[L].split(".")[0], groups["palm"]) for L in surface.link])
    colours = {}
    for p, n in enumerate(names):
        kind, _, key = n.partition(".")
        if kind == "length":  # the digit's k-th link
            digit = key.split(".")[0]
            rank = [m for m in names if m.startswith(f"length.{digit}.")].index(n)
            colours.setdefault(("length", rank), {})[groups[digit]] = p
        elif kind == "thickness" and "." in key:  # a link's own: the digit's k-th link
            digit = key.split(".")[0]
            rank = [m for m in names if m.startswith(f"thickness.{digit}.")].index(n)
            colours.setdefault(("link_thickness", rank), {})[groups[digit]] = p
        elif kind == "thickness":
            colours.setdefault(("thickness",), {})[groups[key]] = p
        else:  # the palm's width moves every digit: alone
            colours[(n,)] = {None: p}
    return list(colours.values()), vgroup


def _jacobian(shape, frames, x, factor):
    """Per frame (r, w, Jq, Js) at the current poses: residuals, IRLS weights, pose and shape
    Jacobians. The shape's are central differences (:data:`DIFF_STEP`) of the rows matched by what
    they measure, with the parameters of different digits perturbed together (:func:`_colours`)."""
    from ..solvers.lm import config as C

    c = C.CAUCHY_MM.get(factor, 3.0)
    frames.use(*shape.model(x))
    names = M.HandShape.names(shape.base)
    colours, vgroup = _colours(names, shape.ref_rig, shape.ref_surface)
    nv = len(vgroup)
    base = [frames.rows(k, factor) for k in range(len(frames.q))]
    rowgroup = [vgroup[b[4] % nv] for b in base]
    Js = [np.zeros((len(b[0]), len(x))) for b in base]

    def matched(k, r0, keys0, kind0):  # frame k's rows at the current model, in the order of keys0
        r1, keys1, _, _, _ = frames.rows(k, factor, jacobian=False)
        order = np.argsort(keys1)
        pos = np.minimum(np.searchsorted(keys1[order], keys0), len(keys1) - 1)
        found = keys1[order][pos] == keys0
        v = np.where(kind0 == 0, 0.0, r0)  # a push row gone: inside now (0); a pull row: unchanged
        v[found] = r1[order][pos[found]]
        return v

    for colour in colours:
        # central differences (a vertex crossing an outline makes the rows kinked: one side's secant
        # alone is biased), each side shortened to the bound where one is within a step
        ps = np.array(list(colour.values()))
        up = np.minimum(DIFF_STEP, shape.hi[ps] - x[ps])
        down = np.minimum(DIFF_STEP, x[ps] - shape.lo[ps])
        vs = []
        for side in (up, -down):
            h = np.zeros(len(x))
            h[ps] = side
            frames.use(*shape.model(x + h))
            vs.append([matched(k, r0, keys0, kind0) for k, (r0, keys0, kind0, _, _) in enumerate(base)])
        for k in range(len(base)):
            d = vs[0][k] - vs[1][k]
            for (g, p), span in zip(colour.items(), up + down):
                rows = slice(None) if g is None else rowgroup[k] == g
                Js[k][rows, p] = d[rows] / span
    out = []
    for (r, _, kind, Jq, _), J in zip(base, Js):
        w = np.where(kind == 1, 1.0 / (1.0 + (r / c) ** 2), 1.0)
        out.append((r, w, Jq, J))
    return out


def _schur_step(shape, frames, parts, x, lam, prior, held=None):
    """The damped shape step with every frame's pose eliminated (DOFs at a limit held; the
    factors where ``held`` (p,) bool is true held too)."""
    n = len(x)
    A = np.zeros((n, n))
    b = np.zeros(n)
    for (r, w, Jq, Js), ev, q in zip(parts, frames.ev, frames.q):
        rig = ev.rig
        free = (rig.dof_link == 0) | ((q > rig.dof_min + 1e-6) & (q < rig.dof_max - 1e-6))
        Jq = Jq[:, free]
        Hqq = Jq.T @ (w[:, None] * Jq)
        Hqq += np.diag(1e-3 * np.diag(Hqq) + 1e-6)
        Hqs = Jq.T @ (w[:, None] * Js)
        gq, gs = Jq.T @ (w * r), Js.T @ (w * r)
        A += Js.T @ (w[:, None] * Js) - Hqs.T @ np.linalg.solve(Hqq, Hqs)
        b += gs - Hqs.T @ np.linalg.solve(Hqq, gq)
    A += np.diag(prior)
    b += prior * (x - 1.0)
    d = np.maximum(np.diag(A), 1e-9)
    free = np.ones(n, bool) if held is None else ~np.asarray(held, bool)
    step = np.zeros(n)
    Af = (A + lam * np.diag(d))[np.ix_(free, free)]
    step[free] = np.linalg.solve(Af, -b[free])
    return np.clip(x + step, shape.lo, shape.hi)


def _start(frames_masks, cameras, base, side, hand_length_mm, forearm, poses, level):
    """The start: hand length, the tracked poses of every frame and which of them are lost."""
    from ..model.rig import load_rig
    from ..solvers import fit
    from ..tracking.sequence import SequenceJob
    from ..voxels.carve import carve

    if hand_length_mm is None:  # the hand's size from the first frame (one scale of the rig)
        rig = load_rig(base, side=side, forearm=forearm)
        hull = carve(frames_masks[0], cameras, level=level)
        # from rest, the search and the refinement estimating the scale with the pose
        res = fit(hull, rig, masks=frames_masks[0], cameras=cameras, estimate_scale=True)
        hand_length_mm = res.hand_length_mm
    rig0 = M.HandShape(float(hand_length_mm), base=base).rig(side, forearm)
    if poses is not None:
        if len(poses) != len(frames_masks):
            raise HandHullError(f"give one start pose per frame ({len(frames_masks)}), got {len(poses)}")
        poses = [np.asarray(q, np.float64) for q in poses]
        for q in poses:
            if q.shape != (rig0.n_dofs,):
                raise HandHullError(f"a start pose has shape {q.shape}; the rig needs ({rig0.n_dofs},)")
            rig0.check_limits(q)
        return float(hand_length_mm), poses, [False] * len(poses)
    job = SequenceJob(rig0, cameras, lambda k: frames_masks[k], range(len(frames_masks)), level=level)
    while job.step():
        pass
    recs = job.result().records
    return float(hand_length_mm), [r.pose for r in recs], [bool(r.lost) for r in recs]


def fit_shape(
    frames_masks,
    cameras,
    *,
    base="hand31",
    side="R",
    hand_length_mm=None,
    forearm=False,
    poses=None,
    level=8,
    max_frames=MAX_FRAMES,
    schedule=SCHEDULE,
    prior_weight=PRIOR_WEIGHT,
    progress=None,
) -> ShapeResult:
    """Estimate the hand's shape from frames of the calibration motion (module doc).

    Parameters
    ----------
    frames_masks : list of list of (h, w) arrays
        Per frame, one mask per camera (255 or any non-zero = hand), in motion order.
    cameras : list of Camera
    base : str
        The base rig file (name in ``rigs/`` or path); its factors are 1.0.
    side : {"R", "L"}
    hand_length_mm : float, optional
        The base rig's ``hand_length_mm`` to start from; None estimates it on the first frame.
    forearm : bool
        Fit with the rig's forearm (a bare arm in the pictures); it is not reshaped.
    poses : list of (d,) float64, optional
        Start poses of the frames (of the base rig at that hand length); None tracks the frames.
    level : int
        Octree level of the carving (the tracking's initialisation).
    max_frames : int
        Frames used by the shape step, spread over the motion (the lost ones left out).
    schedule : sequence of (pyramid factor, iterations)
        The shape's LM iterations per pyramid factor (4, 2 or 1), coarse to fine.
    prior_weight : float
        Prior towards 1.0, mm^2 per unit factor^2 per frame.
    progress : callable, optional
        ``progress(iteration, objective)`` after every shape iteration.
    """
    from ..solvers.lm.fit import LMFit
    from ..solvers.lm.lost import lost_measures, verdict
    from ..voxels.carve import carve

    t0 = time.perf_counter()
    if not isinstance(cameras, (list, tuple)) or not cameras:
        raise HandHullError("no cameras given")
    _check_frames(frames_masks, cameras)
    if (
        isinstance(max_frames, bool)
        or not isinstance(max_frames, (int, np.integer))
        or max_frames < MIN_FRAMES
    ):
        raise HandHullError(f"max_frames must be an integer >= {MIN_FRAMES}, got {max_frames!r}")
    schedule = tuple((int(f), int(n)) for f, n in schedule)
    if not schedule or any(f not in (1, 2, 4) or n < 0 for f, n in schedule):
        raise HandHullError(
            f"schedule must be (pyramid factor 1, 2 or 4, iterations >= 0) pairs: {schedule!r}"
        )
    if not (isinstance(prior_weight, (int, float)) and np.isfinite(prior_weight) and prior_weight >= 0):
        raise HandHullError(f"prior_weight must be a number >= 0, got {prior_weight!r}")
    L0, start, lost = _start(frames_masks, cameras, base, side, hand_length_mm, forearm, poses, level)
    good = [k for k in range(len(start)) if not lost[k]]
    if len(good) < MIN_FRAMES:
        raise HandHullError(
            f"only {len(good)} of {len(start)} calibration frames could be tracked (the others look "
            f"lost); the shape fit needs {MIN_FRAMES}: check the masks and the motion"
        )
    used = [good[int(i)] for i in np.unique(np.linspace(0, len(good) - 1, int(max_frames)).round())]
    shape = _Shape(L0, base, side, forearm)
    evs = []
    for k in used:
        hull = carve(frames_masks[k], cameras, level=level)
        evs.append(
            LMFit(
                hull,
                shape.ref_rig,
                init=start[k],
                surface=shape.ref_surface,
                masks=frames_masks[k],
                cameras=cameras,
                search="never",
                pyramid=(4, 2, 1),
                tracking_iters={4: 1, 2: 1, 1: 1},  # every level prepared
                dip_prior=0.0,  # the shape from the silhouettes alone: a DIP prior would bend lengths
            )
        )
    frames = _Frames(evs, [start[k] for k in used])
    n_contour = sum(int(ev._levels[1]["c_off"][-1]) for ev in evs)
    kinds = np.array(M.HandShape.kinds(base))
    prior = (
        float(prior_weight)
        * len(used)
        * np.select([kinds == "link_thickness", kinds == "length"], [LINK_PRIOR, LENGTH_PRIOR], 1.0)
    )
    x = np.ones(len(shape.lo))

    def total(x, factor):
        q, c = frames.refit(*shape.model(x), factor)
        return q, c + 0.5 * float((prior * (x - 1.0) ** 2).sum())

    frames.q, cost = total(x, 1)
    cost_start = cost / max(n_contour, 1)
    lam, it = 1e-3, 0
    names = M.HandShape.names(base)
    distal = np.array([n.startswith("length.") and n.endswith(".dist") for n in names])
    for factor, n_iter in schedule:
        lam = 1e-3
        held = distal if factor in COARSE_HELD else None
        for _ in range(n_iter):
            # the poses refitted at this shape first: a step is credited only with what it changes
            frames.q, cost = total(x, factor)
            parts = _jacobian(shape, frames, x, factor)
            it += 1
            rel = 0.0
            for _ in range(STEP_TRIES):
                x2 = _schur_step(shape, frames, parts, x, lam, prior, held)
                q2, c2 = total(x2, factor)
                if c2 < cost:
                    rel = (cost - c2) / max(cost, 1e-12)
                    x, frames.q, cost = x2, q2, c2
                    lam = max(lam / 3.0, LAMBDA_MIN)
                    break
                lam *= LAMBDA_UP
            if progress is not None:
                progress(it, cost)
            if rel < STOP_REL:
                break
    rig, surface = shape.model(x)
    frames.q, cost = frames.refit(rig, surface, 1, 2 * POSE_ITERS)
    looks_lost = [bool(verdict(lost_measures(ev, q, 1.0))) for ev, q in zip(frames.ev, frames.q)]
    out_shape = shape.shape(x)
    return ShapeResult(
        shape=out_shape,
        rig=out_shape.rig(side, forearm),
        poses=list(frames.q),
        frames=tuple(used),
        cost_start=float(cost_start),
        cost=float(cost / max(n_contour, 1)),
        lost=looks_lost,
        iterations=it,
        time_s=time.perf_counter() - t0,
    )
