"""HandHull engine: multi-view silhouettes -> octree voxel hull -> 31-DOF hand pose.

Pure numpy + numba, never imports Blender. Public functions are imported lazily, so
``import engine`` is cheap and does not load numba until a kernel is needed. Importing it sets
the environment defaults of :mod:`engine.runtime` (OpenMP waits passively, OpenBLAS runs one
thread, numba's pool is twice the cores unless numba was imported first), before numba starts
its threads.
"""

from importlib import import_module

#: The HandHull version, the one place it is written: ``pyproject.toml`` reads it from here
#: (``[tool.setuptools.dynamic]``) and a test checks that ``blender_manifest.toml`` says the same.
__version__ = "0.1.0"

from . import runtime  # noqa: F401 (first: its environment defaults precede numpy and numba)
from .errors import (
    CameraError,
    FilterError,
    FitError,
    HandHullError,
    HullError,
    MaskError,
    PoseError,
    RigError,
)

_LAZY = {
    "load_rig": ".model.rig",
    "Rig": ".model.rig",
    "forward": ".model.kinematics",
    "forward_nb": ".model.kinematics",
    "build_surface": ".model.surface",
    "posed_vertices": ".model.surface",
    "Camera": ".cameras.camera",
    "load_cameras": ".cameras.camera",
    "save_cameras": ".cameras.camera",
    "make_layout": ".cameras.camera",
    "load_masks": ".capture.masks",
    "save_masks": ".capture.masks",
    "load_pose": ".model.pose",
    "save_pose": ".model.pose",
    "rasterize": ".synth.raster",
    "simulate": ".synth.raster",
    "carve": ".voxels.carve",
    "carve_files": ".voxels.carve",
    "Hull": ".voxels.hull",
    "load_hull": ".voxels.hull",
    "fit": ".solvers",
    "make_fit": ".solvers",
    "FitResult": ".solvers.base",
    "SequenceJob": ".tracking.sequence",
    "calibrate": ".cameras.calib",
}

__all__ = [
    "CameraError",
    "FilterError",
    "FitError",
    "HandHullError",
    "HullError",
    "MaskError",
    "PoseError",
    "RigError",
    *_LAZY,
]


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
