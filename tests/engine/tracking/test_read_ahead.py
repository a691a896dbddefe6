"""The tracker's read-ahead (engine.tracking.frame.ReadAhead): the next frame's masks are read and
carved on a thread while a frame is fitted; the hulls and the result are the same, errors surface
at their frame, and no thread outlives the job."""

import threading

import numpy as np
import pytest

from engine.cameras.camera import make_layout
from engine.capture.masks import save_masks
from engine.errors import MaskError
from engine.model.rig import load_rig
from engine.synth.motion import motion, simulated_masks
from engine.tracking.frame import ReadAhead
from engine.tracking.sequence import SequenceJob


def _alive():
    return [t for t in threading.enumerate() if t.name == "handhull-read-ahead"]


@pytest.fixture(scope="module")
def scene():
    rig = load_rig()
    cams = make_layout("sphere", 6, 500.0, 320, 240)
    truth = motion(rig, 120)[:4]
    return rig, cams, simulated_masks(rig, truth, cams)


def _track(rig, cams, read, **kw):
    job = SequenceJob(rig, cams, read, range(4), level=6, **kw)
    while job.step():
        pass
    return job.result()


def test_read_ahead_tracks_the_same_and_reads_off_the_main_thread(scene, monkeypatch):
    from engine.voxels import carve as CV

    rig, cams, masks = scene
    calls = []
    carved = []  # (thread, parallel_min, hull) of every carve
    plain_carve = CV.carve

    def spy(m, c, **kw):
        hull = plain_carve(m, c, **kw)
        carved.append((threading.current_thread().name, kw.get("parallel_min"), hull))
        return hull

    monkeypatch.setattr(CV, "carve", spy)
    from engine.solvers.lm import fit as F
    from engine.solvers.lm import prepare as PR

    prepared = []  # (thread, factors) of every pyramid prepared ahead, and the fits' own
    plain_ahead, plain_prepare = PR.prepare_ahead, F.prepare_silhouettes

    def spy_ahead(m, c, hull, factors, cache=None):
        prepared.append((threading.current_thread().name, tuple(factors)))
        return plain_ahead(m, c, hull, factors, cache)

    def spy_prepare(m, c, centre, factors, cache=None):
        fits.append(threading.current_thread().name)
        return plain_prepare(m, c, centre, factors, cache=cache)

    fits = []
    monkeypatch.setattr(PR, "prepare_ahead", spy_ahead)
    monkeypatch.setattr(F, "prepare_silhouettes", spy_prepare)

    def read(k):
        calls.append((k, threading.current_thread().name))
        return masks[k]

    plain = _track(rig, cams, read)  # a callable: no read-ahead by default
    assert [c[1] for c in calls] == ["MainThread"] * 4
    assert [c[:2] for c in carved] == [("MainThread", None)] * 4
    first = [c[2] for c in carved]
    calls.clear()
    carved.clear()
    ahead = _track(rig, cams, read, read_ahead=True)
    assert [c[0] for c in calls] == [0, 1, 2, 3]  # one read per frame, in order
    assert calls[0][1] == "MainThread" and {c[1] for c in calls[1:]} == {"handhull-read-ahead"}
    # the frames read ahead are carved on that thread too, every level there: the same hulls
    ahead_carve = ("handhull-read-ahead", CV.SERIAL_PARENTS)
    assert [c[:2] for c in carved] == [("MainThread", None)] + [ahead_carve] * 3
    for a, b in zip(first, [c[2] for c in carved]):
        assert np.array_equal(a.ijk, b.ijk) and np.array_equal(a.node_state, b.node_state)
        assert np.array_equal(a.node_ijk, b.node_ijk) and a.stats["tests"] == b.stats["tests"]
    np.testing.assert_array_equal(plain.poses, ahead.poses)
    # the predicted fit's pyramid levels (6 cameras: the coarse stage too) prepared on that thread
    assert prepared == [("handhull-read-ahead", (2, 1))] * 3
    assert fits and set(fits) == {"MainThread"}  # the fits themselves: on the tracker's thread
    assert all(0 <= r.read_ms <= r.carve_ms and r.hull_ms > 0 for r in ahead.records)
    assert not _alive()


def test_a_failed_read_ahead_raises_at_its_frame(scene):
    rig, cams, masks = scene

    def read(k):
        if k == 2:
            raise MaskError("frame 2 is unreadable")
        return masks[k]

    job = SequenceJob(rig, cams, read, range(4), level=6, read_ahead=True)
    with pytest.raises(MaskError, match="frame 2 is unreadable"):
        while job.step():
            pass
    assert job.frames_done == 2  # frames 0 and 1 were tracked before frame 2's error surfaced
    job.finish()
    assert not _alive()


def test_folder_reads_ahead_and_cancel_leaves_no_thread(scene, tmp_path):
    rig, cams, masks = scene
    for k, ms in enumerate(masks):
        save_masks(tmp_path, cams, ms, frame=k)
    job = SequenceJob(rig, cams, tmp_path, range(4), level=6)
    job.step()  # frame 0 carved, frame 1 being read
    job.cancel()
    while job.step():
        pass
    assert job.finished and not _alive()


def test_read_ahead_helper_waits_and_skips():
    order = []
    ra = ReadAhead(lambda k: order.append(k) or k * 10)
    assert ra.get(1) == 10
    ra.ahead(2)
    assert ra.get(2) == 20 and order == [1, 2]
    ra.ahead(3)
    assert ra.get(5) == 50  # not the frame read ahead: read now, the other one dropped
    assert order == [1, 2, 3, 5] and not _alive()
    ra.ahead(None)
    ra.close()


def test_a_ctrl_c_in_the_wait_leaves_the_read_for_close(monkeypatch):
    """A KeyboardInterrupt while ``get`` waits for the read in flight (the tracker's Ctrl-C) keeps
    that read pending, so that ``close()`` (the job's ``finish``) still joins its thread; before,
    ``get`` had dropped it first and the thread outlived the job (CI: the interpreter aborted at
    exit, "exception not rethrown", with the read still in OpenCV)."""
    import threading

    release = threading.Event()
    ra = ReadAhead(lambda k: release.wait(10) and k)
    ra.ahead(2)
    real_join = threading.Thread.join
    calls = []

    def interrupted_once(self, timeout=None):
        calls.append(self.name)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return real_join(self, timeout)

    monkeypatch.setattr(threading.Thread, "join", interrupted_once)
    with pytest.raises(KeyboardInterrupt):
        ra.get(2)
    assert ra.pending == 2  # still there for close()
    release.set()
    ra.close()
    assert calls == ["handhull-read-ahead", "handhull-read-ahead"] and ra.pending is None
    assert not _alive()
