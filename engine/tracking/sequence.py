"""Sequences: track a hand frame to frame from mask sequences.

Owns :class:`SequenceJob` (steppable: one piece of work per ``step()``) and the lost-frame
recovery; the records and the ``poses.jsonl`` format are :mod:`engine.tracking.records`'. Units
are the engine's (mm, degrees), the world frame is the cameras'. This is the one tracker: the
``track`` command, the benchmarks and Blender's *Estimate Range* (which keys each record from
``on_record``) all drive it.

Per frame: load the masks (``<folder>/<camera name>/<frame:06d>.png``, or any callable
``frame -> masks``), carve the hull (with ``read_ahead`` the next frame's masks are read and
carved on a thread while this one is fitted, the same hull, and the LM's silhouette pyramid of
the predicted fit prepared there), fit the rig from the previous frame's estimate (the first
frame from ``init`` or the rest pose) or, once two frames in a row were not lost, from the
constant-velocity prediction ``2 q[t-1] - q[t-2]`` within the joint limits (``predict``; the
record's ``init`` ``"predicted"``) with a short schedule (:data:`PREDICTED_ITERS`, ``_FEW``). A
frame's fits share the pyramid, without history (``LMFit``'s). A ``step()`` carves one frame or
runs one solver iteration, so a UI can step the job from a timer and cancel between steps.
The fit's quality (``outside_fraction``, ``residual_mm``) and the comparison of two fits are
:mod:`engine.tracking.quality`'s; a solver's own residual, when its result has a ``residual`` or
``cost`` attribute (the LM's objective), is kept as ``fit_residual``.

The lost rule, one per frame (the record's ``lost``): a fit of the silhouettes (the LM with masks)
is lost when its own verdict says so (:attr:`engine.solvers.base.FitResult.lost`, the rule of
:mod:`engine.solvers.lm.lost`, the same that ``python -m engine fit`` and Blender report); a fit of
the hull alone (the torque method, ``silhouettes=False``) when the hull rule
(:func:`engine.tracking.quality.is_lost`) says so at this job's ``lost_outside`` and
``lost_residual_mm``. The hull rule is not applied to silhouette fits: a hand thinner than the rig
leaves several per cent of a correct fit outside the hull.

The solver gets the frame's masks and cameras too (``silhouettes="auto"`` or ``True``, the
default; the LM fits them, the torque method ignores them); ``False`` fits the hull only.

A lost frame is re-fitted from the previous frame's pose first when its fit started from the
prediction (with the LM's default schedule), then from the other starts ``recovery`` allows
(``"last_good"``, the default: the last frame that was not lost, then the rest fingers at the
previous global pose; ``"rest"``: only the latter; ``"none"``), and with the LM on silhouettes
last its global search from the rest pose (:mod:`engine.solvers.lm`, given at least
:data:`RECOVERY_MIN_ITER` iterations; not when the frame's fit started at the rest pose: that
fit was the search, widened already if it looked lost), until one is not lost; the best fit is
kept (one that is not lost, then :func:`engine.tracking.quality.better`). The record says
whether the frame was ``lost`` after that and whether a re-fit ``recovered`` it.

The forearm (``forearm``): None tracks ``rig`` as given; ``"on"``, ``"off"`` or ``"auto"``
make the job's rig (:attr:`SequenceJob.rig`) ``rig`` with or without its forearm by the rule of
:func:`engine.capture.border.forearm_rig`, decided once on the first frame's masks (``auto``:
on when they run out of the pictures as an arm does), as ``python -m engine track --forearm``
and Blender's *Estimate* do. ``init`` is then moved onto that rig by DOF name
(:func:`engine.model.pose.convert_pose`: wrist DOFs it lacks are 0).

The LM's shape slack (:mod:`engine.solvers.lm.slack`) is the same person's from frame to frame:
the job carries it (:class:`~engine.tracking.frame.SlackCarry`, :attr:`SequenceJob.slack`). The
first fit estimates it from 0 (the full stage); every later fit with a start pose (tracked or
re-fit; not the global search) poses the model with the slack of the last frame that was not
lost and refines it in a short stage (``slack_start``). A new job starts without it, so every
chunk of a take (:mod:`engine.batch`) and every bridge starts from 0: a chunk's frames depend on
its own spec alone.

Filtering (:mod:`engine.filters`, off by default) smooths the output poses only; records keep
the unfiltered estimate as ``raw_pose``.

``poses.jsonl``: one JSON object per line, one line per frame, flushed as it is written (an
interrupted run leaves a valid file of the frames done)::

    {"frame": 12, "rig": "hand31", "side": "R", "hand_length_mm": 189.0,
     "dofs": {"global.tx": 1.5, ...}, "quality": {"outside_fraction": 0.0021, "residual_mm": 0.05,
     "lost": false, "recovered": false, "iterations": 57, "time_ms": 31.2, "init": "previous"}}
"""

from __future__ import annotations

import functools
import math
import time
from pathlib import Path

import numpy as np

from ..errors import HandHullError, PoseError
from . import frame as frame_mod
from .frame import (  # PREDICTED_*: the predicted fit's schedule, defined beside the read-ahead
    PREDICTED_ITERS,
    PREDICTED_ITERS_FEW,
    PREDICTED_MANY_CAMERAS,
    FrameState,
    ReadAhead,
    SlackCarry,
    load_frame,
    rest_at,
    solver_options,
    solver_residual,
)
from .quality import LOST_OUTSIDE, LOST_RESIDUAL_MM, better, fit_quality, frame_lost
from .records import FrameRecord, SequenceResult

RECOVERY = ("last_good", "rest", "none")
PREDICT = ("velocity", "none")
#: Iterations the LM's global search of a lost frame gets at least: the search from the rest pose
#: takes about 1000, its widened search (engine.solvers.lm.widen) up to the cap (engine.solvers.lm's
#: default cap is this value); a lower cap would cut them short.
RECOVERY_MIN_ITER = 1500


class SequenceJob:
    """Track the hand over ``frames``: ``while job.step(): ...`` then ``job.result()``.

    Parameters
    ----------
    rig : Rig
    cameras : list of Camera
    masks : path or callable
        A folder of ``<camera name>/<frame:06d>.png`` masks, or ``masks(frame) -> list`` of
        (h, w) masks in camera order.
    frames : sequence of int
        Frame numbers, in the order to track them.
    level : int
        Octree level of the carving (8: 2 mm voxels).
    partial : {"keep", "drop"}
        Partial-leaf policy (:func:`engine.carve.carve`).
    solver : str, optional
        Passed to :func:`engine.solvers.make_fit`; None uses its default.
    solver_options : dict, optional
        Passed to the solver (e.g. ``{"max_iter": 200}``, the torque method's ``step_deg``).
    init : (d,) float64, optional
        Start pose of the first frame (default the rest pose), within the rig's limits.
    base : (4, 4) float64, optional
        The rig frame in the world (mm).
    recovery : {"last_good", "rest", "none"}
        Re-fits tried on a lost frame (see the module doc).
    lost_outside, lost_residual_mm : float
        The hull rule's thresholds (fits of the hull alone; see the module doc).
    filter : str, optional
        ``"one-euro"`` or ``"savgol"`` (default None: off); ``filter_params`` its parameters.
    on_record : callable, optional
        Called with every output :class:`FrameRecord` as soon as it is final (filters may delay it).
    silhouettes : {"auto", True, False}
        Give the solver the frame's masks and cameras too (see the module doc).
    forearm : {None, "on", "off", "auto"}
        Model the forearm (module doc); None (default) keeps ``rig`` as it is. A ``surface``
        given for ``rig`` is rebuilt when the mode changes the rig.
    predict : {"velocity", "none"}
        The tracking fit's start (module doc): the pose at constant joint velocity from the last
        two frames when neither was lost (``"velocity"``), or the previous frame's pose.
    read_ahead : bool, optional
        Read and carve the next frame on a thread while this one is fitted
        (:class:`~engine.tracking.frame.ReadAhead`). None (default): for a masks folder only; True
        also for a callable, which must then be safe to call off the main thread.
    """

    def __init__(
        self,
        rig,
        cameras,
        masks,
        frames,
        *,
        level=8,
        partial="keep",
        solver=None,
        solver_options=None,
        init=None,
        base=None,
        surface=None,
        recovery="last_good",
        lost_outside=LOST_OUTSIDE,
        lost_residual_mm=LOST_RESIDUAL_MM,
        filter=None,
        filter_params=None,
        on_record=None,
        silhouettes="auto",
        forearm=None,
        predict="velocity",
        read_ahead=None,
    ):
        from ..model.surface import build_surface, hand_only
        from ..runtime import configure_numba
        from .filters import make_filter

        configure_numba()  # the chunk size of the kernels this thread launches (engine.runtime)
        self.cameras = list(cameras)
        if not self.cameras:
            raise HandHullError("no cameras given: pass the list from engine.load_cameras(path)")
        self.frames = [int(f) for f in frames]
        if not self.frames:
            raise HandHullError("the frame range is empty: give at least one frame, e.g. --frames 1-240")
        if callable(masks):
            self._masks = masks
        else:
            folder = Path(masks)
            if not folder.is_dir():
                raise HandHullError(f"masks folder {folder} not found")
            from ..capture.masks import check_sequence, load_masks

            check_sequence(folder, self.cameras, self.frames)
            self._masks = functools.partial(load_masks, folder, self.cameras)
        self._first = {}  # the first frame's masks when the forearm's rule read them
        self._reader = ReadAhead(self._load, functools.partial(self._load, serial=True))  # carves too
        self._ahead = not callable(masks) if read_ahead is None else bool(read_ahead)
        if forearm is not None:
            rig, init, changed = self._forearm_rig(rig, forearm, init)
            surface = None if changed else surface
        self.rig = rig
        if recovery not in RECOVERY:
            raise HandHullError(f"recovery {recovery!r} is not one of {', '.join(RECOVERY)}")
        for name, v in (("lost_outside", lost_outside), ("lost_residual_mm", lost_residual_mm)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise HandHullError(f"{name} must be a positive number, got {v!r}")
        if lost_outside > 1:
            raise HandHullError(f"lost_outside is a share of the surface, 0..1, got {lost_outside!r}")
        self.level, self.partial = level, partial
        self.solver = solver
        self.options = dict(solver_options or {})
        self.base = None if base is None else np.asarray(base, dtype=np.float64)
        self.surface = build_surface(rig) if surface is None else surface
        # quality is the hand's: a forearm leaves the pictures and the hull is cut there
        self._quality_surface = hand_only(rig, self.surface)
        q0 = rig.zero_pose() if init is None else np.asarray(init, dtype=np.float64)
        if q0.shape != (rig.n_dofs,):
            raise PoseError(f"init pose has shape {q0.shape}; rig {rig.name} needs ({rig.n_dofs},)")
        rig.check_limits(q0)
        self.init = q0.copy()
        self.recovery = recovery
        self.lost_outside, self.lost_residual = float(lost_outside), float(lost_residual_mm)
        try:
            self.filter = make_filter(filter, **dict(filter_params or {}))
        except ValueError as e:
            raise HandHullError(str(e)) from None
        if silhouettes not in ("auto", True, False):
            raise HandHullError(f"silhouettes must be 'auto', True or False, got {silhouettes!r}")
        self.silhouettes = silhouettes
        if predict not in PREDICT:
            raise HandHullError(f"predict must be one of {', '.join(PREDICT)}, got {predict!r}")
        self.predict = predict
        self.on_record = on_record
        self.records: list = []
        self._raw: dict = {}
        self._index = 0
        self._current: FrameState | None = None
        self._previous = None
        self._previous_lost = False
        self._before = None  # the frame before the previous one, when both were not lost (prediction)
        self._last_good = None
        self.slack = SlackCarry()  # the LM's shape slack, frame to frame (module doc)
        self.cancelled = False
        self.finished = False
        self.started = None
        self.elapsed = 0.0
        self.last_hull = None

    def _forearm_rig(self, rig, mode, init):
        """(the rig of forearm ``mode``, ``init`` on it, whether the rig changed): the module doc."""
        from ..capture.border import FOREARM_MODES, forearm_rig
        from ..model.pose import convert_pose

        if mode not in FOREARM_MODES:
            raise HandHullError(f"forearm must be one of {', '.join(FOREARM_MODES)} or None, not {mode!r}")
        masks = None
        if mode == "auto":
            masks = self._first[self.frames[0]] = self._masks(self.frames[0])
        new = forearm_rig(rig, mode, masks)
        if new is rig:
            return rig, init, False
        if init is not None:
            init = convert_pose(np.asarray(init, dtype=np.float64), rig, new)
        return new, init, True

    # -- steppable protocol ------------------------------------------------------------------
    @property
    def progress(self) -> float:
        """0..1: the frames done plus the part of the current one; never falls."""
        if self.finished:
            return 1.0
        cur, part = self._current, 0.0
        if cur is not None:
            part = cur.part if cur.job is None else max(cur.part, min(1.0, cur.job.progress))
        return min(1.0, (self._index + part) / len(self.frames))

    @property
    def frames_done(self) -> int:
        return self._index

    def cancel(self) -> None:
        """Stop at the next step; the frames done so far are kept (and flushed), the current one dropped."""
        self.cancelled = True

    def step(self) -> bool:
        """Carve the next frame or run one iteration of its fit; False once every frame is done
        (or after a cancel)."""
        if self.finished:
            return False
        if self.cancelled or self._index >= len(self.frames):
            self.finish()
            return False
        t0 = time.perf_counter()
        if self.started is None:
            self.started = t0
        cur = self._current
        try:
            if cur is None:
                self._begin(self.frames[self._index])
            else:
                try:
                    if not self._fit_step(cur):
                        self._next_fit(cur)
                finally:
                    cur.fit_s += time.perf_counter() - t0
                if cur.job is None:
                    self._end(cur)
        finally:
            self.elapsed += time.perf_counter() - t0
        if self._index >= len(self.frames):
            self.finish()
            return False
        return True

    def finish(self) -> None:
        """End the run now: flush a delaying filter's last frames. Safe to call twice."""
        if self.finished:
            return
        self.finished = True
        self._current = None
        self._reader.close()
        if self.filter is not None:
            for frame, q in self.filter.flush():
                self._emit(frame, q)

    def result(self) -> SequenceResult:
        return SequenceResult(
            sorted(self.records, key=lambda r: self.frames.index(r.frame)), self.cancelled, self.elapsed
        )

    # -- one frame ---------------------------------------------------------------------------
    def _load(self, frame, serial=False):
        """:func:`~engine.tracking.frame.load_frame` of ``frame`` (read ahead: and its LM pyramid)."""
        lm = serial and frame_mod.ahead_factors(self)
        return load_frame(self._masks, self._first, self.cameras, self.level, self.partial, frame, serial, lm)

    def _begin(self, frame):
        """Load and carve ``frame`` (or take it from the read-ahead), start its tracking fit."""
        t0 = time.perf_counter()
        pending = self._reader.pending
        masks, hull, read_s, hull_s, prepared = self._reader.get(frame)
        if pending == frame:  # read and carved ahead: this thread only waited
            read_s = time.perf_counter() - t0
        if hull.is_empty:
            raise HandHullError(
                f"frame {frame}: the voxel model is empty (no voxel inside every silhouette): check the "
                "masks show the hand in every camera and the cameras match the masks"
            )
        if self._ahead and self._index + 1 < len(self.frames):  # read and carved while this one is fitted
            self._reader.ahead(self.frames[self._index + 1])
        self.last_hull = hull
        t1 = time.perf_counter()
        name, q = ("init", self.init) if self._previous is None else ("previous", self._previous)
        if self.predict == "velocity" and self._before is not None:
            name, q = "predicted", self._predicted()
        cur = FrameState(frame, hull, masks, q, carve_s=t1 - t0, name=name, read_s=read_s, hull_s=hull_s)
        cur.prepared = prepared  # the pyramid's levels prepared ahead (empty: the fit prepares them)
        cur.job = self._make_fit(cur, q, predicted=name == "predicted")
        cur.fit_s = time.perf_counter() - t1
        self._current = cur

    def _make_fit(self, cur, init, min_iter=None, predicted=False):
        from ..solvers import make_fit

        kw = dict(self.options)
        if self.solver is not None:
            kw["solver"] = self.solver
        if self.silhouettes is not False:
            from ..cameras.fisheye import fit_masks

            kw.update(masks=fit_masks(cur.masks), cameras=self.cameras)  # a fisheye's centre samples
        takes = solver_options(self.solver or "lm")
        if "prepared" in takes and self.silhouettes is not False:
            kw["prepared"] = cur.prepared  # the same masks and cameras for every fit of the frame
        if "history" in takes:
            kw.setdefault("history", False)  # the tracker reads the final state only
        if predicted and "tracking_iters" in takes and self.silhouettes is not False:
            many = len(self.cameras) >= PREDICTED_MANY_CAMERAS
            kw.setdefault("tracking_iters", PREDICTED_ITERS if many else PREDICTED_ITERS_FEW)
        if "slack_start" in takes and self.slack.theta is not None:
            kw.setdefault("slack_start", self.slack.start())
        if min_iter is not None:
            kw["max_iter"] = max(int(kw.get("max_iter", min_iter)), min_iter)
        return make_fit(cur.hull, self.rig, init=init, surface=self.surface, base=self.base, **kw)

    def _fit_step(self, cur) -> bool:
        """One iteration of the running fit; False once it has ended (and been judged). The
        caller then starts the next re-fit (:meth:`_next_fit`) or, with none left, ends the frame."""
        try:
            if cur.job.step():
                return True
            self._judge(cur)
        except HandHullError:
            if cur.best is None:  # the tracking fit's errors are the frame's
                raise
            # a re-fit that fails part way (e.g. its start is far from the hull) is no usable start
        return False

    def _judge(self, cur):
        """Quality of the fit that just ended; the first one decides whether the frame is lost."""
        from ..model.kinematics import forward_nb

        res = cur.job.result()
        frames = forward_nb(self.rig, res.pose, self.base)
        outside, residual = fit_quality(cur.hull, self._quality_surface, frames)
        why = frame_lost(res, outside, residual, self.lost_outside, self.lost_residual)
        lost = bool(why)
        if cur.best is None:
            cur.best = (res, outside, residual, cur.name, lost, why)
            cur.tracked_lost = lost
            if cur.tracked_lost and self.recovery != "none":
                cur.starts = self._recovery_starts(cur.start)
                cur.tried = [cur.start]
        elif (cur.best[4] and not lost) or (
            lost == cur.best[4] and better((outside, residual), cur.best[1:3])
        ):  # a fit that is not lost beats one that is, then the hull's comparison decides
            cur.best = (res, outside, residual, cur.name, lost, why)

    def _predicted(self):
        """The next pose at constant joint velocity from the last two frames, within the limits."""
        q = 2.0 * self._previous - self._before
        return np.clip(q, self.rig.dof_min, self.rig.dof_max)

    def _recovery_starts(self, start):
        starts = []
        if self._previous is not None and not np.array_equal(start, self._previous):
            starts.append(("previous", self._previous))  # a prediction that went wrong
        if self.recovery == "last_good" and self._last_good is not None:
            starts.append(("last_good", self._last_good))
        starts.append(("rest", rest_at(self.rig, start)))
        if (self.solver or "lm") == "lm" and self.silhouettes is not False and np.any(start):
            # the LM's global search from the rest pose (a fit that started at rest was that search)
            starts.append(("search", None))
        return starts

    def _next_fit(self, cur):
        """Start the next re-fit while the best fit still looks lost; leaves ``cur.job`` None if none."""
        if cur.job is not None:  # the fit that ended: the frame's progress keeps its share
            cur.part = max(cur.part, min(1.0, cur.job.progress))
            cur.job = None
        while cur.starts and cur.best[4]:
            name, q = cur.starts.pop(0)
            if q is not None and any(np.array_equal(q, t) for t in cur.tried):
                continue
            cur.tried.append(q)
            try:
                cur.job = self._make_fit(cur, q, RECOVERY_MIN_ITER if q is None else None)
            except HandHullError:  # e.g. the start is far from the hull: not a usable start
                continue
            cur.name = name
            return

    def _end(self, cur):
        res, outside, residual, init_name, lost, why = cur.best
        raw = res.pose.copy()
        rec = FrameRecord(
            frame=cur.frame,
            pose=raw.copy(),
            raw_pose=raw,
            outside_fraction=outside,
            residual_mm=residual,
            lost=lost,
            recovered=cur.tracked_lost and not lost,
            iterations=int(res.iterations),
            carve_ms=1000 * cur.carve_s,
            read_ms=1000 * cur.read_s,
            hull_ms=1000 * cur.hull_s,
            fit_ms=1000 * cur.fit_s,
            init=init_name,
            fit_residual=solver_residual(res),
            fit=res,
            lost_reason=why,
        )
        self._current = None
        self._index += 1
        self._before = self._previous if not lost and not self._previous_lost else None
        self._previous, self._previous_lost = raw, lost
        if not lost:
            self._last_good = raw
            self.slack.update(res)
        self._raw[cur.frame] = rec
        if self.filter is None:
            self._emit(cur.frame, raw)
        else:
            for f, q in self.filter.push(cur.frame, raw):
                self._emit(f, q)

    def _emit(self, frame, q):
        rec = self._raw.pop(frame)
        rec.pose = np.clip(q, self.rig.dof_min, self.rig.dof_max)
        self.records.append(rec)
        if self.on_record is not None:
            self.on_record(rec)


# ---------------------------------------------------------------------------------------------
# poses.jsonl
