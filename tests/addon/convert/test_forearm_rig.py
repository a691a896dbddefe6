"""The forearm in Blender: the armature of a rig with its forearm has a forearm bone that posing
drives (wrist.flex, wrist.dev) and reads back, keyframes key and the mesh follows as the engine's
surface does; a rig without it is built exactly as before; add_forearm gives one built without
it its forearm."""

import hashlib
import math

import bpy
import numpy as np
import pytest

from addon.convert import posing
from addon.convert import rig as rigbuild
from addon.convert.keyframes import fcurve_keys, key_pose, keyed_pose
from engine.errors import RigError
from engine.model.kinematics import forward
from engine.model.rig import KIND_ROTATION, load_rig
from engine.model.surface import build_surface, posed_vertices
from tests.helpers.addon_scene import evaluated_world_mm

pytestmark = pytest.mark.blender
#: The custom properties a HandHull armature of the hand alone has always had.
HAND_PROPS = {"handhull_rig", "handhull_rig_file", "handhull_side", "handhull_hand_length_mm"}


def _random_pose(rig, rng):
    q = rng.uniform(rig.dof_min, rig.dof_max)
    q[:3] = rng.uniform(-50, 50, 3)
    return q


def _float32_bound(rig, q):
    """Per DOF, the most a value can move through Blender's float32 channels (half an ulp of the
    stored radians or metres), in the DOF's unit."""
    rad = np.where(rig.dof_kind == KIND_ROTATION, np.radians(np.abs(q)), np.abs(q) / 1000.0)
    half_ulp = 0.5 * np.spacing(rad.astype(np.float32)).astype(np.float64)
    return np.where(rig.dof_kind == KIND_ROTATION, np.degrees(half_ulp), half_ulp * 1000.0) + 1e-12


def _mesh_digest(mesh_obj):
    me = mesh_obj.data
    co = np.empty(len(me.vertices) * 3, np.float32)
    me.vertices.foreach_get("co", co)
    faces = np.empty(len(me.polygons) * 3, np.int32)
    me.polygons.foreach_get("vertices", faces)
    return hashlib.sha256(co.tobytes() + faces.tobytes()).hexdigest()


@pytest.mark.parametrize("side", ["R", "L"])
def test_the_forearm_bone(side):
    rig = load_rig(side=side, hand_length_mm=180.0, forearm=True)
    surface = build_surface(rig)
    arm, mesh = rigbuild.build_rig(rig, surface)
    assert [b.name for b in arm.data.bones] == list(rig.bone_names)
    fore = arm.data.bones[f"forearm.{side}"]
    assert fore.parent.name == f"hand.{side}"
    rest = rig.rest[-1].copy()
    rest[:3, 3] /= 1000.0
    assert np.abs(np.array(fore.matrix_local) - rest).max() < 1e-6
    assert fore.length == pytest.approx(rig.lengths[-1] / 1000.0, abs=1e-6)
    pb = arm.pose.bones[fore.name]
    assert list(pb.lock_rotation) == [False, True, False]  # flexion about X, deviation about Z
    (c,) = pb.constraints
    assert c.type == "LIMIT_ROTATION"
    for k in (rig.dof_index("wrist.flex"), rig.dof_index("wrist.dev")):
        axis = "xyz"[rig.dof_axis[k]]
        lo, hi = sorted((rig.dof_sign[k] * rig.dof_min[k], rig.dof_sign[k] * rig.dof_max[k]))
        assert getattr(c, f"min_{axis}") == pytest.approx(math.radians(lo), abs=1e-6)
        assert getattr(c, f"max_{axis}") == pytest.approx(math.radians(hi), abs=1e-6)
    assert len(mesh.data.vertices) == surface.n_vertices and len(mesh.vertex_groups) == rig.n_links
    assert arm["handhull_forearm"] == 1
    again = rigbuild.rig_from_object(arm)
    assert again.has_forearm and again.dof_names == rig.dof_names and again.hand_length_mm == 180.0


@pytest.mark.parametrize("side", ["R", "L"])
def test_pose_bones_pose_round_trip_and_the_mesh_follows(side):
    """pose -> bones -> pose is exact up to Blender's float32 channels (at most 3.4e-6 deg at
    180 deg), and the forearm's vertices move as the engine's surface does."""
    rig = load_rig(side=side, forearm=True)
    surface = build_surface(rig)
    arm, mesh = rigbuild.build_rig(rig, surface, location=(0.1, -0.2, 0.05))
    arm.rotation_euler = (0.3, -0.5, 1.2)
    bpy.context.view_layer.update()
    base = posing.armature_base_mm(arm)
    rng = np.random.default_rng(12)
    worst_deg, worst_mm = 0.0, 0.0
    wrists = [(80.0, 20.0), (-70.0, -30.0), (35.5, -12.25)]
    for j in range(6):
        q = _random_pose(rig, rng)
        if j < len(wrists):
            q[31:] = wrists[j]  # the limits themselves, and an arbitrary pose
        posing.apply_pose(arm, rig, q)
        back = posing.read_pose(arm, rig)
        err = np.abs(back - q)
        assert (err <= _float32_bound(rig, q)).all(), rig.dof_names[
            int(np.argmax(err - _float32_bound(rig, q)))
        ]
        worst_deg = max(worst_deg, err[rig.dof_kind == KIND_ROTATION].max())
        mm = np.abs(evaluated_world_mm(mesh) - posed_vertices(surface, forward(rig, q, base))).max()
        worst_mm = max(worst_mm, mm)
    print(f"\nside {side}: round trip {worst_deg:.2e} deg, vertices {worst_mm:.4f} mm")
    assert worst_mm < 0.01
    q = rig.zero_pose()
    q[rig.dof_index("wrist.flex")] = 30.0
    posing.apply_pose(arm, rig, q)
    pb = arm.pose.bones[f"forearm.{side}"]
    k = rig.dof_index("wrist.flex")
    assert pb.rotation_euler[rig.dof_axis[k]] == pytest.approx(rig.dof_sign[k] * math.radians(30.0))


def test_keyframes_key_the_forearm():
    rig = load_rig(forearm=True)
    arm, _ = rigbuild.build_rig(rig)
    rng = np.random.default_rng(3)
    poses = np.array([_random_pose(rig, rng) for _ in range(3)])
    frames = [4, 9, 17]
    key_pose(arm, rig, frames, poses)
    for f, q in zip(frames, poses):
        assert (np.abs(keyed_pose(arm, rig, f) - q) <= _float32_bound(rig, q)).all()
        bpy.context.scene.frame_set(f)
        assert (np.abs(posing.read_pose(arm, rig) - q) <= _float32_bound(rig, q)).all()
    for axis in (0, 2):  # flexion and deviation channels of the forearm bone
        keys = fcurve_keys(arm, 'pose.bones["forearm.R"].rotation_euler', axis)
        assert keys[:, 0].tolist() == frames


def test_without_the_forearm_the_armature_is_as_before():
    """The hand alone: the 20 bones, the old properties only, the mesh of the hand's surface
    (whose digest tests/engine/model/test_forearm.py pins to the one before the forearm)."""
    hand = load_rig()
    arm, mesh = rigbuild.build_rig(hand)
    assert [b.name for b in arm.data.bones] == list(hand.bone_names) and len(arm.data.bones) == 20
    assert set(arm.keys()) == HAND_PROPS and not rigbuild.has_forearm(arm)
    assert rigbuild.rig_from_object(arm).n_dofs == 31
    surface = build_surface(hand)
    rest = posed_vertices(surface, hand.rest) / 1000.0  # the rest surface, rig frame, metres
    co = np.empty(len(mesh.data.vertices) * 3, np.float32)
    mesh.data.vertices.foreach_get("co", co)
    assert len(co) == 3 * 4820 and np.abs(co.reshape(-1, 3) - rest).max() < 1e-7
    # a forearm rig's mesh starts with the same vertices; the hand alone builds the same mesh twice
    _, other_mesh = rigbuild.build_rig(load_rig(forearm=True))
    co2 = np.empty(len(other_mesh.data.vertices) * 3, np.float32)
    other_mesh.data.vertices.foreach_get("co", co2)
    assert len(co2) > len(co) and np.array_equal(co2[: len(co)], co)
    assert _mesh_digest(mesh) == _mesh_digest(rigbuild.build_rig(hand)[1])


def test_add_forearm_to_an_armature_built_without_it():
    hand, rig = load_rig(side="L"), load_rig(side="L", forearm=True)
    arm, mesh = rigbuild.build_rig(hand)
    q = _random_pose(hand, np.random.default_rng(8))
    key_pose(arm, hand, [3], q[None])
    with pytest.raises(RigError, match="has no forearm"):
        rigbuild.add_forearm(arm, hand)
    with pytest.raises(RigError, match="not a HandHull rig of hand31 side R"):
        rigbuild.add_forearm(arm, load_rig(forearm=True))
    with pytest.raises(RigError, match="hand length 175 mm"):
        rigbuild.add_forearm(arm, load_rig(side="L", hand_length_mm=175.0, forearm=True))
    mat = bpy.data.materials.new("skin")
    mesh.data.materials.append(mat)
    assert rigbuild.add_forearm(arm, rig) is rig
    assert rigbuild.has_forearm(arm) and rigbuild.rig_from_object(arm).has_forearm
    assert rigbuild.hand_mesh(arm) is mesh and [g.name for g in mesh.vertex_groups] == list(rig.bone_names)
    assert list(mesh.data.materials) == [mat]
    assert np.allclose(keyed_pose(arm, hand, 3), q, atol=1e-4)  # the hand's keys are kept
    surface = build_surface(rig)
    qa = np.concatenate([q, [40.0, -20.0]])
    posing.apply_pose(arm, rig, qa)
    bpy.context.view_layer.update()
    got = evaluated_world_mm(mesh)
    assert np.abs(got - posed_vertices(surface, forward(rig, qa, posing.armature_base_mm(arm)))).max() < 0.01
    with pytest.raises(RigError, match="has its forearm already"):
        rigbuild.add_forearm(arm, rig)
    assert posing.read_pose(arm, hand).tolist() == posing.read_pose(arm, rig)[:31].tolist()


def test_import_poses_with_the_wrist_gives_the_armature_its_forearm(tmp_path):
    import json

    from addon.convert.sequence import key_sequence_file

    arm, _ = rigbuild.build_rig(load_rig())
    path = tmp_path / "poses.jsonl"
    dofs = [{"index.mp.flex": 20.0, "wrist.flex": 30.0, "wrist.dev": -10.0}, {"wrist.flex": -45.0}]
    path.write_text(
        "".join(json.dumps({"frame": f, "rig": "hand31", "dofs": d}) + "\n" for f, d in zip((5, 6), dofs))
    )
    frames, poses, _ = key_sequence_file(arm, path)
    rig = rigbuild.rig_from_object(arm)
    assert rigbuild.has_forearm(arm) and rig.n_dofs == 33 and poses.shape == (2, 33)
    assert np.allclose(keyed_pose(arm, rig, 5)[31:], [30.0, -10.0], atol=1e-4)
    assert np.allclose(keyed_pose(arm, rig, 6)[31:], [-45.0, 0.0], atol=1e-4)
    path.write_text(json.dumps({"frame": 7, "rig": "hand31", "dofs": {"index.mp.flex": 5.0}}) + "\n")
    key_sequence_file(arm, path)  # a file without the wrist keys it straight
    assert np.allclose(keyed_pose(arm, rig, 7)[31:], [0.0, 0.0], atol=1e-6)
