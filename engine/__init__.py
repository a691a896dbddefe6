"""HandHull engine: multi-view silhouettes -> octree voxel hull -> 31-DOF hand pose.

Pure numpy + numba, never imports Blender. Public functions are imported lazily, so
``import engine`` is cheap and does not load numba until a kernel is needed.
"""

from importlib import import_module

from .errors import CameraError, HandHullError, HullError, MaskError, PoseError, RigError

_LAZY = {
    "load_rig": ".rig",
    "Rig": ".rig",
    "forward": ".kinematics",
    "forward_nb": ".kinematics",
    "build_surface": ".surface",
    "posed_vertices": ".surface",
    "Camera": ".cameras",
    "load_cameras": ".cameras",
    "save_cameras": ".cameras",
    "make_layout": ".cameras",
    "load_masks": ".masks",
    "save_masks": ".masks",
    "load_pose": ".pose",
    "save_pose": ".pose",
    "rasterize": ".raster",
    "simulate": ".raster",
    "carve": ".carve",
    "carve_files": ".carve",
    "Hull": ".hull",
    "load_hull": ".hull",
    "fit": ".fitting",
    "make_fit": ".fitting",
    "FitResult": ".fitting",
    "SequenceJob": ".track",
    "calibrate": ".calib",
}

__all__ = ["CameraError", "HandHullError", "HullError", "MaskError", "PoseError", "RigError", *_LAZY]


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
