"""Progress and cancel of :func:`engine.cameras.calib.calibrate`: its stages, one fraction 0..1
over the whole solve (:class:`SolveProgress`), and the checkpoint that raises
:class:`engine.errors.Cancelled`.

Stages, in order, each reported as ``progress(stage, done, total)``: ``"intrinsics"`` after each
camera's own calibration (``total`` the cameras), ``"joint"`` after each iteration of the first
joint solve and ``"final"`` after each of the second one (``total`` the iteration cap; a pass
may stop sooner, and the second runs only when views are left out or a lens model changed), then
``"done"`` (1 of 1) once the result is made. ``cancel()`` is asked at each of these points: a
cancelled solve stops within one camera or one solver iteration.
"""

from __future__ import annotations

from ...errors import Cancelled

STAGES = ("intrinsics", "joint", "final", "done")
#: Share of the solve's time each stage takes, measured with ``time.process_time`` on the
#: benchmark's rigs (6 and 4 cameras, training seeds 3 and 7, and 3,000 camera-views): the
#: per-camera calibrations 46-63 %, the first joint pass 16-25 %, the second 12-19 %, the result 2 %.
SHARES = {"intrinsics": 0.55, "joint": 0.24, "final": 0.19}
#: A pass's share is filled as ``i / (i + HALF_ITERATIONS)`` after its i-th iteration (its end is
#: not known in advance; the same rigs' passes took 6-11 iterations), then in full when the next
#: stage starts.
HALF_ITERATIONS = 5


class SolveProgress:
    """A ``progress`` callback for :func:`calibrate` that keeps one fraction of the whole solve.

    ``fraction`` (0..1) only rises and is 1.0 exactly when the solve has finished; it is a plain
    float attribute, so another thread (a UI's) may read it while the solve runs. ``then``, if
    given, is called with every event too (e.g. a command line's bars).
    """

    def __init__(self, then=None):
        self.then = then
        self.fraction = 0.0
        self.stage = None

    def __call__(self, stage, done, total):
        if stage not in STAGES:
            raise ValueError(f"unknown calibration stage {stage!r}")
        if stage == "done":
            value = 1.0
        else:
            start = sum(SHARES[s] for s in STAGES[: STAGES.index(stage)])
            if stage == "intrinsics":
                part = done / max(total, 1)
            else:
                part = done / (done + HALF_ITERATIONS)
            value = start + SHARES[stage] * min(max(part, 0.0), 1.0)
        self.stage = stage
        self.fraction = max(self.fraction, min(value, 1.0))
        if self.then is not None:
            self.then(stage, done, total)


def checkpoint(progress, cancel):
    """The callback :func:`calibrate` calls at each stage event: ``progress`` first, then
    ``cancel()``; True raises :class:`Cancelled` naming where the solve stopped. None if both
    are None."""
    if progress is None and cancel is None:
        return None
    if cancel is not None and not callable(cancel):
        raise TypeError(
            f"cancel must be a callable returning a bool (e.g. threading.Event().is_set), got {cancel!r}"
        )

    def tick(stage, done, total):
        if progress is not None:
            progress(stage, done, total)
        if cancel is not None and stage != "done" and cancel():
            raise Cancelled(f"calibration cancelled during {stage} ({done} of {total})")

    return tick
