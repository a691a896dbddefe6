"""Build the Blender armature and skinned hand mesh of an engine rig.

Frames and units: bone rest matrices (``bone.matrix_local``) are exactly the rig's rest frames
``rig.rest`` (armature space = the rig frame; columns X_b, Y_b, Z_b, head) converted from mm to
metres; the mesh object is parented to the armature with an identity transform, so its vertex
coordinates are rig-frame metres too. One bone per link, named ``rig.bone_names[i]``; every
vertex is bound with weight 1 to its link's bone, so the Armature modifier moves it rigidly,
exactly as ``engine.surface.posed_vertices`` does.

The armature object carries custom properties that identify it (see :func:`rig_from_object`):
``handhull_rig`` (rig name), ``handhull_rig_file`` (the rig file), ``handhull_side`` ("R"/"L"),
``handhull_hand_length_mm`` and, on a rig with its forearm, ``handhull_forearm`` = 1. The mesh
object carries ``handhull_mesh`` = 1.

The forearm (a rig loaded with ``forearm=True``: the link ``forearm``, a child of ``hand``, with
the DOFs ``wrist.flex`` and ``wrist.dev``) is one more bone, ``forearm.<side>``, built like every
other, and its capsule is the last part of the mesh. A rig without it is built exactly as
before. :func:`add_forearm` gives an armature built without it its forearm bone and mesh part
(what *Estimate* does when the engine turns the forearm on). :func:`reshape_rig` gives an
armature another shape of the same bones (*Fit Hand Shape*).
"""

from __future__ import annotations

import math
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ..core.runtime import engine_module
from ..core.units import to_blender

PROP_RIG = "handhull_rig"
PROP_RIG_FILE = "handhull_rig_file"
PROP_SIDE = "handhull_side"
PROP_HAND_LENGTH = "handhull_hand_length_mm"
PROP_MESH = "handhull_mesh"
PROP_FOREARM = "handhull_forearm"
LIMIT_NAME = "HandHull limits"
MODIFIER_NAME = "HandHull armature"


def _rot_dofs(rig, i):
    """{axis: (lo_rad, hi_rad)} of link ``i``'s rotation DOFs (Euler channel limits)."""
    kinds = engine_module("model.rig")
    out = {}
    for k in np.flatnonzero(rig.dof_link == i):
        if rig.dof_kind[k] == kinds.KIND_ROTATION:
            a, b = sorted((rig.dof_sign[k] * rig.dof_min[k], rig.dof_sign[k] * rig.dof_max[k]))
            out[int(rig.dof_axis[k])] = (math.radians(a), math.radians(b))
    return out


def _loc_axes(rig, i):
    kinds = engine_module("model.rig")
    sel = (rig.dof_link == i) & (rig.dof_kind == kinds.KIND_LOCATION)
    return {int(a) for a in rig.dof_axis[sel]}


def build_rig(
    rig, surface=None, location=None, collection=None, name: str | None = None, context=None
) -> tuple:
    """Create the armature and skinned mesh objects of ``rig``.

    Parameters
    ----------
    rig : engine.rig.Rig
    surface : engine.surface.Surface, optional
        Default ``build_surface(rig)``.
    location : (3,) float, metres, optional
        Armature object location; default the scene's 3D cursor.
    collection : bpy.types.Collection, optional
        Where both objects go (default the scene collection).
    name : str, optional
        Armature object name (default ``"<rig name>.<side>"``); the mesh is ``"<name>.mesh"``.
    context : bpy.types.Context, optional

    Returns
    -------
    (armature_object, mesh_object)
    """
    ctx = context or bpy.context
    scene, view_layer = ctx.scene, ctx.view_layer
    surface = engine_module("model.surface").build_surface(rig) if surface is None else surface
    name = name or f"{rig.name}.{rig.side}"
    target = collection if collection is not None else scene.collection

    arm_data = bpy.data.armatures.new(name)
    arm = bpy.data.objects.new(name, arm_data)
    target.objects.link(arm)
    arm.location = tuple(scene.cursor.location) if location is None else tuple(location)
    arm[PROP_RIG] = rig.name
    arm[PROP_RIG_FILE] = str(rig.source)
    arm[PROP_SIDE] = rig.side
    arm[PROP_HAND_LENGTH] = float(rig.hand_length_mm)
    if rig.has_forearm:
        arm[PROP_FOREARM] = 1

    links = range(rig.n_links)
    _build_bones(rig, arm, view_layer, links)
    _setup_pose_bones(rig, arm, links)
    mesh_obj = _build_mesh(rig, surface, arm, name + ".mesh", target)
    view_layer.update()
    return arm, mesh_obj


def add_forearm(arm, rig, surface=None, context=None):
    """Give the HandHull armature ``arm``, built without its forearm, the forearm of ``rig`` (the
    same rig loaded with ``forearm=True``): its bone(s), pose-bone limits and mesh part.

    The hand's bones, their pose and keys are left as they are; the mesh gets the surface of
    ``rig`` (the hand's vertices first, unchanged, then the forearm's) and its vertex groups
    again. Returns ``rig``. Raises ``RigError`` when ``rig`` has no forearm or is not the
    armature's rig, or the armature has a forearm already.
    """
    ctx = context or bpy.context
    errors = engine_module("errors")
    if not rig.has_forearm:
        raise errors.RigError(f"rig {rig.name} has no forearm: load it with forearm=True")
    if not is_rig_object(arm):
        raise errors.RigError(f"{getattr(arm, 'name', arm)!r} is not a HandHull armature")
    new = [i for i in range(rig.n_links) if rig.arm[i]]
    hand = [n for i, n in enumerate(rig.bone_names) if not rig.arm[i]]
    if any(rig.bone_names[i] in arm.data.bones for i in new):
        raise errors.RigError(f"armature {arm.name!r} has its forearm already")
    same = (arm[PROP_RIG], arm[PROP_SIDE]) == (rig.name, rig.side)
    same = same and abs(float(arm[PROP_HAND_LENGTH]) - rig.hand_length_mm) < 1e-6
    if not same or {b.name for b in arm.data.bones} != set(hand):
        raise errors.RigError(
            f"armature {arm.name!r} is not a HandHull rig of {rig.name} side {rig.side}, "
            f"hand length {rig.hand_length_mm:g} mm"
        )
    surface = engine_module("model.surface").build_surface(rig) if surface is None else surface
    mesh_obj = hand_mesh(arm)
    _build_bones(rig, arm, ctx.view_layer, new)
    _setup_pose_bones(rig, arm, new)
    old = mesh_obj.data
    mesh_obj.data = _mesh_data(rig, surface, old.name)
    for m in old.materials:  # the user's material slots stay (every face in the first)
        mesh_obj.data.materials.append(m)
    mesh_obj.vertex_groups.clear()
    if old.users == 0:
        bpy.data.meshes.remove(old)
    _bind(mesh_obj, rig, surface)
    arm[PROP_FOREARM] = 1
    ctx.view_layer.update()
    return rig


def reshape_rig(arm, rig, surface=None, context=None):
    """Give the HandHull armature ``arm`` the shape of ``rig`` (a rig of the same bones: a
    person's own hand from ``engine shape``, or the same rig at another hand length).

    Every bone gets the new rest frame and length, the mesh the new surface (the user's material
    slots kept), and the armature the new rig's name, file and hand length. The pose bones, their
    constraints, the action and its keys are left as they are: the channels are angles in the
    bones' own frames, which a new shape does not turn. Everything is checked before anything is
    changed: raises ``RigError`` (and changes nothing) when ``arm`` is no HandHull armature or
    ``rig`` has other bones or another side. Returns ``rig``.
    """
    ctx = context or bpy.context
    errors = engine_module("errors")
    if not is_rig_object(arm):
        raise errors.RigError(f"{getattr(arm, 'name', arm)!r} is not a HandHull armature")
    names = {b.name for b in arm.data.bones}
    if names != set(rig.bone_names) or str(arm[PROP_SIDE]) != rig.side:
        raise errors.RigError(
            f"rig {rig.name} (side {rig.side}, {rig.n_links} bones) does not fit armature "
            f"{arm.name!r} (side {arm[PROP_SIDE]}, {len(names)} bones): build a new rig instead"
        )
    mesh_obj = hand_mesh(arm)
    surface = engine_module("model.surface").build_surface(rig) if surface is None else surface
    previous = ctx.view_layer.objects.active
    ctx.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        rest = to_blender(rig.rest)
        for i, bone_name in enumerate(rig.bone_names):
            eb = arm.data.edit_bones[bone_name]
            eb.matrix = Matrix(rest[i].tolist())
            eb.length = rig.lengths[i] / 1000.0
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        ctx.view_layer.objects.active = previous if previous is not None else arm
    old = mesh_obj.data
    mesh_obj.data = _mesh_data(rig, surface, old.name)
    for m in old.materials:
        mesh_obj.data.materials.append(m)
    mesh_obj.vertex_groups.clear()
    if old.users == 0:
        bpy.data.meshes.remove(old)
    _bind(mesh_obj, rig, surface)
    arm[PROP_RIG] = rig.name
    arm[PROP_RIG_FILE] = str(rig.source)
    arm[PROP_HAND_LENGTH] = float(rig.hand_length_mm)
    ctx.view_layer.update()
    return rig


def _build_bones(rig, arm, view_layer, links):
    """Edit bones of ``links`` with rest matrix rig.rest[i] (m) and length rig.lengths[i]
    (their parents exist already or come earlier in ``links``)."""
    previous = view_layer.objects.active
    view_layer.objects.active = arm  # mode_set acts on the active object
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        rest = to_blender(rig.rest)
        ebs = arm.data.edit_bones
        for i in links:
            bone_name = rig.bone_names[i]
            eb = arm.data.edit_bones.new(bone_name)
            eb.head = (0.0, 0.0, 0.0)
            eb.tail = (0.0, 1.0, 0.0)  # any non-zero length; the matrix sets the frame
            eb.matrix = Matrix(rest[i].tolist())
            eb.length = rig.lengths[i] / 1000.0
            eb.use_connect = False
            eb.use_deform = True
            p = int(rig.parents[i])
            if p >= 0:
                eb.parent = ebs[rig.bone_names[p]]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = previous if previous is not None else arm
    view_layer.update()  # obj.pose exists only after an update


def _setup_pose_bones(rig, arm, links):
    """Rotation modes, locks and LIMIT_ROTATION constraints of ``links`` from the rig's DOFs."""
    for i in links:
        pb = arm.pose.bones[rig.bone_names[i]]
        pb.rotation_mode = rig.rotation_modes[i]
        rot = _rot_dofs(rig, i)
        loc = _loc_axes(rig, i)
        pb.lock_rotation = [a not in rot for a in range(3)]
        pb.lock_location = [a not in loc for a in range(3)]
        pb.lock_scale = (True, True, True)
        pb.lock_rotation_w = True
        if not rot:
            continue
        c = pb.constraints.new("LIMIT_ROTATION")
        c.name = LIMIT_NAME
        c.owner_space = "LOCAL"
        for a, axis in enumerate("xyz"):
            lo, hi = rot.get(a, (0.0, 0.0))
            setattr(c, f"use_limit_{axis}", True)
            setattr(c, f"min_{axis}", lo)
            setattr(c, f"max_{axis}", hi)


def _build_mesh(rig, surface, arm, name, collection):
    """The rest surface (rig frame, m) as a mesh parented to ``arm`` with an Armature modifier."""
    obj = bpy.data.objects.new(name, _mesh_data(rig, surface, name))
    collection.objects.link(obj)
    obj[PROP_MESH] = 1
    obj.parent = arm
    obj.matrix_parent_inverse = Matrix.Identity(4)
    _bind(obj, rig, surface)
    mod = obj.modifiers.new(MODIFIER_NAME, "ARMATURE")
    mod.object = arm
    mod.use_vertex_groups = True
    mod.use_bone_envelopes = False
    return obj


def _mesh_data(rig, surface, name):
    """The rest surface (rig frame, m) as mesh data."""
    verts = to_blender(engine_module("model.surface").pose_points(rig.rest, surface.local, surface.link))
    faces = np.asarray(surface.faces, dtype=np.int32)
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(verts))
    me.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    me.loops.add(faces.size)
    me.loops.foreach_set("vertex_index", faces.ravel())
    me.polygons.add(len(faces))
    me.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    me.update()
    me.validate()
    return me


def _bind(obj, rig, surface):
    """One vertex group per bone: every vertex with weight 1 in its link's group."""
    for i, bone_name in enumerate(rig.bone_names):
        vg = obj.vertex_groups.new(name=bone_name)
        idx = np.flatnonzero(surface.link == i)
        vg.add(idx.tolist(), 1.0, "REPLACE")


def is_rig_object(obj) -> bool:
    """True for an armature object built by :func:`build_rig`."""
    return obj is not None and obj.type == "ARMATURE" and PROP_RIG in obj


def rig_from_object(obj):
    """Re-load the engine rig of a HandHull armature object (from its custom properties).

    Raises ``RigError`` when ``obj`` is not a HandHull rig.
    """
    errors = engine_module("errors")
    if not is_rig_object(obj):
        raise errors.RigError(
            f"{getattr(obj, 'name', obj)!r} is not a HandHull armature (build one with build_rig)"
        )
    load_rig = engine_module("model.rig").load_rig
    side, length = str(obj[PROP_SIDE]), float(obj[PROP_HAND_LENGTH])
    kw = dict(side=side, hand_length_mm=length, forearm=has_forearm(obj))
    path = str(obj.get(PROP_RIG_FILE, ""))
    if path and Path(path).is_file():  # the rig file it was built from (a person's own shape)
        return load_rig(path, **kw)
    try:  # a built-in rig of an extension installed elsewhere since
        return load_rig(obj[PROP_RIG], **kw)
    except errors.RigError:
        raise errors.RigError(
            f"armature {obj.name!r}: its rig file {path!r} is missing and {obj[PROP_RIG]!r} is no "
            "built-in rig; put the file back or run Fit Hand Shape again"
        ) from None


def has_forearm(obj) -> bool:
    """Whether a HandHull armature was built with (or given) its forearm."""
    return bool(obj.get(PROP_FOREARM, 0))


def find_rigs(scene) -> list:
    """HandHull armature objects in ``scene``, sorted by name."""
    return sorted((o for o in scene.objects if is_rig_object(o)), key=lambda o: o.name)


def hand_mesh(arm):
    """The skinned mesh object of a HandHull armature (its child with ``handhull_mesh``)."""
    for child in arm.children:
        if child.type == "MESH" and PROP_MESH in child:
            return child
    raise engine_module("errors").RigError(f"armature {arm.name!r} has no HandHull mesh child")
