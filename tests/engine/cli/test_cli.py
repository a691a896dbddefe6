"""The command line: each subcommand works end to end; bad input is one line and exit code 2."""

import argparse
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from engine.cameras.camera import load_cameras
from engine.capture.masks import load_masks
from engine.cli import build_parser, main
from engine.cli.bench import BENCHMARKS
from engine.model.rig import load_rig
from engine.synth.raster import simulate
from tests.helpers import ROOT


def run(*args):
    """The real command in a subprocess: (exit code, stdout, stderr)."""
    p = subprocess.run(
        [sys.executable, "-m", "engine", *map(str, args)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    return p.returncode, p.stdout, p.stderr


def cli(*args):
    return main([str(a) for a in args])


def test_rig_list_dofs_text_and_json(capsys):
    assert cli("rig", "--list-dofs") == 0
    out = capsys.readouterr().out
    assert "index.mp.flex" in out and "thumb.ip.flex" in out and len(out.splitlines()) == 32
    assert cli("rig", "--list-dofs", "--json", "--side", "L") == 0
    table = json.loads(capsys.readouterr().out)
    assert len(table) == 31 and set(table[0]) == {"name", "min", "max", "unit"}
    assert {"name": "index.pip.flex", "min": 0.0, "max": 110.0, "unit": "deg"} in table


def test_cameras_simulate_surface_pipeline(tmp_path, capsys):
    cams = tmp_path / "cameras.json"
    assert (
        cli(
            "cameras",
            "--layout",
            "ring",
            "--count",
            "4",
            "--radius",
            "450",
            "--size",
            "160x120",
            "--out",
            cams,
        )
        == 0
    )
    cams_loaded = load_cameras(cams)
    assert len(cams_loaded) == 4 and cams_loaded[0].width == 160
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps({"rig": "hand31", "side": "R", "dofs": {"index.mp.flex": 50}}))
    assert cli("simulate", "--pose", pose, "--cameras", cams, "--out", tmp_path / "masks") == 0
    rig = load_rig()
    masks = load_masks(tmp_path / "masks", cams_loaded)
    expected = simulate(rig, rig.pose_vector({"index.mp.flex": 50}), cams_loaded)
    assert all(np.array_equal(a, b) for a, b in zip(masks, expected))
    assert cli("surface", "--pose", pose, "--out", tmp_path / "hand.obj") == 0
    assert (tmp_path / "hand.obj").read_text().count("\nv ") > 3000


@pytest.mark.parametrize(
    "args, message",
    [
        (["rig", "--rig", "nosuch"], "rig file .* not found"),
        (["rig", "--side", "X"], "invalid choice"),
        (["cameras", "--size", "640by480", "--out", "x.json"], "not WIDTHxHEIGHT"),
        (["cameras", "--count", "0", "--out", "x.json"], "camera count"),
        (["cameras", "--radius", "100", "--out", "x.json"], "must exceed the framed radius"),
        (
            ["simulate", "--pose", "missing.json", "--cameras", "c.json", "--out", "m"],
            "pose file .* not found",
        ),
        (["frobnicate"], "invalid choice"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(tmp_path, args, message):
    code, out, err = run(*args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in err


def test_out_of_range_pose_on_the_command_line(tmp_path):
    pose = tmp_path / "pose.json"
    pose.write_text(json.dumps({"rig": "hand31", "dofs": {"index.pip.flex": 300}}))
    cams = tmp_path / "c.json"
    assert cli("cameras", "--count", "2", "--out", cams) == 0
    code, _, err = run("simulate", "--pose", pose, "--cameras", cams, "--out", tmp_path / "m")
    assert code == 2 and "index.pip.flex" in err and "[0, 110]" in err


def _commands(parser, path=()):
    """Every (command path, parser) under ``parser``: commands and their steps (``calib run``)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield path + (name,), sub
                yield from _commands(sub, path + (name,))


COMMANDS = list(_commands(build_parser()))


TOP = (
    "rig",
    "cameras",
    "simulate",
    "surface",
    "carve",
    "track",
    "takes",
    "shape",
    "calib",
    "silhouettes",
    "run",
    "fit",
    "export",
    "table1",
    "bench",
    "warmup",
)


def test_the_command_tree_is_complete():
    """The help tests below walk the parser: it must hold every command and every step."""
    paths = [p for p, _ in COMMANDS]
    assert [p[0] for p in paths if len(p) == 1] == list(TOP)
    steps = [
        ("cameras", "convert"),
        ("calib", "board"),
        ("calib", "run"),
        ("calib", "offsets"),
        ("export", "keypoints"),
        ("export", "bvh"),
    ]
    assert [p for p in paths if len(p) > 1] == steps


@pytest.mark.parametrize("path", [p for p, _ in COMMANDS], ids=" ".join)
def test_every_command_and_step_has_help(path, capsys):
    parser = dict(COMMANDS)[path]
    with pytest.raises(SystemExit) as e:
        main([*path, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: python -m engine {' '.join(path)} ")
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if isinstance(action, argparse._SubParsersAction):
            for step in action._choices_actions:  # every step listed with its one-line help
                listed = re.search(rf"^\s+{re.escape(step.dest)}\s+\S", out, re.M)
                assert step.help and listed, (path, step.dest)
            continue
        # documented: a help text, and every spelling of the option in the printed help
        assert action.help and action.help != argparse.SUPPRESS, (path, action.dest)
        for option in action.option_strings:
            assert re.search(rf"(^|[\s\[,]){re.escape(option)}(?=[\s,\]]|$)", out, re.M), (path, option)
        if not action.option_strings and action.choices:
            for choice in action.choices:  # a positional's choices (bench WHAT) are listed
                assert re.search(rf"\b{re.escape(choice)}\b", out), (path, choice)


@pytest.mark.parametrize("which", BENCHMARKS)
def test_help_of_each_benchmark(which, capsys):
    with pytest.raises(SystemExit) as e:
        main(["bench", which, "--help"])
    out = capsys.readouterr().out
    assert e.value.code == 0 and out.startswith("usage: python -m engine bench ") and which in out


def test_help_of_a_step_in_a_real_process():
    code, out, err = run("calib", "run", "--help")
    assert code == 0 and err == "" and out.startswith("usage: python -m engine calib run ")
    assert "--images" in out and "--offset CAMERA=N" in out


@pytest.mark.parametrize("out", ["afile/x.json", "afile/sub/x.json"])
def test_an_output_path_through_a_file_is_one_line_and_exit_code_2(tmp_path, capsys, out):
    (tmp_path / "afile").write_text("")
    assert cli("cameras", "--count", "2", "--out", tmp_path / out) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "afile" in err


def test_the_help_lists_every_command_in_order(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    listed = [m.group(1) for m in re.finditer(r"^    (\S+)", out, re.M)]
    assert listed == list(TOP)


def test_rig_list_dofs_with_the_forearm(capsys):
    assert cli("rig", "--list-dofs", "--forearm", "on") == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 34 and lines[-2].split()[:3] == ["wrist.flex", "-70", "80"]
    assert lines[-1].split()[:3] == ["wrist.dev", "-30", "20"]
    assert cli("rig", "--list-dofs", "--forearm", "auto") == 2  # no masks to decide on
    assert "invalid choice: 'auto'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def forearm_scene(tmp_path_factory):
    """A subject with its bare forearm out of 8 pictures (160 x 120), and the rig's own hand."""
    from engine.cameras.camera import make_layout, save_cameras
    from engine.capture.masks import save_masks
    from engine.model.pose import save_pose
    from engine.synth.subjects import random_subject, subject_masks

    d = tmp_path_factory.mktemp("forearm")
    cams = make_layout("sphere", 8, 500.0, 160, 120)
    save_cameras(d / "cameras.json", cams)
    sub = random_subject(4, forearm=True)
    rig = load_rig(forearm=True)
    q = rig.zero_pose()
    q[rig.dof_index("index.mp.flex")] = 30.0
    q[rig.dof_index("global.ty")] = 20.0
    q[rig.dof_index("wrist.flex")] = -20.0  # the subject's (20, 5)
    q[rig.dof_index("wrist.dev")] = 5.0
    save_masks(d / "arm", cams, subject_masks(sub, q[:31], cams, (20.0, 5.0)))
    hand = load_rig()
    save_masks(d / "hand", cams, simulate(hand, q[:31], cams))
    save_pose(d / "init.json", rig, q)
    return d


@pytest.mark.parametrize(
    "folder, mode, wrist", [("arm", "auto", True), ("hand", "auto", False), ("arm", "off", False)]
)
def test_fit_forearm_auto_decides_on_the_masks(forearm_scene, capsys, folder, mode, wrist):
    d = forearm_scene
    out = d / f"fit_{folder}_{mode}.json"
    args = ["fit", "--cameras", d / "cameras.json", "--masks", d / folder, "--level", "6"]
    assert cli(*args, "--init", d / "init.json", "--forearm", mode, "--out", out) == 0
    pose = json.loads(out.read_text())
    assert ("wrist.flex" in pose["dofs"]) is wrist and pose["stats"]["forearm"] is wrist
    assert f"forearm {'on' if wrist else 'off'}" in capsys.readouterr().out
    assert cli(*args, "--forearm", "sometimes", "--out", out) == 2
    assert "invalid choice: 'sometimes'" in capsys.readouterr().err


@pytest.fixture(scope="module")
def lost_case(tmp_path_factory):
    """An open hand's masks (6 cameras, 320x240) and two starts: the truth and a fist in its place."""
    tmp = tmp_path_factory.mktemp("lost")
    cams = tmp / "cameras.json"
    assert cli("cameras", "--count", "6", "--size", "320x240", "--out", cams) == 0
    truth = {"index.mp.flex": 10, "middle.mp.flex": 10, "ring.mp.flex": 12, "little.mp.flex": 15}
    fist = {
        f"{d}.{j}": v
        for d in ("index", "middle", "ring", "little")
        for j, v in (("mp.flex", 85), ("pip.flex", 100))
    }
    for name, dofs in (("truth", truth), ("fist", fist)):
        (tmp / f"{name}.json").write_text(json.dumps({"rig": "hand31", "dofs": dofs}))
    assert cli("simulate", "--pose", tmp / "truth.json", "--cameras", cams, "--out", tmp / "masks") == 0
    for png in (tmp / "masks").glob("*.png"):  # the same masks as a one-frame sequence
        (tmp / "seq" / png.stem).mkdir(parents=True)
        (tmp / "seq" / png.stem / "000001.png").write_bytes(png.read_bytes())
    return tmp


def test_a_lost_fit_is_written_with_one_warning_line(lost_case, capsys):
    tmp = lost_case
    common = ["--cameras", tmp / "cameras.json", "--masks", tmp / "masks", "--level", "6"]
    assert (
        cli("fit", *common, "--init", tmp / "fist.json", "--max-iter", "6", "--out", tmp / "lost.json") == 0
    )
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    assert re.fullmatch(r"warning: the fit looks lost \(.*%.*\); check the masks and cameras", err[0]), err[0]
    assert json.loads((tmp / "lost.json").read_text())["lost"] is True
    assert (
        cli("fit", *common, "--init", tmp / "truth.json", "--max-iter", "20", "--out", tmp / "good.json") == 0
    )
    assert capsys.readouterr().err == ""
    assert json.loads((tmp / "good.json").read_text())["lost"] is False


def test_track_warns_once_per_lost_frame_and_marks_the_record(lost_case, capsys):
    from engine.tracking.records import load_poses

    tmp = lost_case
    args = ["track", "--cameras", tmp / "cameras.json", "--masks", tmp / "seq", "--frames", "1-1"]
    args += ["--level", "6", "--init", tmp / "fist.json", "--recover", "none", "--option", "max_iter=6"]
    assert cli(*args, "--no-progress", "--out", tmp / "poses.jsonl") == 0
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("warning: frame 1: the fit looks lost ("), err
    assert err[0].endswith("; check the masks and cameras")
    _, _, quality = load_poses(tmp / "poses.jsonl", load_rig())
    assert quality[0]["lost"] is True


@pytest.mark.parametrize(
    "folder, mode, wrist", [("arm", "auto", True), ("hand", "auto", False), ("hand", "on", True)]
)
def test_track_forearm_is_the_trackers_mode(forearm_scene, capsys, folder, mode, wrist):
    """``track --forearm`` is SequenceJob's forearm mode, decided on the first frame's masks."""
    d = forearm_scene
    seq = d / f"seq_{folder}"
    for png in (d / folder).glob("*.png"):
        (seq / png.stem).mkdir(parents=True, exist_ok=True)
        (seq / png.stem / "000001.png").write_bytes(png.read_bytes())
    out = d / f"track_{folder}_{mode}.jsonl"
    args = ["track", "--cameras", d / "cameras.json", "--masks", seq, "--frames", "1-1", "--level", "6"]
    args += ["--init", d / "init.json", "--recover", "none", "--option", "max_iter=2", "--no-progress"]
    assert cli(*args, "--forearm", mode, "--out", out) == 0
    line = json.loads(out.read_text().splitlines()[0])
    assert ("wrist.flex" in line["dofs"]) is wrist
    assert f"forearm {'on' if wrist else 'off'}" in capsys.readouterr().out
