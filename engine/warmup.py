"""Compiling every numba kernel ahead of use, and saying so while it happens.

:func:`warm_all` runs the real pipeline on a tiny scene (two 64x48 cameras, octree level 5): the
silhouette rasteriser, carving, the hull's containment and distance field, forward kinematics, the
LM fit of the silhouettes with its global search and its lost verdict, the torque method, the
tracker's fit quality. Running the real functions (not hand-written signatures) compiles exactly
the types the product calls them with, so a later carve, fit or track compiles nothing and loads
nothing from numba's cache (checked by ``tests/engine/test_warmup.py``). With the cache warm it
only loads (about 1-2 s); with an empty cache it compiles (about 25 s on this machine) and fills
the cache for every later process. Add-ons run it in a subprocess after enable
(``addon/core/kernels.py``); ``python -m engine warmup`` runs it from the command line.

:func:`announce_compiles` installs a numba event listener that prints ``compiling kernels (first
run only)`` on stderr once, when the first real compilation starts (a kernel loaded from the
cache raises no event, so a warm run prints nothing); the command line installs it when stderr
is a terminal. :func:`engine_dispatchers` lists the jitted
functions of the engine's modules (the tests snapshot their compiled signatures).
"""

from __future__ import annotations

import sys
import time
from importlib import import_module

#: The message of :func:`announce_compiles` (the command line prints it once, on stderr).
COMPILING = "compiling kernels (first run only)"

#: The engine modules that hold the product's numba kernels (the ones :func:`warm_all` must
#: reach; ``synth.shade`` and ``synth.subjects`` only make benchmark scenes; ``solvers.torque``
#: re-exports ``torque_kernels``' under its own names).
KERNEL_MODULES = (
    "cameras.projection",
    "capture.png1",
    "model.kinematics",
    "solvers.lm.kernels_fit",
    "solvers.lm.kernels_objective",
    "solvers.lm.prepare",
    "solvers.torque",
    "solvers.torque_kernels",
    "synth.raster",
    "tracking.quality",
    "voxels.carve_kernels",
    "voxels.contain",
    "voxels.edt",
    "voxels.sat",
)

_PACKAGE = __name__.rpartition(".")[0]  # "engine", or "bl_ext.<repo>.handhull.engine" in Blender


def _tiny_scene():
    """(rig, cameras, masks, true pose) of a small scene that runs every kernel."""
    from .cameras.camera import make_layout
    from .model.rig import load_rig
    from .synth.raster import simulate

    rig = load_rig()
    q = rig.zero_pose()
    for name in rig.dof_names:
        if name.endswith(".flex") and ".cm." not in name:
            q[rig.dof_index(name)] = 15.0
    cams = make_layout("sphere", 2, 500.0, 64, 48)
    return rig, cams, simulate(rig, q, cams), q


def warm_all(log=None) -> float:
    """Compile (or load from numba's cache) every kernel the product uses; returns the seconds.

    ``log(text)``, when given, hears each stage as it starts.
    """
    from .model.kinematics import forward_nb
    from .solvers import fit
    from .tracking.sequence import SequenceJob
    from .voxels.carve import carve, warmup

    t0 = time.perf_counter()
    say = log or (lambda text: None)
    say("carving")
    warmup()
    say("simulating")
    rig, cams, masks, q = _tiny_scene()
    from .capture.masks import decode_mask, encode_mask

    decode_mask(encode_mask(masks[0]))  # the engine's one-bit mask files (capture.png1)
    hull = carve(masks, cams, level=5)
    forward_nb(rig, q)
    say("fitting (lm)")
    fit(hull, rig, init=q, solver="lm", masks=masks, cameras=cams, max_iter=3)
    fit(hull, rig, solver="lm", masks=masks, cameras=cams, max_iter=3)  # the search from rest
    say("fitting (torque)")
    fit(hull, rig, init=q, solver="lm", max_iter=3)  # the hull alone
    turned = q.copy()
    turned[3] += 150.0  # far from the hull: the torque method's nearest-voxel search runs
    fit(hull, rig, init=turned, solver="torque", max_iter=3)
    cams[0].project(hull.centers()[:2])
    say("tracking")
    job = SequenceJob(
        rig, cams, lambda frame: masks, [1, 2], level=5, init=turned, solver_options={"max_iter": 3}
    )  # lost: the recovery's re-fits and the search run too
    while job.step():
        pass
    return time.perf_counter() - t0


def engine_dispatchers() -> dict:
    """``{"module.name": dispatcher}`` of every numba-jitted function in :data:`KERNEL_MODULES`."""
    from numba.core.registry import CPUDispatcher

    out = {}
    for name in KERNEL_MODULES:
        module = import_module(f"{_PACKAGE}.{name}")
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher) and value.py_func.__module__ == module.__name__:
                out[f"{name}.{attr}"] = value
    return out


def _announcer(stream):
    """A numba ``numba:compile`` listener that prints :data:`COMPILING` once, at the first compile."""
    from numba.core import event

    class Announcer(event.Listener):
        def __init__(self):
            self.said, self.started = False, None

        def on_start(self, ev):
            if not self.said:
                self.said, self.started = True, time.perf_counter()
                print(COMPILING, file=stream, flush=True)

        def on_end(self, ev):
            pass

        def close(self):
            """Stop listening (a process that runs several commands announces each one's)."""
            event.unregister("numba:compile", self)

    return Announcer()


def announce_compiles(stream=None):
    """Print :data:`COMPILING` on ``stream`` (default stderr) once, when numba first compiles a
    function in this process (loads from the cache are silent). Returns the listener."""
    from numba.core import event

    listener = _announcer(stream or sys.stderr)
    event.register("numba:compile", listener)
    return listener
