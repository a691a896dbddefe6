"""Engine pose vectors <-> the pose bones of a HandHull armature.

Units and frames: pose values are the rig's DOF values (degrees for rotations, millimetres for
locations) in the rig frame, i.e. relative to the armature object. A rotation DOF adds
``sign * radians(value)`` to ``rotation_euler[axis]`` of its link's bone; a location DOF adds
``sign * value / 1000`` (metres) to ``location[axis]``. Pose-bone locations are in the bone's rest
frame; only the root has location DOFs and its rest frame is the identity at the origin, so they
map directly to the rig frame. The engine's ``forward(rig, q, base)`` then matches Blender with
``base = armature_base_mm(armature_object)``.

A rig with its forearm (``forearm.<side>``, a child of the hand bone) is posed by the same rule:
``wrist.flex`` and ``wrist.dev`` are rotation DOFs of that bone (about its X and Z), so
:func:`apply_pose` sets them, :func:`read_pose` reads them back and the keyframes key them. The
rig given must be the armature's (:func:`addon.convert.rig.rig_from_object`): a hand-only rig
reads an armature with a forearm by ignoring that bone.
"""

from __future__ import annotations

import math

import numpy as np

from ..core.runtime import engine_module
from ..core.units import MM_PER_UNIT, to_mm


def _check_armature(arm, rig):
    """Raise ``RigError`` unless ``arm`` has every bone of ``rig`` with the right rotation mode."""
    errors = engine_module("errors")
    if arm is None or arm.type != "ARMATURE" or arm.pose is None:
        raise errors.RigError(f"{getattr(arm, 'name', arm)!r} is not an armature object with a pose")
    bones = arm.pose.bones
    for bone_name, mode in zip(rig.bone_names, rig.rotation_modes):
        pb = bones.get(bone_name)
        if pb is None:
            raise errors.RigError(
                f"armature {arm.name!r} has no bone {bone_name!r} of rig {rig.name} "
                f"side {rig.side}; rebuild it with build_rig"
            )
        if pb.rotation_mode != mode:
            raise errors.RigError(f"bone {bone_name!r}: rotation mode {pb.rotation_mode}, rig needs {mode}")


def pose_channels(rig, q) -> tuple:
    """Per-bone Euler angles and locations of a pose vector.

    Returns
    -------
    euler : (n, 3) float64, radians
    location : (n, 3) float64, metres (bone rest frame)
    """
    euler, loc = engine_module("model.kinematics").link_basis(rig, q)
    return euler, loc / MM_PER_UNIT


def apply_pose(arm, rig, q) -> None:
    """Set the armature's pose bones to the pose vector ``q`` (DOFs not in the rig stay at rest).

    Parameters
    ----------
    arm : bpy.types.Object
        A HandHull armature of ``rig`` (see ``rigbuild.build_rig``).
    rig : engine.rig.Rig
    q : (d,) float64
        Degrees / millimetres, within the limits.

    Raises ``PoseError`` (bad shape, NaN, out of limits) or ``RigError`` (armature does not fit
    the rig) before any bone is changed.
    """
    q = np.array(q, dtype=np.float64)
    rig.check_limits(q)  # PoseError for shape, NaN and limits
    _check_armature(arm, rig)
    euler, loc = pose_channels(rig, q)
    for i, bone_name in enumerate(rig.bone_names):
        pb = arm.pose.bones[bone_name]
        pb.rotation_euler = euler[i].tolist()
        pb.location = loc[i].tolist()
        pb.scale = (1.0, 1.0, 1.0)


def apply_pose_dict(arm, rig, data) -> np.ndarray:
    """Validate a pose mapping (pose-file format, see ``engine.pose``) and apply it; returns q."""
    q = engine_module("model.pose").pose_from_dict(data, rig)
    apply_pose(arm, rig, q)
    return q


def apply_pose_file(arm, rig, path) -> np.ndarray:
    """Load a pose file (``engine.pose.load_pose``) and apply it; returns q."""
    q = engine_module("model.pose").load_pose(path, rig)
    apply_pose(arm, rig, q)
    return q


def read_pose(arm, rig) -> np.ndarray:
    """The pose vector (d,) of the armature's pose bones (degrees / mm), not clamped.

    Channels that no DOF drives are ignored.
    """
    _check_armature(arm, rig)
    kinds = engine_module("model.rig")
    q = np.zeros(rig.n_dofs)
    for k in range(rig.n_dofs):
        pb = arm.pose.bones[rig.bone_names[rig.dof_link[k]]]
        a = int(rig.dof_axis[k])
        if rig.dof_kind[k] == kinds.KIND_LOCATION:
            q[k] = rig.dof_sign[k] * pb.location[a] * MM_PER_UNIT
        else:
            q[k] = rig.dof_sign[k] * math.degrees(pb.rotation_euler[a])
    return q


def armature_base_mm(arm) -> np.ndarray:
    """The engine's ``base`` for ``forward``: the armature's ``matrix_world`` in mm, (4, 4) float64.

    Call ``view_layer.update()`` first after moving the object (matrix_world is stale until then).
    """
    return to_mm(arm.matrix_world)
