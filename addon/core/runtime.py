"""Where the add-on finds the engine (the sibling package ``engine``) and how numba is set up.

Inside Blender the extension loads as ``bl_ext.<repo>.handhull`` and the engine is
``bl_ext.<repo>.handhull.engine``; from the repository root (tests, ``python -m addon.batch``)
it is the top-level ``engine``. Import engine modules through :func:`engine_module` so that the
add-on never imports the engine (and numba) at register time.

The first :func:`engine_module` call sets ``NUMBA_CACHE_DIR`` before numba can be imported:
the preference (``addon/ui/prefs.py``, read through :func:`.config.get_prefs`) when set, else
the extension's user folder (``extension_path_user(<package>, "numba_cache")``: an installed
extension's own folder may be read-only and is replaced on upgrade). From the repository root
with no preference, numba's default (``__pycache__`` beside the engine modules) is kept, as is a
``NUMBA_CACHE_DIR`` already in the environment. :func:`apply_threads` applies the thread-count
preference; the jobs call it before the first kernel runs.
"""

from __future__ import annotations

import os
import sys
from importlib import import_module

from .config import RUNTIME, get_prefs
from .ids import ROOT, default_cache_dir


def engine_package() -> str:
    return f"{ROOT}.engine" if ROOT else "engine"


def configure_runtime() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` once, before numba is first imported; returns the folder used.

    Does nothing if numba is already loaded (another add-on imported it first: its cache
    setting wins, as numba reads the variable once at import).
    """
    if RUNTIME["configured"]:
        return RUNTIME["cache_dir"]
    RUNTIME["configured"] = True
    if "numba" in sys.modules:
        RUNTIME["cache_dir"] = os.environ.get("NUMBA_CACHE_DIR")
        return RUNTIME["cache_dir"]
    chosen = get_prefs().numba_cache_dir
    if chosen:
        import bpy

        chosen = bpy.path.abspath(chosen)
    else:
        chosen = os.environ.get("NUMBA_CACHE_DIR") or default_cache_dir()
    if chosen:
        os.makedirs(chosen, exist_ok=True)
        os.environ["NUMBA_CACHE_DIR"] = chosen
    RUNTIME["cache_dir"] = chosen
    return chosen


def apply_threads() -> int:
    """Apply the thread-count preference (0 = all cores) and the engine's parallel chunk size
    (``engine.runtime``) to numba; returns the count in use."""
    configure_runtime()
    import numba

    engine_module("runtime").configure_numba()
    wanted = int(get_prefs().threads)
    n = numba.config.NUMBA_NUM_THREADS if wanted <= 0 else min(wanted, numba.config.NUMBA_NUM_THREADS)
    numba.set_num_threads(n)
    return n


def engine_module(name: str = ""):
    """``engine_module("model.rig")`` -> the engine's ``rig`` module (``""`` for the package)."""
    if not RUNTIME["configured"]:
        configure_runtime()
    pkg = engine_package()
    return import_module(f"{pkg}.{name}" if name else pkg)
