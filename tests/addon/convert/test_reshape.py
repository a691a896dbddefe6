"""reshape_rig (addon/convert/rig.py): an armature takes a person's own hand shape (a rig file of
the same bones) and keeps its keys; the posed mesh is the engine's surface of the new shape; a
rig of other bones is refused with nothing changed; the rig is re-loaded from its file."""

import tomllib

import bpy
import numpy as np
import pytest

from addon.convert import posing
from addon.convert import rig as rigbuild
from addon.convert.keyframes import key_pose, keyed_pose
from engine.errors import RigError
from engine.model.kinematics import forward
from engine.model.rig import load_rig, rig_path
from engine.model.surface import build_surface, posed_vertices
from tests.helpers.addon_scene import evaluated_world_mm

pytestmark = pytest.mark.blender


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(float(value)) if isinstance(value, float) else str(value)
    if isinstance(value, str):
        return '"' + value + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def _person_rig_file(tmp_path):
    """hand31 with longer index and ring phalanges, a thicker middle finger, named "person"."""
    data = tomllib.loads(rig_path("hand31").read_text(encoding="utf-8"))
    data["rig"]["name"] = "person"
    for lk in data["link"]:
        if lk["name"] in ("index.prox", "index.mid", "ring.prox"):
            lk["length"] = lk["length"] * 1.08
        if lk["name"].startswith("middle."):
            lk["radius"] = [r * 1.12 for r in lk["radius"]]
    lines = []
    for section in ("rig", "surface"):
        lines.append(f"[{section}]")
        lines += [f"{k} = {_toml(v)}" for k, v in data[section].items()]
    for lk in data["link"]:
        lines.append("[[link]]")
        lines += [f"{k} = {_toml(v)}" for k, v in lk.items()]
    path = tmp_path / "person.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_reshape_keeps_the_keys_and_follows_the_new_shape(tmp_path):
    old = load_rig(hand_length_mm=189.0)
    arm, mesh = rigbuild.build_rig(old, location=(0.0, 0.0, 0.0))
    rng = np.random.default_rng(4)
    poses = [np.clip(rng.uniform(old.dof_min, old.dof_max), -60, 60) for _ in range(2)]
    key_pose(arm, old, [1, 5], poses)
    new = load_rig(_person_rig_file(tmp_path), hand_length_mm=176.0)
    assert new.name == "person" and not np.allclose(new.lengths, old.lengths * 176 / 189)

    rigbuild.reshape_rig(arm, new)

    for i, name in enumerate(new.bone_names):
        assert arm.data.bones[name].length * 1000.0 == pytest.approx(new.lengths[i], abs=1e-4)
    for f, q in zip([1, 5], poses):
        np.testing.assert_allclose(keyed_pose(arm, new, f), q, atol=1e-4)
    again = rigbuild.rig_from_object(arm)  # from the file the armature now names
    assert again.name == "person" and np.allclose(again.lengths, new.lengths)
    assert np.allclose(again.radius, new.radius)
    surface = build_surface(new)
    assert len(mesh.data.vertices) == surface.n_vertices
    bpy.context.scene.frame_set(5)
    want = posed_vertices(surface, forward(new, posing.read_pose(arm, new)))
    np.testing.assert_allclose(evaluated_world_mm(mesh), want, atol=0.01)


def test_a_rig_of_other_bones_is_refused_and_nothing_changes():
    arm, mesh = rigbuild.build_rig(load_rig(), location=(0.0, 0.0, 0.0))
    lengths = [b.length for b in arm.data.bones]
    verts = len(mesh.data.vertices)
    with pytest.raises(RigError, match="does not fit armature"):
        rigbuild.reshape_rig(arm, load_rig(forearm=True))
    with pytest.raises(RigError, match="does not fit armature"):
        rigbuild.reshape_rig(arm, load_rig(side="L"))
    assert [b.length for b in arm.data.bones] == lengths and len(mesh.data.vertices) == verts
    assert arm["handhull_rig"] == "hand31"
