"""``python -m engine cameras convert IN OUT``: a chain through every format gives back the cameras,
formats guessed from the names or named, units and image sizes given; bad input exits 2 with one
line and writes nothing. The bare ``cameras --out F`` still generates a layout."""

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from engine.cameras.camera import load_cameras, make_layout
from engine.cameras.formats import read_cameras, write_cameras
from engine.cli import main
from tests.engine.cameras.test_formats import assert_same, distorted_rig
from tests.engine.cameras.test_formats_files import EXTRI, INTRI
from tests.helpers import ROOT


def cli(*args):
    return main([str(a) for a in args])


def test_bare_cameras_still_generates_a_layout(tmp_path, capsys):
    out = tmp_path / "c.json"
    assert cli("cameras", "--layout", "ring", "--count", "3", "--size", "96x72", "--out", out) == 0
    assert_same(load_cameras(out), make_layout("ring", 3, 500.0, 96, 72), tol=0)
    assert capsys.readouterr().out.startswith("wrote 3 cameras (ring, radius 500 mm, 96x72")
    assert cli("cameras", "--out", tmp_path / "d.json") == 0  # every default
    assert_same(load_cameras(tmp_path / "d.json"), make_layout("sphere", 8, 500.0, 640, 480), tol=0)


def test_convert_through_every_format(tmp_path, capsys):
    cams = distorted_rig()
    write_cameras(tmp_path / "start.json", cams)
    # member files name their folders; a new folder of OpenCV files needs --to
    chain = ["start.json", "calibration.toml", "em/intri.yml", "colmap/cameras.txt", "cv", "end.json"]
    steps = [
        (chain[0], chain[1], ()),
        (chain[1], chain[2], ()),
        (chain[2], chain[3], ()),
        (chain[3], chain[4], ("--to", "opencv")),
        (chain[4], chain[5], ()),
    ]
    for src, dst, extra in steps:
        assert cli("cameras", "convert", tmp_path / src, tmp_path / dst, *extra) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"wrote 8 cameras (handhull -> anipose) to {tmp_path / 'calibration.toml'}"
    assert out[3].startswith("wrote 8 cameras (colmap -> opencv)")
    assert_same(load_cameras(tmp_path / "end.json"), cams)
    assert sorted(p.name for p in (tmp_path / "em").iterdir()) == ["extri.yml", "intri.yml"]


def test_convert_with_units_and_named_formats(tmp_path):
    cams = distorted_rig(2)
    write_cameras(tmp_path / "calibration.toml", cams)
    # the toml's translations read as metres, written as mm: everything 1000 times further
    code = cli(
        "cameras",
        "convert",
        tmp_path / "calibration.toml",
        tmp_path / "rig",
        "--to",
        "colmap",
        "--from-units",
        "m",
    )
    assert code == 0
    back = read_cameras(tmp_path / "rig", "colmap")
    assert np.allclose([c.t for c in back], [c.t * 1000 for c in cams], rtol=1e-12)
    # an anipose file under another name, read with --from; written to EasyMocap in cm
    (tmp_path / "calib.txt").write_text((tmp_path / "calibration.toml").read_text())
    assert (
        cli(
            "cameras",
            "convert",
            tmp_path / "calib.txt",
            tmp_path / "e",
            "--from",
            "anipose",
            "--to",
            "easymocap",
            "--to-units",
            "cm",
        )
        == 0
    )
    assert_same(read_cameras(tmp_path / "e", units="cm"), cams)


def test_convert_gives_a_size_to_easymocap_cameras_without_one(tmp_path):
    (tmp_path / "em").mkdir()
    (tmp_path / "em" / "intri.yml").write_bytes(INTRI.encode())
    (tmp_path / "em" / "extri.yml").write_bytes(EXTRI.encode())
    assert cli("cameras", "convert", tmp_path / "em", tmp_path / "c.json") == 2
    assert not (tmp_path / "c.json").exists()
    assert cli("cameras", "convert", tmp_path / "em", tmp_path / "c.json", "--image-size", "640x480") == 0
    data = json.loads((tmp_path / "c.json").read_text())
    assert [(c["name"], c["width"], c["height"]) for c in data["cameras"]] == [
        ("01", 1280, 720),
        ("02", 640, 480),
    ]


BAD = {
    "missing_input": (
        ["convert", "{d}/missing.toml", "{d}/x.json"],
        "anipose camera file .*missing.toml does not exist",
    ),
    "unguessable_output": (
        ["convert", "{d}/ok.json", "{d}/newdir"],
        "cannot tell the camera format of .*newdir",
    ),
    "unguessable_input": (
        ["convert", "{d}/ok.dat", "{d}/x.json"],
        "cannot tell the camera format of .*ok.dat",
    ),
    "layout_option": (
        ["--count", "3", "convert", "{d}/ok.json", "{d}/x.toml"],
        "--count belongs to the layout",
    ),
    "out_option": (
        ["--out", "{d}/y.json", "convert", "{d}/ok.json", "{d}/x.toml"],
        "--out belongs to the layout",
    ),
    "no_out": ([], "the following arguments are required: --out"),
    "bad_to": (
        ["convert", "{d}/ok.json", "{d}/x.toml", "--to", "fbx"],
        "argument --to: invalid choice: 'fbx'",
    ),
    "bad_units": (
        ["convert", "{d}/ok.json", "{d}/x.toml", "--to-units", "ft"],
        "argument --to-units: invalid choice",
    ),
    "units_for_json": (
        ["convert", "{d}/ok.json", "{d}/x.json", "--to-units", "m"],
        "cameras.json is always in mm",
    ),
    "one_argument": (["convert", "{d}/ok.json"], "the following arguments are required: OUT"),
    "broken_input": (["convert", "{d}/broken.toml", "{d}/x.json"], "broken.toml is not valid TOML"),
    "bad_step": (["conv"], "invalid choice: 'conv'"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_input_exits_2_with_one_line(case, tmp_path, capsys):
    write_cameras(tmp_path / "ok.json", distorted_rig(2))
    (tmp_path / "ok.dat").write_text("x")
    (tmp_path / "broken.toml").write_text("[cam_0\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    args, match = BAD[case]
    capsys.readouterr()
    assert cli("cameras", *(a.format(d=tmp_path) for a in args)) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and err.startswith("error: ")
    assert re.search(match, err), err
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written


def test_convert_in_a_real_process(tmp_path):
    write_cameras(tmp_path / "c.json", distorted_rig(2))
    ok = subprocess.run(
        [
            sys.executable,
            "-m",
            "engine",
            "cameras",
            "convert",
            str(tmp_path / "c.json"),
            str(tmp_path / "c.toml"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert ok.returncode == 0 and ok.stderr == "" and "(handhull -> anipose)" in ok.stdout
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "engine",
            "cameras",
            "convert",
            str(tmp_path / "no.toml"),
            str(tmp_path / "x.json"),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and len(bad.stderr.splitlines()) == 1 and "does not exist" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "x.json").exists()
