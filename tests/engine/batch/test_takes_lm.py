"""A take tracked in chunks with the LM, in this process: every chunk starts with the global search,
the output equals one ``track`` run of the whole take up to the seam, and the seam does not jump
(the switch to the later chunk moves the pose by at most SEAM_TOL more than that run's own motion).
And the command line: one line per take, a failing take reported with exit code 2, the others
written."""

import json

import numpy as np
import pytest

from engine import cli
from engine.batch.cluster import InProcess
from engine.batch.plan import load_batch
from engine.batch.run import Settings, run_batch
from engine.batch.seams import SEAM_TOL
from engine.model.rig import load_rig
from engine.tracking.records import load_poses
from tests.helpers.takes import make_batch


class Keep(InProcess):
    """The in-process runner, keeping every chunk's result (bridges too: they come through one)."""

    def __init__(self):
        super().__init__()
        self.kept = []

    def run(self, specs):
        for spec, res, err in super().run(specs):
            self.kept.append(res)
            yield spec, res, err

    def one(self, spec):
        res = super().one(spec)
        self.kept.append(res)
        return res


def test_chunks_start_with_the_search_and_the_seam_does_not_jump(tmp_path):
    # 10 frames of the fingers closing (the tracker tests' moving stretch): chunks 1-6 and 4-10
    path = make_batch(tmp_path / "in", {"m": (30, 10)})
    (take,) = load_batch(path)
    runner = Keep()
    report = run_batch([take], tmp_path / "out", runner, Settings(level=6, chunk=6, overlap=3))
    assert report["takes"][0]["status"] == "done"
    chunks = sorted((r for r in runner.kept if r.kind == "chunk"), key=lambda r: r.index)
    assert [c.frames for c in chunks] == [tuple(range(1, 7)), tuple(range(4, 11))]
    for c in chunks:  # each chunk's first frame is a fit from rest: the LM's global search
        assert c.records[0].init == "init" and c.records[0].iterations > 100
    frames, out, _ = load_poses(tmp_path / "out" / "m" / "poses.jsonl", load_rig())
    assert frames.tolist() == list(range(1, 11))
    # what one track run of the whole take gives up to the seam: chunk 0 (the same run over its
    # frames), continued by a bridge if the seam needed one
    cont = {r.frame: r.raw_pose for r in chunks[0].records}
    bridges = [r for r in runner.kept if r.kind == "bridge"]
    cont.update({r.frame: r.raw_pose for b in bridges for r in b.records})
    seam = json.loads((tmp_path / "out" / "m" / "quality.json").read_text())["seams"][0]
    s = seam["frame"]
    assert s is not None and 4 <= s <= 10
    i = s - 1  # row of the seam frame
    before = np.array([cont[f] for f in range(1, s)])
    assert np.abs(out[:i] - before).max() <= 1e-5  # before the seam: that run (as written, rounded)
    assert np.abs(out[i] - cont[s]).max() <= SEAM_TOL + 1e-5  # the later chunk agrees at the seam
    jump = np.abs(out[i] - out[i - 1])
    assert np.all(jump <= np.abs(cont[s] - cont[s - 1]) + SEAM_TOL + 1e-5)  # no jump beyond the motion
    if not bridges:  # a plain seam: the frame of least disagreement in the overlap
        assert 4 <= s <= 6 and seam["disagreement"] <= SEAM_TOL and seam["bridge_frames"] == 0


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli")
    return make_batch(root, {"ok": (20, 6), "bad": (40, 6)}, blank=("bad", 5))


def test_cli_reports_the_failing_take_and_writes_the_others(small, tmp_path, capsys):
    out = tmp_path / "out"
    args = ["takes", str(small), "--out", str(out), "--level", "6", "--solver", "torque"]
    code = cli.main([*args, "--chunk", "4", "--overlap", "2", "--in-process"])
    assert code == 2
    o, e = capsys.readouterr()
    assert "ok: 6 frames in 2 chunks" in o and "1 of 2 takes done" in o
    errors = e.strip().splitlines()
    assert errors[0].startswith("error: bad: failed: chunk 1 (frames 3-6): frame 5: the voxel model is empty")
    assert errors[-1].startswith("error: 1 of 2 takes failed: bad")
    assert sorted(p.name for p in (out / "ok").iterdir()) == ["poses.jsonl", "quality.json", "quality.png"]
    assert not (out / "bad").exists() and not list(out.glob(".*"))  # no temporaries left
    report = json.loads((out / "batch.json").read_text())
    assert [(t["name"], t["status"]) for t in report["takes"]] == [("ok", "done"), ("bad", "failed")]


@pytest.mark.parametrize(
    "extra, match",
    [
        (["--chunk", "4", "--overlap", "4"], "overlap must be 1 to chunk - 1"),
        (["--level", "11"], "--level must be 1 to 10"),
        (["--workers", "0"], "--workers must be at least 1"),
        (["--workers", "2", "--in-process"], "not allowed with argument"),
    ],
)
def test_cli_refuses_bad_options_before_any_work(small, tmp_path, capsys, extra, match):
    code = cli.main(["takes", str(small), "--out", str(tmp_path / "out"), *extra])
    assert code == 2
    err = capsys.readouterr().err
    assert match in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "out").exists()


def test_cli_refuses_a_bad_batch_file(tmp_path, capsys):
    (tmp_path / "b.json").write_text('{"takes": [{"name": "x"}]}')
    code = cli.main(["takes", str(tmp_path / "b.json"), "--out", str(tmp_path / "out"), "--in-process"])
    assert code == 2
    err = capsys.readouterr().err
    assert "batch take 'x'" in err and len(err.strip().splitlines()) == 1
