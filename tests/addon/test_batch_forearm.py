"""python -m addon.batch --forearm on|off|auto: the panel's Forearm setting from the command line
(default: the scene's), refused with argparse's one line for any other value."""

import bpy
import pytest

import addon
from addon import batch
from addon.convert.inputs import rig_object
from addon.convert.keyframes import fcurve_keys
from addon.convert.rig import has_forearm, rig_from_object
from tests.helpers.addon_scene import make_scene

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _saved(tmp_path, forearm):
    """The rig's own hand at its pose, one frame of masks (<camera>.png), the scene's Forearm."""
    make_scene(tmp_path, count=4, level=6)
    bpy.context.scene.handhull.forearm = forearm
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return path


def _run(tmp_path, path, *extra):
    out = tmp_path / f"out{len(list(tmp_path.glob('out*.blend')))}.blend"
    args = ["--blend", str(path), "--masks", str(tmp_path / "masks"), "--frames", "1", "--out", str(out)]
    code = batch.main([*args, "--max-iter", "20", *extra])
    bpy.ops.wm.open_mainfile(filepath=str(out))
    return code, rig_object(bpy.context)


def test_batch_forearm_option_and_the_scene_default(tmp_path, capsys):
    path = _saved(tmp_path, "ON")
    code, arm = _run(tmp_path, path)  # no --forearm: the scene's On
    assert code == 0 and has_forearm(arm) and bpy.context.scene.handhull.forearm == "ON"
    assert fcurve_keys(arm, 'pose.bones["forearm.R"].rotation_euler', 0)[:, 0].tolist() == [1.0]
    code, arm = _run(tmp_path, path, "--forearm", "auto")  # no arm in these masks: off
    assert code == 0 and not has_forearm(arm) and rig_from_object(arm).n_dofs == 31
    assert bpy.context.scene.handhull.forearm == "AUTO"
    code, arm = _run(tmp_path, path, "--forearm", "off")
    assert code == 0 and not has_forearm(arm) and len(arm.data.bones) == 20
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:
        batch.main(
            ["--blend", str(path), "--masks", "m", "--frames", "1", "--out", "x", "--forearm", "maybe"]
        )
    assert e.value.code == 2
    assert "argument --forearm: invalid choice: 'maybe'" in capsys.readouterr().err
