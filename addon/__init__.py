"""HandHull add-on: the Blender side (panel, operators, rig building, rendering, keyframes).

Only converts Blender state to engine inputs and back; the work is done by the engine.
Registering imports no engine module (and so not numba): engine modules load on first use
through :func:`addon.core.runtime.engine_module`. Order: the settings and preferences first (the
operators and panels read them), the operators of each step, then the panels (the Animation
panel, in ``ops/animation.py``, is a child of the main panel), and last the File > Import / Export
entries (``ui/menus.py``), removed first on unregister. Registering also starts the
background compile of the engine's kernels (``core/kernels.py``: a child process, so that the
first *Estimate* does not freeze the UI; nothing when its stamp says the cache is filled) and,
when there is a UI, a timer that redraws the panel while it runs (the kernels are then loaded
into Blender in a background thread, as they are at the panel's first draw or the first
Estimate); unregistering stops both.

Run as a Python module (the PyPI bpy: ``bpy.app.binary_path`` is empty), Blender tears itself
down only when the ``bpy`` module is freed, as Python ends; anything Blender's C side still holds
then (a registered class, a ``bpy.app.timers`` entry, even one a file load dropped) keeps
``bpy`` alive through its module's globals, and bpy 4.2 crashes on exit (SIGSEGV). There an
add-on still registered at exit is unregistered first (``atexit``, as Blender does for the
add-ons ``addon_utils`` enabled); Blender with its own binary disables add-ons itself before
Python ends.
"""

_registered: list = []
_exit_hook: list = []


def _classes():
    from .ui import panels, prefs, properties
    from .ui.ops import animation, camera_files, cameras, estimate, realcams, results, rig, shape, silhouettes

    return (
        *properties.CLASSES,
        prefs.HandHullPreferences,
        *rig.CLASSES,
        *shape.CLASSES,
        *cameras.CLASSES,
        *silhouettes.CLASSES,
        *estimate.CLASSES,
        *results.CLASSES,
        *panels.CLASSES,
        *animation.CLASSES,
        *realcams.CLASSES,
        *camera_files.CLASSES,
    )


def register():
    import bpy

    from .ui.menus import register_menus
    from .ui.properties import register_properties

    if _registered:
        unregister()
    if not bpy.app.binary_path and not _exit_hook:
        import atexit

        atexit.register(_unregister_at_exit)
        _exit_hook.append(True)
    from .core import kernels
    from .ui.panels import watch

    for cls in _classes():
        bpy.utils.register_class(cls)
        _registered.append(cls)
    register_properties()
    register_menus()
    if kernels.start() in kernels.BUSY:
        watch()


def unregister():
    import bpy

    from .core import kernels
    from .ui.menus import unregister_menus
    from .ui.panels import watch_kernels
    from .ui.properties import unregister_properties

    if not _registered:
        return
    unregister_menus()
    if bpy.app.timers.is_registered(watch_kernels):
        bpy.app.timers.unregister(watch_kernels)
    kernels.stop()
    unregister_properties()
    for cls in reversed(_registered):
        bpy.utils.unregister_class(cls)
    _registered.clear()


def _unregister_at_exit():
    """``atexit`` (bpy as a Python module only): unregister if still registered (module doc)."""
    if _registered:
        unregister()
