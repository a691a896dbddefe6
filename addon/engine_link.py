"""Where the add-on finds the engine: the sibling package ``engine``.

Inside Blender the extension loads as ``bl_ext.<repo>.handhull`` and the engine is
``bl_ext.<repo>.handhull.engine``; from the repository root (tests, ``python -m addon.batch``)
it is the top-level ``engine``. Import engine modules through :func:`engine_module` so that the
add-on never imports the engine (and numba) at register time.
"""

from importlib import import_module

_ROOT = __package__.rpartition(".")[0]  # "" from the repo root, "bl_ext.x.handhull" in Blender


def engine_module(name: str = ""):
    """``engine_module("rig")`` -> the engine's ``rig`` module (``""`` for the package)."""
    pkg = f"{_ROOT}.engine" if _ROOT else "engine"
    return import_module(f"{pkg}.{name}" if name else pkg)
