"""python -m addon.batch: open a scene, estimate a frame range, key the rig, save."""

import subprocess
import sys

import bpy
import numpy as np
import pytest

import addon
from addon import batch
from addon.convert.inputs import rig_object
from addon.convert.keyframes import fcurve_keys, keyed_pose
from addon.convert.posing import apply_pose
from addon.convert.rig import rig_from_object
from tests.helpers import ROOT
from tests.helpers.addon_scene import check_estimate, far_start, make_scene, render_moving_range

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


def _scene_file(tmp_path):
    """A saved scene: 6 cameras, masks of frames 1-3 where the fingers close (addon_scene's moving
    range), the rig at the far start from frame 1's truth. Returns (path, truths (3, d), start)."""
    arm, rig, q = make_scene(tmp_path, count=6, render=False)
    frames, truths, _ = render_moving_range(arm, rig, q, first=1, n=3)
    init = far_start(rig, truths[0])
    apply_pose(arm, rig, init)
    s = bpy.context.scene.handhull
    s.masks_dir = ""
    s.level = 6  # the command line's --level 7 overrides it
    path = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), check_existing=False)
    return path, truths, init


def _check_keyed(out, truths, init, frames):
    """Open the saved scene and check each keyed frame against its truth and the start."""
    bpy.ops.wm.open_mainfile(filepath=str(out))
    arm = rig_object(bpy.context)
    rig = rig_from_object(arm)
    assert fcurve_keys(arm, '["handhull_outside"]')[:, 0].tolist() == list(frames)
    for f in frames:
        est = keyed_pose(arm, rig, f)
        assert not np.isnan(est).any()
        # bounds: addon_scene.LIMITS. The scene, masks and start are the operators' range test's
        # (6 cameras, level 7, the far start), so are the estimates: measured 0.25 mm, 1.34 deg,
        # finger mean 0.97, max 2.61 deg at frame 1, at most 0.27, 0.99, 0.80, 3.33 after it
        check_estimate(est, truths[f - 1], init, what=f"batch, frame {f}")


def test_batch_keys_and_saves(tmp_path, capsys):
    path, truths, init = _scene_file(tmp_path)
    out = tmp_path / "out" / "result.blend"
    code = batch.main(
        [
            "--blend",
            str(path),
            "--masks",
            str(tmp_path / "masks"),
            "--frames",
            "1-3",
            "--level",
            "7",
            "--max-iter",
            "100",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 0, err
    assert "frame 1 of 3 (frame 1)" in err and "frame 3 of 3 (frame 3)" in err and "fps" in err
    _check_keyed(out, truths, init, [1, 2, 3])


def test_batch_refuses_bad_input(tmp_path, capsys):
    path, *_ = _scene_file(tmp_path)
    out = tmp_path / "r.blend"
    assert (
        batch.main(
            ["--blend", str(tmp_path / "no.blend"), "--masks", "m", "--frames", "1", "--out", str(out)]
        )
        == 2
    )
    assert "not found" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        batch.main(["--blend", str(path), "--masks", "m", "--frames", "5-1", "--out", str(out)])
    assert "empty" in capsys.readouterr().err
    assert (
        batch.main(
            ["--blend", str(path), "--masks", str(tmp_path / "none"), "--frames", "1-2", "--out", str(out)]
        )
        == 2
    )
    assert "masks folder" in capsys.readouterr().err and not out.exists()
    assert (
        batch.main(
            [
                "--blend",
                str(path),
                "--masks",
                str(tmp_path / "masks"),
                "--frames",
                "1-2",
                "--rig",
                "nope",
                "--out",
                str(out),
            ]
        )
        == 2
    )
    assert "no HandHull rig named" in capsys.readouterr().err


def test_batch_runs_as_a_module(tmp_path):
    path, truths, init = _scene_file(tmp_path)
    out = tmp_path / "m.blend"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "addon.batch",
            "--blend",
            str(path),
            "--masks",
            str(tmp_path / "masks"),
            "--frames",
            "1-1",
            "--level",
            "7",
            "--out",
            str(out),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,  # bpy 4.5 hangs on exit with the add-on still registered: fail, never stall
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert "frame 1 of 1" in r.stderr and out.is_file()
    _check_keyed(out, truths, init, [1])
