"""The calibration's progress and cancel (engine/cameras/calib/progress.py): the stages come in
order, the fraction of the whole solve only rises and is 1 exactly at the end, a cancel stops the
solve at the next camera or solver iteration with ``Cancelled``, and watching or offering a cancel
changes nothing in the result. Rig: the benchmark's 4 cameras with projected, noisy corners (as
test_calib_joint.py), under a second of solve."""

import threading

import numpy as np
import pytest

from engine.bench.calib_rig import board_poses, rig_cameras, synthetic_views
from engine.cameras import calib
from engine.cameras.calib import Cancelled, SolveProgress
from engine.cameras.calib.progress import STAGES


@pytest.fixture(scope="module")
def problem():
    board = calib.make_board((7, 5), 30.0)
    cams = rig_cameras(4, seed=3)
    dets, sizes = synthetic_views(board, cams, board_poses(cams, board, seed=3), noise_px=0.15, seed=3)
    return dets, sizes, board


@pytest.fixture(scope="module")
def plain(problem):
    return calib.calibrate(*problem)


def test_stages_in_order_and_the_fraction_rises_to_one_at_the_end(problem, plain):
    events = []
    tracker = SolveProgress(then=lambda *e: events.append((*e, tracker.fraction)))
    res = calib.calibrate(*problem, progress=tracker)
    stages = [e[0] for e in events]
    order = [STAGES.index(s) for s in stages]
    assert order == sorted(order) and stages[-1] == "done" and stages.count("done") == 1
    assert "joint" in stages and "final" in stages  # this rig drops p1, p2 somewhere: two passes
    assert [e[1:3] for e in events if e[0] == "intrinsics"] == [(k, 4) for k in (1, 2, 3, 4)]
    for s in ("joint", "final"):
        its = [e[1] for e in events if e[0] == s]
        assert its == list(range(1, len(its) + 1)) and 2 <= len(its) < 100
    # ``then`` is called after the fraction is updated: each event's fraction is the new one
    fr = [e[3] for e in events]
    assert all(b >= a for a, b in zip(fr, fr[1:])) and fr[0] > 0
    assert fr[-1] == 1.0 and max(fr[:-1]) < 1.0 and tracker.fraction == 1.0
    assert len(set(fr)) == len(fr)  # every event moves the bar
    assert res.iterations == sum(s in ("joint", "final") for s in stages)
    for a, b in zip(res.cameras, plain.cameras):  # watching changes nothing
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)


def test_without_a_joint_solve_the_fraction_still_ends_at_one(problem):
    tracker = SolveProgress()
    calib.calibrate(*problem, method="init", progress=tracker)
    assert tracker.fraction == 1.0 and tracker.stage == "done"


@pytest.mark.parametrize("where", [("intrinsics", 2), ("joint", 3), ("final", 1)])
def test_a_cancel_stops_the_solve_at_the_next_checkpoint(problem, where):
    stop = threading.Event()
    events = []

    def watch(stage, done, total):
        events.append((stage, done))
        if (stage, done) == where:
            stop.set()

    with pytest.raises(Cancelled, match=f"calibration cancelled during {where[0]} \\({where[1]} of "):
        calib.calibrate(*problem, progress=watch, cancel=stop.is_set)
    assert events[-1] == where  # not one camera nor one iteration more


def test_a_cancel_from_before_the_start_stops_after_the_first_camera(problem):
    seen = []
    with pytest.raises(Cancelled, match="intrinsics \\(1 of 4\\)"):
        calib.calibrate(*problem, progress=lambda *e: seen.append(e), cancel=lambda: True)
    assert seen == [("intrinsics", 1, 4)]


def test_a_cancel_never_set_changes_nothing(problem, plain):
    res = calib.calibrate(*problem, cancel=threading.Event().is_set)
    for a, b in zip(res.cameras, plain.cameras):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.R, b.R)


def test_refusals(problem):
    with pytest.raises(TypeError, match="cancel must be a callable"):
        calib.calibrate(*problem, cancel=threading.Event())
    with pytest.raises(ValueError, match="unknown calibration stage 'polish'"):
        SolveProgress()("polish", 1, 1)
    assert not issubclass(Cancelled, calib.CalibrationError)  # not bad input
