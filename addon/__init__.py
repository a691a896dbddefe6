"""HandHull add-on: the Blender side (panel, operators, rig building, rendering, keyframes).

Only converts Blender state to engine inputs and back; the work is done by the engine.
"""


def register():
    pass


def unregister():
    pass
