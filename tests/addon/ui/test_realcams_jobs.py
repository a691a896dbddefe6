"""*Calibrate* and *Cut Silhouettes* as modal jobs (issue 13): ticked to the end they give what the
engine gives for the same folders (cameras equal to ``calibrate(detect_folder(...))``, masks equal
to ``cut_folder``'s), with progress rising in the panel's setting and the status bar (through the
solve too); Esc at any point (reading the views, during the solve, mid-cut) or a failure writes
nothing and imports nothing, and a cancelled solve stops at its next checkpoint. Board views are
ray-cast renders of the engine calibration tests (exact truth)."""

import threading

import bpy
import cv2
import numpy as np
import pytest

import addon
from addon.jobs.realcams import DETECT_SHARE
from addon.ui.ops.base import RUNNING
from addon.ui.ops.realcams import HANDHULL_OT_calibrate, HANDHULL_OT_cut_silhouettes
from engine.cameras import calib
from engine.cameras.camera import load_cameras, make_camera, make_layout
from engine.capture import silhouettes as sil
from engine.capture.masks import read_mask
from tests.engine.cameras.test_calib import (
    DISTORTIONS,
    MARGIN_MM,
    PX_PER_MM,
    SIZE,
    camera_rays,
    render_board,
    view_poses,
)
from tests.engine.capture.test_silhouettes import backdrop, frame
from tests.helpers.modal import ESC, TIMER, start_modal

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module", autouse=True)
def registered():
    addon.register()
    yield
    addon.unregister()


@pytest.fixture(autouse=True)
def no_job_left():
    RUNNING.clear()
    yield
    RUNNING.clear()


@pytest.fixture(scope="module")
def board_views(tmp_path_factory):
    """``calib/<camera>/<view>.png`` of 3 cameras (no, barrel, tangential distortion), board.json,
    and the true cameras."""
    root = tmp_path_factory.mktemp("calib")
    board = calib.make_board((7, 5), 30.0)
    calib.write_board(root / "board.png", board)
    tex = cv2.GaussianBlur(calib.board_image(board, PX_PER_MM, MARGIN_MM), (0, 0), 3.0)
    rng = np.random.default_rng(7)
    base = make_layout("sphere", 3, 330, *SIZE, target=(0, 0, 0))
    cams = [make_camera(c.name, c.width, c.height, c.K, c.R, c.t, d) for c, d in zip(base, DISTORTIONS)]
    poses = view_poses(cams, rng, per_camera=6, per_pair=2)
    for c in cams:
        rays = camera_rays(c)
        (root / "views" / c.name).mkdir(parents=True)
        for k, (R, t) in enumerate(poses):
            img = render_board(board, tex, c, R, t, rng, rays=rays)
            cv2.imwrite(str(root / "views" / c.name / f"{k:06d}.png"), img)
    return root, cams


@pytest.fixture
def cut_folders(tmp_path):
    rng = np.random.default_rng(4)
    (tmp_path / "plates").mkdir()
    for n in ("camA", "camB"):
        bg = backdrop(rng)
        cv2.imwrite(str(tmp_path / "plates" / f"{n}.png"), np.round(bg).astype(np.uint8))
        (tmp_path / "seq" / n).mkdir(parents=True)
        for k in range(4):
            cv2.imwrite(str(tmp_path / "seq" / n / f"{k:06d}.png"), frame(rng, dx=3 * k, bg=bg)[0])
    s = bpy.context.scene.handhull
    s.images_dir, s.plates_dir, s.masks_dir = (
        str(tmp_path / "seq"),
        str(tmp_path / "plates"),
        str(tmp_path / "m"),
    )
    return tmp_path


def _tick_until(op, done, limit=20000):
    result = {"RUNNING_MODAL"}
    for _ in range(limit):
        if done():
            return result
        result = op.modal(bpy.context, TIMER)
        if result != {"RUNNING_MODAL"}:
            return result
    raise AssertionError("the job did not get there")


def _cameras_in_scene():
    return sorted(o.name for o in bpy.context.scene.objects if o.type == "CAMERA")


def _set_calib(root):
    s = bpy.context.scene.handhull
    s.calib_images_dir, s.board_file = str(root / "views"), str(root / "board.json")
    out = root / "views" / "cameras.json"
    if out.exists():
        out.unlink()
    return out


def test_calibrate_runs_modal_and_equals_the_engine(board_views):
    root, truth = board_views
    out = _set_calib(root)
    op, wm, job = start_modal(HANDHULL_OT_calibrate, budget_s=0.05)
    assert not bpy.ops.handhull.cut_silhouettes.poll()  # one job at a time
    assert _tick_until(op, lambda: False) == {"FINISHED"}
    ups = [v for v in wm.progress if isinstance(v, int)]
    assert wm.progress[0] == "begin" and wm.progress[-1] == "end" and len(set(ups)) > 5
    assert ups == sorted(ups) and ups[-1] == 100
    assert len({v for v in ups if 100 * DETECT_SHARE < v < 100}) >= 3  # the bar moves during the solve
    s = bpy.context.scene.handhull
    assert (
        RUNNING == []
        and not s.running
        and s.status.startswith("calibrate: calibrated 3 cameras from 72 views")
    )
    board = calib.load_board(root / "board.json")
    ref = calib.calibrate(*calib.detect_folder(root / "views", board), board)
    got = load_cameras(out)
    for g, r, t in zip(got, ref.cameras, truth):
        np.testing.assert_array_equal(g.K, r.K)
        np.testing.assert_array_equal(g.dist, r.dist)
        assert abs(g.K[0, 0] / t.K[0, 0] - 1) < 0.01
    assert _cameras_in_scene() == [c.name for c in truth]


def _hold_solve_at(job, where):
    """Make ``job``'s solve wait at its progress event ``where`` (stage, done) until the job is
    cancelled; the Event returned is set once it waits there."""
    held = threading.Event()

    def hold(stage, done, total):
        if (stage, done) == where:
            held.set()
            job._stop.wait(60)

    job._solve_progress = calib.SolveProgress(then=hold)
    return held


@pytest.mark.parametrize("when", ["reading", "solving", ("intrinsics", 2), ("joint", 2)])
def test_calibrate_cancelled_writes_and_imports_nothing(board_views, when):
    root, _ = board_views
    out = _set_calib(root)
    op, wm, job = start_modal(HANDHULL_OT_calibrate, budget_s=0.0)
    if when == "reading":
        _tick_until(op, lambda: job.detection.done >= 5)
    elif when == "solving":
        _tick_until(op, lambda: job._thread is not None)
    else:
        held = _hold_solve_at(job, when)
        _tick_until(op, held.is_set)
        assert op.modal(bpy.context, TIMER) == {"RUNNING_MODAL"}  # a tick while the solve waits
        fraction = job._solve_progress.fraction
        bar = 100 * (DETECT_SHARE + (1 - DETECT_SHARE) * fraction)
        assert 0 < fraction < 1 and abs(wm.progress[-1] - bar) <= 0.5  # the bar is where the solve is
    assert op.modal(bpy.context, ESC) == {"CANCELLED"}
    if when != "reading":  # the solve stopped at its next checkpoint, and the job waited for it
        assert not job._thread.is_alive() and job._solved[0] == "cancelled"
        assert job._solve_progress.stage != "done"
    if isinstance(when, tuple):
        assert str(job._solved[1]).startswith(f"calibration cancelled during {when[0]} ({when[1]} of ")
    assert not out.exists() and _cameras_in_scene() == []
    s = bpy.context.scene.handhull
    phase = "reading the board views" if when == "reading" else "solving"
    assert s.status == f"calibrate: cancelled while {phase} (nothing written)" and RUNNING == []
    assert op.reports == [({"WARNING"}, f"calibrate cancelled while {phase} (nothing written)")]
    assert sorted(p.name for p in (root / "views").iterdir()) == ["cam01", "cam02", "cam03"]


def test_calibrate_refuses_a_bad_board_before_starting(board_views, tmp_path):
    root, _ = board_views
    s = bpy.context.scene.handhull
    s.calib_images_dir, s.board_file = str(root / "views"), str(tmp_path / "none.json")
    with pytest.raises(RuntimeError, match="none.json"):
        bpy.ops.handhull.calibrate()
    assert RUNNING == [] and _cameras_in_scene() == []


def test_cut_runs_modal_and_equals_cut_folder(cut_folders):
    d = cut_folders
    op, wm, job = start_modal(HANDHULL_OT_cut_silhouettes, budget_s=0.0)
    assert _tick_until(op, lambda: False) == {"FINISHED"}
    assert bpy.context.scene.handhull.status == f"cut silhouettes: cut 2 cameras x 4 frames into {d / 'm'}"
    ups = [v for v in wm.progress if isinstance(v, int)]
    assert ups == sorted(ups) and ups[-1] == 100 and len(set(ups)) >= 4
    sil.cut_folder(d / "seq", d / "ref", d / "plates")
    for n in ("camA", "camB"):
        for k in range(4):
            np.testing.assert_array_equal(
                read_mask(d / "m" / n / f"{k:06d}.png"), read_mask(d / "ref" / n / f"{k:06d}.png")
            )


def test_cut_cancelled_or_failing_writes_nothing(cut_folders):
    d = cut_folders
    before = sorted(p.name for p in d.iterdir())
    op, wm, job = start_modal(HANDHULL_OT_cut_silhouettes, budget_s=0.0)
    _tick_until(op, lambda: job.cut.done >= 2)
    assert op.modal(bpy.context, ESC) == {"CANCELLED"}
    assert sorted(p.name for p in d.iterdir()) == before  # no masks folder, no temporary
    assert bpy.context.scene.handhull.status == "cut silhouettes: cancelled while cutting (nothing written)"
    (d / "seq" / "camB" / "000002.png").write_text("broken")
    with pytest.raises(RuntimeError, match="000002.png"):
        bpy.ops.handhull.cut_silhouettes()  # the synchronous path, as in background mode
    assert sorted(p.name for p in d.iterdir()) == before and RUNNING == []
