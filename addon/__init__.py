"""HandHull add-on: the Blender side (panel, operators, rig building, rendering, keyframes).

Only converts Blender state to engine inputs and back; the work is done by the engine.
Registering imports no engine module (and so not numba): engine modules load on first use
through :func:`addon.core.runtime.engine_module`. Order: the settings and preferences first (the
operators and panels read them), the operators of each step, then the panels (the Animation
panel, in ``ops/animation.py``, is a child of the main panel), and last the File > Import / Export
entries (``ui/menus.py``), removed first on unregister. Registering also starts the
background compile of the engine's kernels (``core/kernels.py``: a child process, so that the
first *Estimate* does not freeze the UI) and a timer that loads them into Blender in a
background thread once they are compiled and redraws the panel; unregistering stops both.
"""

_registered: list = []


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
    from .core import kernels
    from .ui.panels import watch_kernels

    for cls in _classes():
        bpy.utils.register_class(cls)
        _registered.append(cls)
    register_properties()
    register_menus()
    if kernels.start() in (*kernels.BUSY, "cached", "pending") and not bpy.app.timers.is_registered(
        watch_kernels
    ):
        bpy.app.timers.register(watch_kernels, first_interval=1.0)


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
