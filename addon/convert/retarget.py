"""Retarget the HandHull rig's animation onto another armature's hand, baked onto its own action.

Bone maps are JSON (``rigs/bonemaps/<preset>.json``; presets ``rigify_metarig``, ``rigify`` and
``mixamo``)::

    {"name": "...", "rig": "hand31", "bones": {"index.prox": "f_index.01.{side}", ...}}

keys are HandHull link names (no side suffix), values the target's bone names, where ``{side}``
becomes ``R``/``L`` and ``{Side}`` ``Right``/``Left`` (the source rig's side). Links left out are
not transferred (Mixamo has no finger metacarpals: their motion reaches the proximal bones,
which are placed in the world as the source's are).

The forearm: a map may name the rig file's optional link ``forearm`` (the presets do:
``forearm.{side}``, ``forearm_fk.{side}``, ``mixamorig:{Side}ForeArm``). When the source rig has
its forearm (``forearm.<side>``, driven by wrist.flex and wrist.dev) and the target has that bone,
the target's forearm turns as the source's does and the hand on it follows. HandHull's forearm
bone runs from the wrist back towards the elbow (its head is the wrist pivot), an armature's from
the elbow to the wrist: the forearm's offset lays the target's Y on the *reversed* source axis, so
the target's forearm points opposite to the source's bone, along the same arm, and keeps its
elbow (its head), and the angle between forearm and hand is the source's. When the source was
built without its forearm, or the target has no such bone, the pair is left out and everything
maps as before (the target's forearm keeps its own pose).

What is preserved: every mapped target bone points the way its source bone points, in world
space, on every frame, whatever the two rigs' rest poses, bone rolls, axes, lengths and object
transforms. Per mapped pair a constant offset ``O`` is found at rest: the target's rest frame
turned by the smallest rotation that lays its Y axis (the bone direction) on the source's, so
the target keeps its own roll, expressed in the source bone's rest frame. On a frame the target
bone's world rotation is ``S @ O`` (``S`` the source bone's posed world rotation), and its local
rotation follows from its parent's new pose. Only rotations are transferred: the target's bones
keep their own heads (its hand stays on its arm), so a longer target finger bends the same way
but reaches further. The target's own constraints are not evaluated (bake onto a rig whose
controls are plain FK bones, as the presets map).

The result is keyed per frame in bulk (``addon/convert/keyframes.py``) onto the target's action (its
current one, else a new ``HandHull <target>`` action) in each bone's own rotation mode
(quaternions kept sign-continuous, Euler angles compatible from frame to frame).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from mathutils import Euler, Matrix, Quaternion

from ..core.runtime import engine_module
from .keyframes import bone_path, ensure_channelbag, write_keys

BONEMAP_DIR = Path(__file__).resolve().parents[2] / "rigs" / "bonemaps"
PRESETS = ("rigify_metarig", "rigify", "mixamo")


def _errors():
    return engine_module("errors")


# -- bone maps --------------------------------------------------------------------------------


def load_bonemap(name_or_path) -> dict:
    """A bone map from a preset name (``"mixamo"``) or a JSON file; checked for shape."""
    p = Path(str(name_or_path))
    if str(name_or_path) in PRESETS:
        p = BONEMAP_DIR / f"{name_or_path}.json"
    if not p.is_file():
        raise _errors().RigError(
            f"bone map {name_or_path!r} not found (presets: {', '.join(PRESETS)}, or a .json file)"
        )
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise _errors().RigError(f"bone map {p}: cannot read it as JSON ({e})") from None
    return check_bonemap(data, str(p))


def check_bonemap(data, where="bone map") -> dict:
    """Validate a bone map mapping (see the module doc); returns it."""
    bones = data.get("bones") if isinstance(data, dict) else None
    if not isinstance(bones, dict) or not bones:
        raise _errors().RigError(
            f'{where}: expected {{"bones": {{"<HandHull link>": "<target bone>", ...}}}}'
        )
    for k, v in bones.items():
        if not isinstance(k, str) or not isinstance(v, str) or not v:
            raise _errors().RigError(f"{where}: bone {k!r} maps to {v!r}; every value must be a bone name")
    targets = list(bones.values())
    dup = sorted({t for t in targets if targets.count(t) > 1})
    if dup:
        raise _errors().RigError(f"{where}: target bone {dup[0]!r} is mapped twice")
    return data


def save_bonemap(path, bonemap) -> Path:
    """Write a bone map as JSON (for the user to edit); returns the path."""
    check_bonemap(bonemap)
    path = Path(path)
    engine_module("io.atomic").write_text(path, json.dumps(bonemap, indent=1) + "\n")
    return path


def resolve_bonemap(bonemap, rig, target) -> list:
    """``[(source bone, target bone), ...]`` for ``rig`` (source side) and the target armature.

    Raises ``RigError`` naming the links the rig lacks or the bones the target lacks. The rig
    file's optional links (the forearm) are left out when the rig or the target lacks them.
    """
    check_bonemap(bonemap)
    subs = {"side": rig.side, "Side": "Right" if rig.side == "R" else "Left"}
    pairs, missing = [], []
    optional = set(getattr(rig, "optional_links", ()))
    for link, pattern in bonemap["bones"].items():
        if link in optional and link not in rig.link_names:
            continue  # the rig was loaded without its forearm: nothing to transfer
        try:
            i = rig.link_index(link)
        except _errors().RigError:
            raise _errors().RigError(
                f"bone map names link {link!r}, which rig {rig.name} does not have "
                f"(links: {', '.join(rig.link_names)})"
            ) from None
        try:
            name = pattern.format(**subs)
        except (KeyError, IndexError, ValueError):
            raise _errors().RigError(
                f"bone map value {pattern!r}: only {{side}} and {{Side}} may be substituted"
            ) from None
        if name not in target.data.bones:
            if link in optional:
                continue  # the target has no forearm of that name: the hand maps as before
            missing.append(name)
        pairs.append((rig.bone_names[i], name))
    if missing:
        raise _errors().RigError(
            f"armature {target.name!r} has no bone {missing[0]!r}"
            + (f" (and {len(missing) - 1} more mapped bones)" if len(missing) > 1 else "")
            + ": choose the preset that matches it, or save the map as JSON and edit it"
        )
    return pairs


# -- the math ---------------------------------------------------------------------------------


def _rot(m) -> np.ndarray:
    """Rotation part (3, 3) of a 4x4 (scale removed column by column)."""
    r = np.array(m, dtype=np.float64)[:3, :3]
    return r / np.linalg.norm(r, axis=0)


def swing(a, b) -> np.ndarray:
    """Smallest rotation (3, 3) taking unit vector ``a`` to unit vector ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: half a turn about any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


def rest_offsets(source, target, pairs, reversed_bones=()) -> dict:
    """Per target bone the constant offset ``O`` (3, 3) of the module doc (rest poses, world).

    ``reversed_bones``: source bones that point against their target (HandHull's forearm, from
    the wrist to the elbow): the target's Y is laid on the reversed source axis.
    """
    s_obj, t_obj = _rot(source.matrix_world), _rot(target.matrix_world)
    out = {}
    for s_name, t_name in pairs:
        S0 = s_obj @ _rot(source.data.bones[s_name].matrix_local)
        T0 = t_obj @ _rot(target.data.bones[t_name].matrix_local)
        axis = -S0[:, 1] if s_name in reversed_bones else S0[:, 1]
        out[t_name] = S0.T @ swing(T0[:, 1], axis) @ T0
    return out


def _hierarchy(target) -> list:
    """Target bone names, parents before children."""
    bones = target.data.bones

    def depth(b):
        d = 0
        while b.parent is not None:
            b, d = b.parent, d + 1
        return d

    return sorted((b.name for b in bones), key=lambda n: depth(bones[n]))


def target_local_rotations(source, target, pairs, offsets) -> dict:
    """At the current (evaluated) frame: target bone -> its local rotation (3, 3) (basis frame)."""
    mapped = {t: s for s, t in pairs}
    s_obj = _rot(source.matrix_world)
    t_obj_inv = _rot(target.matrix_world).T
    bones, pose = target.data.bones, target.pose.bones
    posed: dict = {}  # armature-space 4x4 of every target bone after the retarget
    changed: set = set()
    out = {}
    for name in _hierarchy(target):
        bone = bones[name]
        rest = np.array(bone.matrix_local, dtype=np.float64)
        if bone.parent is None:
            chain = rest
        else:
            chain = posed[bone.parent.name] @ np.linalg.inv(np.array(bone.parent.matrix_local)) @ rest
        basis = np.array(pose[name].matrix_basis, dtype=np.float64)
        if name in mapped:
            S = s_obj @ _rot(source.pose.bones[mapped[name]].matrix)
            want = t_obj_inv @ S @ offsets[name]  # armature space
            head = (chain @ np.append(basis[:3, 3], 1.0))[:3]
            m = np.eye(4)
            m[:3, :3], m[:3, 3] = want, head
            posed[name] = m
            changed.add(name)
            local = _rot(chain).T @ want
            out[name] = local
        elif bone.parent is not None and bone.parent.name in changed:
            posed[name] = chain @ basis
            changed.add(name)
        else:
            posed[name] = np.array(pose[name].matrix, dtype=np.float64)
    return out


def _channels(pb, rot, prev):
    """(data path channel, values) of rotation ``rot`` (3, 3) in the pose bone's rotation mode."""
    m = Matrix(rot.tolist())
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        q = m.to_quaternion()
        if prev is not None and Quaternion(prev).dot(q) < 0:
            q.negate()
        return "rotation_quaternion", tuple(q)
    if mode == "AXIS_ANGLE":
        axis, angle = m.to_quaternion().to_axis_angle()
        return "rotation_axis_angle", (angle, *axis)
    e = m.to_euler(mode, Euler(prev, mode)) if prev is not None else m.to_euler(mode)
    return "rotation_euler", tuple(e)


def retarget(source, target, frames, bonemap="rigify_metarig", context=None, rig=None) -> dict:
    """Retarget the source armature's motion over ``frames`` onto ``target`` and key it there.

    Parameters
    ----------
    source : bpy.types.Object
        The HandHull armature (animated: keyed, or posed by constraints).
    target : bpy.types.Object
        The armature to animate.
    frames : iterable of int
    bonemap : str or dict
        A preset name, a JSON path, or a bone map mapping (see the module doc).
    rig : engine Rig, optional
        The source's rig (default: read from the armature's properties).

    Returns
    -------
    dict
        ``pairs`` [(source bone, target bone)], ``frames`` (list), ``action`` (name), ``fcurves``.
    """
    import bpy

    from .rig import rig_from_object

    ctx = context or bpy.context
    errors = _errors()
    if target is None or target.type != "ARMATURE":
        raise errors.RigError(
            f"{getattr(target, 'name', target)!r} is not an armature: pick the target armature"
        )
    if target == source:
        raise errors.RigError("the target is the HandHull rig itself: pick another armature")
    frames = [int(f) for f in frames]
    if not frames:
        raise errors.HandHullError("the frame range is empty: set an end frame at or after the start frame")
    rig = rig_from_object(source) if rig is None else rig
    bm = check_bonemap(bonemap) if isinstance(bonemap, dict) else load_bonemap(bonemap)
    pairs = resolve_bonemap(bm, rig, target)
    scene = ctx.scene
    original = scene.frame_current
    ctx.view_layer.update()
    arm_bones = {rig.bone_names[i] for i in range(rig.n_links) if rig.arm[i]}  # the forearm
    offsets = rest_offsets(source, target, pairs, arm_bones)
    values: dict = {}
    prev: dict = {}
    try:
        for f in frames:
            scene.frame_set(f)
            for name, rot in target_local_rotations(source, target, pairs, offsets).items():
                channel, v = _channels(target.pose.bones[name], rot, prev.get(name))
                prev[name] = v
                values.setdefault((name, channel), []).append(v)
    finally:
        scene.frame_set(original)
    action, _, cb = ensure_channelbag(target)
    n = 0
    for (name, channel), rows in values.items():
        rows = np.array(rows)
        for i in range(rows.shape[1]):
            write_keys(cb, bone_path(name, channel), i, frames, rows[:, i], group=name)
            n += 1
    scene.frame_set(original)
    return {"pairs": pairs, "frames": frames, "action": action.name, "fcurves": n}
