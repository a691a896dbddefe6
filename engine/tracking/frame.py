"""What :class:`engine.tracking.sequence.SequenceJob` keeps of the frame it is tracking
(:class:`FrameState`), and what it asks of a solver by name (its options, its residual)."""

from __future__ import annotations

import functools
import inspect
import math
from dataclasses import dataclass, field

import numpy as np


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
    prepared: dict = field(default_factory=dict)  # the LM's silhouette pyramid, shared by the frame's fits
