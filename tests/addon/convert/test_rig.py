"""The Blender armature and mesh are the engine's rig: rest frames, Euler convention, posed vertices."""

import math

import bpy
import numpy as np
import pytest
from mathutils import Euler

from addon.convert import rig as rigbuild
from addon.convert.posing import apply_pose, armature_base_mm
from engine.errors import RigError
from engine.model.kinematics import euler_matrix, forward
from engine.model.rig import EULER_MODES, KIND_ROTATION, load_rig
from engine.model.surface import build_surface, posed_vertices
from tests.helpers.addon_scene import evaluated_world_mm

pytestmark = pytest.mark.blender
MAX_VERTEX_ERROR_MM = 0.01


def _random_pose(rig, rng):
    q = rng.uniform(rig.dof_min, rig.dof_max)
    q[:3] = rng.uniform(-50, 50, 3)  # global translation, mm
    return q


@pytest.mark.parametrize("side", ["R", "L"])
def test_rest_matrices_bones_and_mesh(side):
    rig = load_rig(side=side, hand_length_mm=175.0)
    surface = build_surface(rig)
    bpy.context.scene.cursor.location = (0.5, 0.0, -0.25)
    arm, mesh = rigbuild.build_rig(rig, surface)
    bones = arm.data.bones
    assert [b.name for b in bones] == list(rig.bone_names)
    for i, name in enumerate(rig.bone_names):
        b = bones[name]
        rest_m = rig.rest[i].copy()
        rest_m[:3, 3] /= 1000.0
        assert np.abs(np.array(b.matrix_local) - rest_m).max() < 1e-6, name
        assert b.length == pytest.approx(rig.lengths[i] / 1000.0, abs=1e-7)
        assert not b.use_connect
        p = rig.parents[i]
        assert (b.parent.name if b.parent else None) == (rig.bone_names[p] if p >= 0 else None)
        assert arm.pose.bones[name].rotation_mode == rig.rotation_modes[i]
    me = mesh.data
    assert len(me.vertices) == surface.n_vertices and len(me.polygons) == len(surface.faces)
    faces = np.empty(len(me.polygons) * 3, np.int32)
    me.polygons.foreach_get("vertices", faces)
    assert np.array_equal(faces.reshape(-1, 3), surface.faces)
    assert mesh.parent == arm and [g.name for g in mesh.vertex_groups] == list(rig.bone_names)
    for index in range(0, len(me.vertices), 37):
        v = me.vertices[index]
        (g,) = v.groups
        assert g.group == surface.link[v.index] and g.weight == 1.0
    assert tuple(arm.location) == pytest.approx((0.5, 0.0, -0.25))  # the 3D cursor by default
    assert rigbuild.hand_mesh(arm) == mesh


def test_locks_and_limit_constraints():
    rig = load_rig()
    arm, _ = rigbuild.build_rig(rig)
    for i, name in enumerate(rig.bone_names):
        pb = arm.pose.bones[name]
        mine = np.flatnonzero(rig.dof_link == i)
        rot = {int(rig.dof_axis[k]): k for k in mine if rig.dof_kind[k] == KIND_ROTATION}
        loc = {int(rig.dof_axis[k]) for k in mine if rig.dof_kind[k] != KIND_ROTATION}
        assert list(pb.lock_rotation) == [a not in rot for a in range(3)], name
        assert list(pb.lock_location) == [a not in loc for a in range(3)], name
        assert any(pb.lock_location) == (i != 0)  # only the root translates
        cons = [c for c in pb.constraints if c.type == "LIMIT_ROTATION"]
        assert len(cons) == (1 if rot else 0)
        if not rot:
            continue
        c = cons[0]
        assert c.owner_space == "LOCAL"
        for a, axis in enumerate("xyz"):
            assert getattr(c, f"use_limit_{axis}")
            if a in rot:
                k = rot[a]
                lo, hi = sorted((rig.dof_sign[k] * rig.dof_min[k], rig.dof_sign[k] * rig.dof_max[k]))
            else:
                lo = hi = 0.0
            assert getattr(c, f"min_{axis}") == pytest.approx(math.radians(lo), abs=1e-6)
            assert getattr(c, f"max_{axis}") == pytest.approx(math.radians(hi), abs=1e-6)


def test_rig_identification_round_trip():
    rig = load_rig(side="L", hand_length_mm=201.0)
    arm, mesh = rigbuild.build_rig(rig, location=(0.1, 0.2, 0.3))
    assert tuple(arm.location) == pytest.approx((0.1, 0.2, 0.3))
    assert rigbuild.find_rigs(bpy.context.scene) == [arm]
    again = rigbuild.rig_from_object(arm)
    assert (again.name, again.side, again.hand_length_mm) == ("hand31", "L", 201.0)
    assert np.allclose(again.rest, rig.rest)
    with pytest.raises(RigError, match="not a HandHull armature"):
        rigbuild.rig_from_object(mesh)
    with pytest.raises(RigError, match="no HandHull mesh"):
        rigbuild.hand_mesh(mesh)


@pytest.mark.parametrize("mode", EULER_MODES)
def test_euler_convention_matches_mathutils(mode):
    rng = np.random.default_rng(11)
    order = ["XYZ".index(c) for c in mode]
    for _ in range(20):
        angles = rng.uniform(-math.pi, math.pi, 3)
        blender = np.array(Euler(angles.tolist(), mode).to_matrix())
        assert np.abs(blender - euler_matrix(angles, order)).max() < 1e-6


@pytest.mark.parametrize("side", ["R", "L"])
def test_blender_mesh_equals_engine_surface(side):
    """10 random poses within limits, armature moved and turned: vertices agree to 0.01 mm."""
    rng = np.random.default_rng(20240 + (side == "L"))
    rig = load_rig(side=side)
    surface = build_surface(rig)
    arm, mesh = rigbuild.build_rig(rig, surface, location=(0.137, -0.251, 0.089))
    arm.rotation_euler = (0.4, -0.7, 2.1)
    bpy.context.view_layer.update()
    base = armature_base_mm(arm)
    assert np.abs(base[:3, 3] - (137, -251, 89)).max() < 1e-3 and not np.allclose(base[:3, :3], np.eye(3))
    worst = 0.0
    for _ in range(10):
        q = _random_pose(rig, rng)
        apply_pose(arm, rig, q)
        err = np.abs(evaluated_world_mm(mesh) - posed_vertices(surface, forward(rig, q, base))).max()
        worst = max(worst, err)
    print(f"\nside {side}: max vertex error Blender vs engine over 10 poses = {worst:.6f} mm")
    assert worst < MAX_VERTEX_ERROR_MM


def test_limit_constraints_clamp_like_the_engine():
    """Bones set past their limits directly: Blender evaluates the clamped pose."""
    rig = load_rig()
    surface = build_surface(rig)
    arm, mesh = rigbuild.build_rig(rig, surface)
    q = rig.zero_pose()
    q[rig.dof_index("index.mp.flex")] = 40.0
    apply_pose(arm, rig, q)
    pip = arm.pose.bones["index.mid.R"]
    pip.rotation_euler[0] = math.radians(150.0)  # limit 110
    pip.rotation_euler[1] = 0.3  # no DOF about Y: locked to 0
    mp = arm.pose.bones["index.prox.R"]
    mp.rotation_euler[2] = -math.radians(35.0)  # index.mp.abd = 35 > 20 (axis -Z)
    clamped = q.copy()
    clamped[rig.dof_index("index.pip.flex")] = 110.0
    clamped[rig.dof_index("index.mp.abd")] = 20.0
    got = evaluated_world_mm(mesh)
    assert np.abs(got - posed_vertices(surface, forward(rig, clamped))).max() < MAX_VERTEX_ERROR_MM
    unclamped = clamped.copy()
    unclamped[rig.dof_index("index.pip.flex")] = 150.0
    assert np.abs(got - posed_vertices(surface, forward(rig, unclamped))).max() > 1.0
