"""What :class:`engine.tracking.sequence.SequenceJob` keeps of the frame it is tracking
(:class:`FrameState`), the LM's shape slack it carries from frame to frame (:class:`SlackCarry`),
the masks it reads ahead (:class:`ReadAhead`), and what it asks of a solver by name (its options,
its residual)."""

from __future__ import annotations

import functools
import inspect
import math
import threading
import time
from dataclasses import dataclass, field

import numpy as np

#: The LM's schedule (iterations per pyramid factor) of a fit that starts from the constant-velocity
#: prediction, with PREDICTED_MANY_CAMERAS cameras or more / with fewer. The prediction starts a
#: smooth motion within a fraction of a degree of the next pose, so the default's eight iterations
#: (engine.solvers.lm.config.ITERS_TRACK, made for a start 3 deg off) buy little there. Measured on
#: `bench track`'s motion (level 8; mean / worst per-frame finger error, LM iterations a frame):
#: 8 cameras, previous pose and default schedule 0.85 / 1.97 deg, 8.3; prediction and {1: 3}
#: 0.73 / 1.33, 3.4 (a coarse stage made it worse: {2: 2, 1: 3} 0.86 / 2.69). 4 cameras constrain
#: the fingers less and need the coarse level's wide basin: previous pose, default 1.47 / 3.05, 8.8;
#: prediction and {1: 3} 2.06 / 6.4; {2: 2, 1: 3} 1.42 / 3.17, 5.6. 6 cameras were not measured and
#: take the safer schedule. A fit that looks lost is fitted again from the previous pose with the
#: default schedule (the recovery, :mod:`engine.tracking.sequence`'s doc).
PREDICTED_ITERS = {1: 3}
PREDICTED_ITERS_FEW = {2: 2, 1: 3}
PREDICTED_MANY_CAMERAS = 8


@functools.cache
def solver_options(name) -> tuple:
    """The keyword options of solver ``name`` (empty for an unknown one: make_fit names it)."""
    from ..solvers import SOLVERS

    cls = SOLVERS.get(name)
    return tuple(inspect.signature(cls.__init__).parameters) if cls is not None else ()


def solver_residual(res):
    """The fit's own residual (``residual`` or ``cost``) when it has a finite one, else None."""
    for name in ("residual", "cost"):
        v = getattr(res, name, None)
        if isinstance(v, (int, float)) and math.isfinite(v):
            return float(v)
    return None


def rest_at(rig, q):
    """The rest fingers at the global pose of ``q`` (a recovery's start)."""
    r = rig.zero_pose()
    glob = rig.dof_link == 0
    r[glob] = q[glob]
    return r


@dataclass
class FrameState:
    """The frame being tracked: its hull and masks, the fit running now, the best fit so far."""

    frame: int
    hull: object
    masks: list
    start: np.ndarray  # the tracking fit's start pose
    carve_s: float
    fit_s: float = 0.0
    job: object = None  # the steppable fit running now
    name: str = ""  # where it started
    best: tuple | None = None  # (result, outside, residual, start name, lost, why) of the best fit
    tracked_lost: bool = False
    starts: list = field(default_factory=list)  # (name, pose or None) re-fits still to try
    tried: list = field(default_factory=list)
    part: float = 0.0  # progress through the frame, 0..1, never falls
    read_s: float = 0.0  # of carve_s: reading the masks, or waiting for the frame read ahead
    hull_s: float = 0.0  # the carve's own time, on whichever thread it ran
    prepared: dict = field(default_factory=dict)  # the LM's silhouette pyramid, shared by the frame's fits


def load_frame(read, first, cameras, level, partial, frame, serial=False, factors=()):
    """(masks, hull, read s, carve s, LM pyramid) of ``frame``: its masks (``first[frame]`` when
    the forearm's rule read them, taken out; else ``read(frame)``) and their hull; ``serial``:
    every octree level on this thread (the tracker's read-ahead thread, so that no parallel launch
    competes with the fit's kernels; the same hull, :data:`engine.voxels.carve.SERIAL_PARENTS`),
    and the LM's silhouette pyramid levels ``factors`` prepared there too (the fits' ``prepared``
    cache, :func:`engine.solvers.lm.prepare.prepare_ahead`; empty when not ``serial``)."""
    from ..voxels.carve import SERIAL_PARENTS, carve

    t0 = time.perf_counter()
    masks = first.pop(frame) if frame in first else read(frame)
    t1 = time.perf_counter()
    kw = {"parallel_min": SERIAL_PARENTS} if serial else {}
    hull = carve(masks, cameras, level=level, partial=partial, **kw)
    t2 = time.perf_counter()
    prepared = {}
    if serial and factors and not hull.is_empty:
        from ..cameras.fisheye import fit_masks
        from ..solvers.lm.prepare import prepare_ahead

        prepare_ahead(fit_masks(masks), cameras, hull, factors, prepared)
    return masks, hull, t1 - t0, t2 - t1, prepared


def ahead_factors(job) -> tuple:
    """The pyramid factors a tracker's read-ahead thread prepares for the next frame's LM fit
    (:class:`engine.tracking.sequence.SequenceJob` ``job``): those of the predicted fit's schedule
    (its ``PREDICTED_ITERS`` or ``PREDICTED_ITERS_FEW``, or the job's ``tracking_iters``: most
    frames'; a fit needing others prepares them itself, the cache is shared); none for another
    solver or without silhouettes."""
    from ..solvers.lm.config import PYRAMID

    if (job.solver or "lm") != "lm" or job.silhouettes is False:
        return ()
    many = len(job.cameras) >= PREDICTED_MANY_CAMERAS
    iters = job.options.get("tracking_iters", PREDICTED_ITERS if many else PREDICTED_ITERS_FEW)
    try:
        return tuple(int(f) for f in job.options.get("pyramid", PYRAMID) if int(iters.get(f, 0)) > 0)
    except (TypeError, ValueError, AttributeError):
        return ()  # options the fit will refuse with its own error


class ReadAhead:
    """A frame's masks read on a thread while the tracker fits the frame before (started once it is carved).

    ``get(frame)`` returns ``read(frame)``, waiting for it when it is being read ahead, else
    reading it now; ``ahead(next_frame)`` starts reading ``next_frame`` on one thread (with
    ``read_ahead(next_frame)`` when given: the same result, made for running beside the caller).
    An error of a read ahead is raised by the ``get`` of its frame, as reading it then would.
    ``wait_s`` is the time the last ``get`` waited or read. ``close()`` waits for a read in
    flight and drops it: no thread outlives the job (Blender 4.2 crashes at exit beside one).
    The frames are read one at a time, in the tracker's order, so ``read`` is never called
    twice at once; it must be safe to call off the main thread (a folder's files are).
    """

    def __init__(self, read, read_ahead=None):
        self.read = read
        self._read_ahead = read if read_ahead is None else read_ahead  # what the thread calls
        self.wait_s = 0.0
        self._pending = None  # (frame, thread, box)

    def get(self, frame):
        t0 = time.perf_counter()
        pending = self._pending  # dropped only once joined: a Ctrl-C in the join leaves it to close()
        if pending is not None:
            pending[1].join()
            self._pending = None
        if pending is not None and pending[0] == frame:
            box = pending[2]
            if "error" in box:
                raise box["error"]
            masks = box["masks"]
        else:
            masks = self.read(frame)
        self.wait_s = time.perf_counter() - t0
        return masks

    def ahead(self, next_frame):
        """Start reading ``next_frame`` on a thread (after the last one's read ended)."""
        self.close()
        if next_frame is not None:
            box = {}

            def work():
                try:
                    box["masks"] = self._read_ahead(next_frame)
                except BaseException as e:  # re-raised in the main thread by get(next_frame)
                    box["error"] = e

            thread = threading.Thread(target=work, name="handhull-read-ahead", daemon=True)
            thread.start()
            self._pending = (next_frame, thread, box)

    @property
    def pending(self):
        """The frame being read ahead (None: none)."""
        return None if self._pending is None else self._pending[0]

    def close(self):
        pending = self._pending
        if pending is not None:
            pending[1].join()
            self._pending = None


class SlackCarry:
    """The LM's shape slack a tracker carries from frame to frame (:mod:`engine.solvers.lm.slack`:
    the digits' length and thickness factors - 1, the result's ``slack``).

    ``update(result)`` takes a frame's slack (a fit that was not lost; a result without one, e.g.
    the slack turned off, changes nothing); ``start()`` is the next fit's ``slack_start`` (None
    before the first). ``frames`` counts the updates. A new tracker starts empty: the carry never
    crosses from one job (a chunk) to another.
    """

    def __init__(self):
        self.theta = None
        self.frames = 0

    def start(self):
        return None if self.theta is None else self.theta.copy()

    def update(self, result) -> None:
        t = getattr(result, "slack", None)
        if t is not None:
            self.theta = np.array(t, np.float64)
            self.frames += 1
