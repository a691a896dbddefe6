"""The Blender API differences between the versions HandHull supports (4.2 LTS, 4.5 LTS, 5.0), in
one place. Decided by what the running Blender has (feature detection), never by its version
number.

Animation data is where they differ:

- **Slotted actions** (Blender 4.4+, ``bpy.types.ActionSlot``): an action holds slots; the
  F-curves of one slot live in a channelbag of a keyframe strip of a layer
  (``action.layers[0].strips[0].channelbag(slot)``), and an object animates through its
  ``animation_data.action_slot``. 5.0 removed ``Action.fcurves`` and ``Action.groups``; 4.4/4.5
  keep them as a legacy view of the first slot, and have no
  ``bpy_extras.anim_utils.action_ensure_channelbag_for_slot`` (5.0 only), so the strip is made here.
- **Legacy actions** (4.2, 4.3): no slots; the action itself holds ``fcurves`` and ``groups``.
  It serves here as the "channelbag": both have ``fcurves.find`` / ``fcurves.new`` and
  ``groups``. Only the group argument of ``fcurves.new`` differs (``group_name`` on a 5.0
  channelbag, none on a 4.4/4.5 one, ``action_group`` on an action): :func:`new_fcurve` hides it.

Everything else the add-on calls behaves the same on the three (the add-on tests pass on each:
``make test-blender``): the manifest keys used, the ``gpu`` off-screen drawing with the built-in
``UNIFORM_COLOR`` shader, Workbench renders, ``Object.select_set``, the BVH and FBX operators
with the arguments used, the panels' icons. ``Bone.select`` (gone in 5.0) is not used.
"""

from __future__ import annotations

import bpy

#: The name of the layer created in an action that has none (what Blender 5.0's own helper uses).
LAYER_NAME = "Layer"


def slotted_actions() -> bool:
    """True when this Blender has slotted (layered) actions (4.4+)."""
    return hasattr(bpy.types, "ActionSlot")


def assigned_slot(obj):
    """The action slot ``obj`` animates through, or None (none assigned, or a legacy action)."""
    ad = obj.animation_data
    if ad is None or ad.action is None or not slotted_actions():
        return None
    return ad.action_slot


def ensure_slot(obj, action):
    """Assign ``action`` to ``obj`` and, with slotted actions, an OBJECT slot of it (the assigned one,
    else the first OBJECT slot, else a new one named after the object). Returns the slot or None.

    The slot is always assigned explicitly: Blender assigns it on its own only when its name
    matches the object.
    """
    ad = obj.animation_data or obj.animation_data_create()
    if ad.action != action:
        ad.action = action
    if not slotted_actions():
        return None
    slot = ad.action_slot
    if slot is None:
        slot = next((s for s in action.slots if s.target_id_type == "OBJECT"), None)
        if slot is None:
            slot = action.slots.new(id_type="OBJECT", name=obj.name)
        ad.action_slot = slot
    return slot


def channelbag(action, slot, ensure: bool = False):
    """Where the F-curves of ``slot`` of ``action`` live: its channelbag (slotted actions) or the
    action itself (legacy). None when there is none yet and ``ensure`` is False.

    With ``ensure``, a missing layer, keyframe strip or channelbag is created (in the first layer's
    first strip, as Blender 5.0's ``action_ensure_channelbag_for_slot`` does).
    """
    if action is None:
        return None
    if not slotted_actions():
        return action
    if slot is None:
        return None
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot)
            if bag is not None:
                return bag
    if not ensure:
        return None
    layer = action.layers[0] if len(action.layers) else action.layers.new(LAYER_NAME)
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


def object_channelbag(obj):
    """The channelbag of ``obj``'s assigned action (and slot), or None when it has none."""
    ad = obj.animation_data
    if ad is None or ad.action is None:
        return None
    return channelbag(ad.action, assigned_slot(obj))


def object_fcurves(obj) -> list:
    """Every F-curve ``obj`` is animated by (its assigned action and slot); empty when none."""
    bag = object_channelbag(obj)
    return [] if bag is None else list(bag.fcurves)


def new_fcurve(bag, data_path: str, index: int = 0, group: str = ""):
    """A new F-curve in ``bag`` (a channelbag or a legacy action), in the group ``group`` (created
    when missing; "" for none).

    ``fcurves.new`` takes the group as ``group_name`` on a 5.0 channelbag, as ``action_group`` on a
    legacy action and not at all on a 4.4/4.5 channelbag (there it is assigned afterwards).
    """
    params = bag.fcurves.bl_rna.functions["new"].parameters
    for key in ("group_name", "action_group"):
        if key in params:
            return bag.fcurves.new(data_path, index=index, **{key: group})
    fc = bag.fcurves.new(data_path, index=index)
    if group:
        fc.group = bag.groups.get(group) or bag.groups.new(group)
    return fc
