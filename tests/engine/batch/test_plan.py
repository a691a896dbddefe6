"""The batch file, the chunk plan and the joining of chunks (no cluster, no tracking)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from engine.batch.chunk import ChunkResult
from engine.batch.plan import chunk_bounds, load_batch
from engine.batch.seams import SEAM_TOL, choose_seam, stitch
from engine.errors import HandHullError
from engine.tracking.records import FrameRecord
from tests.helpers import ROOT

# -- chunks -----------------------------------------------------------------------------------


@pytest.mark.parametrize("chunk, overlap", [(5, 2), (8, 3), (120, 12), (10, 9)])
def test_chunks_cover_the_take_and_share_exactly_the_overlap(chunk, overlap):
    for n in range(1, 400, 7):
        b = chunk_bounds(n, chunk, overlap)
        assert b[0][0] == 0 and b[-1][1] == n
        if n <= chunk:
            assert b == [(0, n)]
            continue
        for (_, a1), (b0, b1) in zip(b, b[1:]):
            assert a1 - b0 == overlap  # exactly the overlap shared
            assert b1 > a1  # every chunk brings new frames
        lengths = [s - a for a, s in b]
        assert max(lengths) - min(lengths) <= 1
        assert abs(np.mean(lengths) - chunk) <= (chunk - overlap) / 2 + 1  # about the chunk asked for


def test_chunk_options_are_checked():
    for chunk, overlap in ((1, 0), (5, 0), (5, 5), (5, -1), (True, 1), (5.0, 2)):
        with pytest.raises(HandHullError, match="chunk|overlap"):
            chunk_bounds(50, chunk, overlap)


# -- the batch file ---------------------------------------------------------------------------


def _write(tmp_path, data):
    p = tmp_path / "batch.json"
    p.write_text(json.dumps(data))
    return p


def test_batch_file_defaults_and_relative_paths(tmp_path):
    p = _write(
        tmp_path,
        {
            "defaults": {"cameras": "cams.json", "side": "L"},
            "takes": [
                {"name": "t1", "masks": "m1", "frames": "3-7"},
                {"name": "t2", "masks": "/abs/m2", "frames": "9", "side": "R", "hand_length": 175},
            ],
        },
    )
    t1, t2 = load_batch(p)
    assert (t1.name, t1.masks, t1.cameras) == ("t1", tmp_path / "m1", tmp_path / "cams.json")
    assert (t1.frames, t1.side) == ((3, 4, 5, 6, 7), "L")
    assert (t2.masks, t2.frames, t2.side, t2.hand_length, t2.forearm) == (
        Path("/abs/m2"),
        (9,),
        "R",
        175.0,
        "auto",
    )


def test_a_relative_batch_file_gives_absolute_paths(tmp_path, monkeypatch):
    _write(tmp_path, {"takes": [{"name": "t", "masks": "m", "frames": "1", "cameras": "c.json"}]})
    monkeypatch.chdir(tmp_path)
    (t,) = load_batch("batch.json")  # a worker may run in another folder
    assert t.masks == tmp_path / "m" and t.cameras == tmp_path / "c.json"


T = {"name": "a", "masks": "m", "frames": "1", "cameras": "c"}


@pytest.mark.parametrize(
    "data, match",
    [
        ({"takes": []}, "non-empty list"),
        ({"takes": [{"name": "a", "masks": "m", "frames": "1-2"}]}, "'cameras' is missing"),
        ({"takes": [{"name": "a/b", "masks": "m", "frames": "1", "cameras": "c"}]}, "take name"),
        ({"takes": [{**T, "fps": 30}]}, "unknown key 'fps'"),
        ({"takes": [{"name": "a", "masks": "m", "frames": "1", "cameras": "c"}] * 2}, "given twice"),
        ({"takes": [{"name": "a", "masks": "m", "frames": "1", "cameras": "c", "side": "X"}]}, "side"),
        ({"takes": [{"name": "a", "masks": "m", "frames": "2-1", "cameras": "c"}]}, "2-1"),
        ({"takes": [{**T, "hand_length": "x"}]}, "hand_length"),
        ({"defaults": {"frames": "1"}, "takes": [{"name": "a"}]}, "defaults"),
        ({"takes": [], "extra": 1}, "extra|non-empty"),
    ],
)
def test_bad_batch_files_are_refused_naming_the_take(tmp_path, data, match):
    with pytest.raises(HandHullError, match=match):
        load_batch(_write(tmp_path, data))


# -- joining chunks ---------------------------------------------------------------------------


def _rec(frame, q, lost=False):
    q = np.asarray(q, dtype=np.float64)
    return FrameRecord(frame, q.copy(), q.copy(), 0.0, 0.0, lost, False, 1, 0.0, 0.0, "previous")


def _chunk(index, frames, poses, lost=(), kind="chunk"):
    records = [_rec(f, p, f in lost) for f, p in zip(frames, poses)]
    return ChunkResult("t", index, kind, tuple(frames), records)


def _track(frames, offset=0.0):
    """A smooth 'motion': pose = [frame, 2 frame] (+ offset)."""
    return [np.array([f, 2.0 * f]) + offset for f in frames]


def _no_bridge(*_):
    raise AssertionError("no bridge should be needed")


def test_seam_at_the_best_agreeing_frame_whatever_the_order():
    a = _chunk(0, range(1, 9), _track(range(1, 9)))
    # b settles: 10 deg off at its first frame, then 1, then 0.3, then 0.01, 0.02
    offs = {6: 10.0, 7: 1.0, 8: 0.3}
    b_poses = [np.array([f, 2.0 * f]) + offs.get(f, 0.0) for f in range(6, 14)]
    b = _chunk(1, range(6, 14), b_poses)
    for chunks in ([a, b], [b, a]):
        records, seams = stitch(chunks, _no_bridge)
        assert [r.frame for r in records] == list(range(1, 14))
        assert [r is x for r, x in zip(records, a.records[:7] + b.records[2:])] == [True] * 13
        assert seams[0].frame == 8 and seams[0].disagreement == pytest.approx(0.3) and seams[0].bridge == 0


def test_lost_frames_are_never_the_seam():
    a = _chunk(0, range(1, 6), _track(range(1, 6)))
    b = _chunk(1, range(3, 9), _track(range(3, 9)), lost={3, 4})
    frame, d = choose_seam(a.records, b.records)
    assert frame == 5 and d == 0.0


def test_a_seam_that_disagrees_is_bridged_from_the_earlier_chunk():
    a = _chunk(0, range(1, 6), _track(range(1, 6)))
    b = _chunk(1, range(4, 11), _track(range(4, 11), offset=5 * SEAM_TOL))  # never agrees
    calls = []

    def bridge(after, init, frames, until):
        calls.append((after, init.copy(), frames, [f for f, _ in until]))
        # tracks on from a, meets b at frame 8
        poses = [np.array([f, 2.0 * f]) + (0.0 if f < 8 else 5 * SEAM_TOL) for f in frames[:3]]
        res = _chunk(after, frames[:3], poses, kind="bridge")
        res.stopped_at = 8
        return res

    records, seams = stitch([a, b], bridge)
    assert len(calls) == 1
    after, init, frames, until = calls[0]
    assert after == 0 and np.array_equal(init, a.records[-1].raw_pose)  # from a's last shared frame
    assert frames == (6, 7, 8, 9, 10) and until == [6, 7, 8, 9, 10]
    assert [r.frame for r in records] == list(range(1, 11))
    # a, the bridge's frames 6 and 7, then b from frame 8 where the bridge met it
    assert all(r is x for r, x in zip(records[:5], a.records))
    assert not any(r is x for r in records[5:7] for x in a.records + b.records)
    assert all(r is x for r, x in zip(records[7:], b.records[4:]))
    assert seams[0].frame == 8 and seams[0].bridge == 2 and seams[0].disagreement == 0.0


def test_a_bridge_that_never_meets_replaces_the_rest_and_the_next_seam_uses_it():
    a = _chunk(0, range(1, 6), _track(range(1, 6)))
    b = _chunk(1, range(4, 11), _track(range(4, 11), offset=9.0))
    c = _chunk(2, range(9, 15), _track(range(9, 15)))

    def bridge(after, init, frames, until):
        return _chunk(after, frames, _track(frames), kind="bridge")

    records, seams = stitch([c, a, b], bridge)
    assert [r.frame for r in records] == list(range(1, 15))
    assert np.allclose([r.raw_pose for r in records], _track(range(1, 15)))  # never b's offset pose
    assert seams[0].frame is None and seams[0].bridge == 5
    assert seams[1].frame == 10 and seams[1].bridge == 0  # c joined against the bridge


# -- Dask stays out of the engine -------------------------------------------------------------


def test_dask_is_imported_only_when_takes_runs():
    code = (
        "import sys, engine, engine.cli\n"
        "engine.cli.build_parser()\n"
        "import engine.batch.run, engine.batch.cluster, engine.batch.chunk, engine.cli.takes\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
