"""Fitting the articulated hand to silhouettes and hull: the solvers by name, and running a fit.

Owns the registry of solvers (:data:`SOLVERS`), :func:`make_fit` (the steppable fit object of a
solver, its options checked), :func:`fit` (the same, run to the end) and :func:`run_to_end` (the
headless driver of any steppable job). ``base`` holds what every solver shares (joints,
related-vertex sets, the fit result, input checks); ``torque`` is the paper's method; ``lm`` the
two-sided Levenberg-Marquardt solver. Imports run one way: this module imports the solvers, the
solvers import ``base``, and ``base`` imports no solver. Units: mm and degrees, world = the
cameras' frame.
"""

from __future__ import annotations

import functools
import inspect

from ..errors import FitError, HandHullError
from ..model.rig import Rig
from .base import FitResult
from .lm.fit import LMFit
from .torque import TorqueFit

#: Solver name -> its steppable fit class. A class takes ``(hull, rig, init, surface, base)`` and
#: its own keyword options; one that also takes ``masks`` and ``cameras`` fits the silhouettes.
SOLVERS = {"lm": LMFit, "torque": TorqueFit}

#: Parameters of every solver class that :func:`make_fit` passes itself (not options).
_SHARED = ("self", "hull", "rig", "init", "surface", "base", "masks", "cameras")


@functools.cache
def _parameters(cls) -> tuple:
    """The parameter names of a solver class's ``__init__`` (cached: ``inspect.signature`` took
    about a millisecond a call, twice a fit, and a tracker makes a fit a frame)."""
    return tuple(inspect.signature(cls.__init__).parameters)


def _options(cls) -> list:
    """The keyword options of a solver class, in its signature's order."""
    return [n for n in _parameters(cls) if n not in _SHARED]


def run_to_end(job, callback=None):
    """Headless driver for any steppable job: loop ``step()`` until done; return ``result()``.

    ``callback(job)``, if given, runs after every step that leaves the job unfinished.
    """
    while job.step():
        if callback is not None:
            callback(job)
    return job.result()


def make_fit(
    hull,
    rig: Rig,
    init=None,
    solver: str = "lm",
    surface=None,
    base=None,
    masks=None,
    cameras=None,
    **options,
):
    """The steppable fit object (``step()``, ``progress``, ``result()``) behind :func:`fit`.

    Raises :class:`~engine.errors.FitError` for an unknown solver or an option the solver does not
    take (the message names the solver that has it and the valid options).
    """
    if (masks is None) != (cameras is None):
        raise HandHullError("give the fit both masks and cameras, or neither")
    cls = SOLVERS.get(solver)
    if cls is None:
        raise FitError(f"unknown solver {solver!r}; available: {', '.join(SOLVERS)}")
    own = _options(cls)
    for name in options:
        if name not in own:
            others = [s for s, c in SOLVERS.items() if s != solver and name in _options(c)]
            where = f" (an option of the {' and '.join(others)} solver)" if others else ""
            raise FitError(
                f"the {solver} solver has no option {name!r}{where}; its options: {', '.join(own)}"
            )
    kwargs = dict(init=init, surface=surface, base=base, **options)
    if "masks" in _parameters(cls):
        kwargs.update(masks=masks, cameras=cameras)
    return cls(hull, rig, **kwargs)


def fit(
    hull,
    rig: Rig,
    init=None,
    solver: str = "lm",
    surface=None,
    base=None,
    masks=None,
    cameras=None,
    **options,
) -> FitResult:
    """Fit the rig to a voxel hull.

    Parameters
    ----------
    hull : engine.voxels.hull.Hull
    rig : Rig
    init : (d,) float64, optional
        Start pose (default: the rest pose, a flat hand at the origin).
    solver : {"lm", "torque"}
        ``"lm"`` (default): the two-sided Levenberg-Marquardt fit of all DOFs
        (:mod:`engine.solvers.lm`); ``"torque"``: the paper's method (:mod:`engine.solvers.torque`).
    surface : Surface, optional
    base : (4, 4), optional
        Rig frame in the world (mm).
    masks, cameras : list, optional
        The silhouettes the hull was carved from and their cameras. The lm solver then fits the
        silhouettes themselves (no phantom volume); without them it falls back to a weaker
        hull-only objective. The torque solver fits the hull only and ignores them.
    **options
        Passed to the solver (e.g. ``max_iter``; ``step_deg`` and ``adaptive`` for the torque
        solver only); an option the solver does not take is refused (:func:`make_fit`).
    """
    job = make_fit(
        hull,
        rig,
        init=init,
        solver=solver,
        surface=surface,
        base=base,
        masks=masks,
        cameras=cameras,
        **options,
    )
    return run_to_end(job)
