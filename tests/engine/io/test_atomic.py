"""engine.io.atomic: outputs appear whole or not at all; OS errors are one OutputError naming the path."""

import json

import numpy as np
import pytest

from engine.errors import OutputError
from engine.io.atomic import atomic_dir, atomic_file, atomic_files, check_output, write_text
from engine.model.rig import load_rig
from engine.tracking.records import FrameRecord, PosesWriter, load_poses


def _listing(d):
    return sorted(str(p.relative_to(d)) for p in d.rglob("*"))


def test_a_file_appears_only_when_complete(tmp_path):
    target = tmp_path / "a" / "b" / "out.json"
    with atomic_file(target) as tmp:
        assert tmp.parent == target.parent and tmp.suffix == ".json" and tmp.name.startswith(".")
        tmp.write_text("half")
        assert not target.exists()
    assert target.read_text() == "half" and _listing(tmp_path) == ["a", "a/b", "a/b/out.json"]
    write_text(target, "new")  # replaces an existing file
    assert target.read_text() == "new"


def test_a_failure_leaves_nothing_not_even_the_folders_it_made(tmp_path):
    (tmp_path / "old.json").write_text("old")
    for target in (tmp_path / "x" / "y" / "out.json", tmp_path / "old.json"):
        with pytest.raises(KeyboardInterrupt), atomic_file(target) as tmp:
            tmp.write_text("half")
            raise KeyboardInterrupt
    assert _listing(tmp_path) == ["old.json"] and (tmp_path / "old.json").read_text() == "old"


def test_files_that_belong_together_appear_together(tmp_path):
    with pytest.raises(RuntimeError), atomic_files(tmp_path / "a.png", tmp_path / "a.json") as (p, j):
        p.write_bytes(b"png")
        raise RuntimeError("the second failed")
    assert _listing(tmp_path) == []
    with atomic_files(tmp_path / "a.png", tmp_path / "a.json") as (p, j):
        p.write_bytes(b"png")
        j.write_text("{}")
    assert _listing(tmp_path) == ["a.json", "a.png"]


def test_os_errors_name_the_path(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputError, match=r"afile is a file, not a folder"):
        with atomic_file(tmp_path / "afile" / "out.json") as tmp:
            tmp.write_text("x")
    with pytest.raises(OutputError, match=r"cannot write /dev/full: No space left on device"):
        write_text("/dev/full", "x" * 100_000)
    write_text("/dev/null", "a device is written in place")
    assert _listing(tmp_path) == ["afile"]


@pytest.mark.parametrize(
    "path, kind, match",
    [
        ("afile/out.json", "file", "afile is a file, not a folder"),
        ("afile/a/b/out.json", "file", "afile is a file, not a folder"),
        ("adir", "file", "it is a folder"),
        ("afile", "dir", "a file of that name is in the way"),
        ("", "file", "name is empty"),
    ],
)
def test_check_output_refuses_before_any_work(tmp_path, path, kind, match):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    with pytest.raises(OutputError, match=match):
        check_output(tmp_path / path if path else "", kind)
    assert _listing(tmp_path) == ["adir", "afile"]
    assert check_output(tmp_path / "new" / "deeper" / "out.json") == tmp_path / "new" / "deeper" / "out.json"
    assert _listing(tmp_path) == ["adir", "afile"]  # the check creates nothing


def test_a_folder_appears_whole_or_merges_into_an_existing_one(tmp_path):
    out = tmp_path / "masks"
    with pytest.raises(ValueError), atomic_dir(out) as tmp:
        (tmp / "cam01.png").write_bytes(b"1")
        raise ValueError("frame 2 unreadable")
    assert _listing(tmp_path) == []
    with atomic_dir(out) as tmp:
        (tmp / "cam01.png").write_bytes(b"1")
        (tmp / "seq").mkdir()
        (tmp / "seq" / "000001.png").write_bytes(b"1")
    (out / "keep.txt").write_text("mine")
    with atomic_dir(out) as tmp:
        (tmp / "cam01.png").write_bytes(b"2")
        (tmp / "seq").mkdir()
        (tmp / "seq" / "000002.png").write_bytes(b"2")
    assert _listing(tmp_path) == [
        "masks",
        "masks/cam01.png",
        "masks/keep.txt",
        "masks/seq",
        "masks/seq/000001.png",
        "masks/seq/000002.png",
    ]
    assert (out / "cam01.png").read_bytes() == b"2"


def _record(rig, frame):
    q = rig.zero_pose()
    return FrameRecord(frame, q, q, 0.01, 0.1, False, False, 3, 1.0, 2.0, "previous")


@pytest.mark.parametrize("stop", [None, "interrupted", "error"])
def test_poses_writer_keeps_the_frames_done_and_says_why_it_stopped(tmp_path, stop):
    rig = load_rig("hand31")
    out = tmp_path / "poses.jsonl"
    writer = PosesWriter(out, rig)
    assert _listing(tmp_path) == []  # nothing before the first frame
    for f in (1, 2):
        writer.write(_record(rig, f))
    assert not out.exists()  # the frames go to the hidden temporary until the end
    writer.close(stop, "why")
    frames, poses, _ = load_poses(out, rig)
    assert frames.tolist() == [1, 2] and np.allclose(poses, 0)
    last = json.loads(out.read_text().splitlines()[-1])
    if stop is None:
        assert last["frame"] == 2
    else:
        assert last == {"stopped": stop, "frames": 2, "reason": "why"}
    assert _listing(tmp_path) == ["poses.jsonl"]


def test_poses_writer_with_no_frame_done_leaves_nothing(tmp_path):
    writer = PosesWriter(tmp_path / "poses.jsonl", load_rig("hand31"))
    writer.close("error", "the first frame failed")
    assert _listing(tmp_path) == []
