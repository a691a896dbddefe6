"""The background compile after enable (``addon/core/kernels.py``): enabling starts it, the panel
says compiling then ready, an estimate started meanwhile waits in short steps and then gives the
very pose it gives without waiting, the stamp skips the next child (and nothing is loaded until
the main panel's first draw, which loads the cached kernels in a thread), a failed child leaves
the compile to that thread, a failed thread leaves it to the estimate, disabling stops the
child, and headless (``bpy.app.background``) no redraw timer is ever registered.

The child compiles into a fresh cache folder (``NUMBA_CACHE_DIR`` in its environment), so it
really compiles; this process keeps its own numba cache (numba reads the variable once, at import).
"""

from types import SimpleNamespace

import bpy
import numba  # noqa: F401 (loaded first: the child's cache folder is never this process's)
import numpy as np
import pytest

import addon
from addon.convert.inputs import camera_objects, masks_folder
from addon.convert.posing import read_pose
from addon.core import kernels
from addon.jobs.base import run_job
from addon.jobs.estimate import EstimateRangeJob
from addon.jobs.modal import JobRunner
from addon.ui import panels
from tests.helpers.addon_scene import make_scene, perturbed
from tests.helpers.recorder import Recorder

pytestmark = pytest.mark.blender


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """An empty cache folder for the child; the add-on unregistered and the child stopped after."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(folder))
    kernels.stop()
    kernels.CHILD_STATE.update(state="idle")
    yield folder
    addon.unregister()
    kernels.stop()
    kernels.CHILD_STATE.update(state="idle")


def _main_panel_labels():
    log = []
    panels.HANDHULL_PT_main.draw(SimpleNamespace(layout=Recorder(log)), bpy.context)
    return [x[1] for x in log if x[0] == "label"]


def _job(rig, start):
    ctx = bpy.context
    arm = bpy.data.objects[rig]
    return EstimateRangeJob(
        ctx, arm, camera_objects(ctx), masks_folder(ctx), [1], level=6, max_iter=60, init=start
    )


@pytest.fixture
def ui(monkeypatch):
    """As in Blender with windows (``panels.has_ui``): the panel's redraw timer is registered."""
    monkeypatch.setattr(panels, "has_ui", lambda: True)


def test_enable_compiles_in_the_background_and_an_estimate_waits(tmp_path, cache, ui):
    addon.register()
    assert kernels.state() == "compiling" and kernels.CHILD_STATE["proc"] is not None
    assert bpy.app.timers.is_registered(panels.watch_kernels)
    assert any(t.startswith("Kernels: compiling (first run only)") for t in _main_panel_labels())
    arm, rig, q = make_scene(tmp_path, count=4)
    start = perturbed(rig, q)
    job = _job(arm.name, start)
    steps = []
    real_step = job.tracker.step
    job.tracker.step = lambda: steps.append(1) or real_step()
    runner = JobRunner(job)
    runner.start()
    ticks_waiting = 0
    while kernels.state() == "compiling" and ticks_waiting < 5:
        assert runner.tick()  # still running, no frame started
        ticks_waiting += 1
        assert steps == [] and job.done_frames == [] and job.progress == 0.0
        assert job.waiting_for_kernels and job.status().startswith("waiting for the kernels to compile")
    assert ticks_waiting >= 1  # an empty cache takes far longer to compile than five short ticks
    assert kernels.wait(1200) == "ready", kernels.CHILD_STATE["error"]
    assert (cache / kernels.STAMP).is_file() and any(p.suffix == ".nbi" for p in cache.rglob("*"))
    assert "Kernels: ready" in _main_panel_labels()
    assert panels.watch_kernels() is None  # the redraw timer ends with the compile
    while runner.tick():
        pass
    assert job.error is None and job.done_frames == [1] and steps and job.waited_s > 0
    reference = _job(arm.name, start)  # the same estimate, nothing to wait for
    run_job(reference)
    assert reference.waited_s == 0 and np.array_equal(job.result()[1].pose, reference.result()[1].pose)
    kernels.CHILD_STATE.update(state="idle")
    assert kernels.start() == "cached" and kernels.CHILD_STATE["proc"] is None  # the stamp: no child
    assert kernels.status_text() == "Kernels: ready"
    assert panels.watch_kernels() == 1.0 and kernels.state() in ("loading", "ready")  # loads them
    assert kernels.wait(600) == "ready"


def test_a_filled_cache_loads_nothing_until_the_panel_draws(cache, ui):
    kernels._write_stamp(kernels.fingerprint(), 1.0)  # as a child that succeeded writes it
    before = kernels.CHILD_STATE["thread"]
    addon.register()
    assert kernels.state() == "cached" and kernels.CHILD_STATE["proc"] is None
    assert kernels.CHILD_STATE["thread"] is before and not bpy.app.timers.is_registered(panels.watch_kernels)
    assert "Kernels: loading" in _main_panel_labels()  # the first draw starts loading them
    thread = kernels.CHILD_STATE["thread"]
    assert thread is not before and thread.is_alive() and bpy.app.timers.is_registered(panels.watch_kernels)
    assert kernels.wait(600) == "ready" and "Kernels: ready" in _main_panel_labels()
    assert panels.watch_kernels() is None  # the redraw timer's last call
    _main_panel_labels()
    assert kernels.CHILD_STATE["thread"] is thread  # loaded once


def test_headless_no_redraw_timer(cache, monkeypatch):
    assert panels.has_ui() is False  # bpy.app.background: timers never fire
    monkeypatch.setattr(kernels, "CHILD", "import time; time.sleep(60)")
    addon.register()
    assert kernels.state() == "compiling" and not bpy.app.timers.is_registered(panels.watch_kernels)
    _main_panel_labels()
    assert not bpy.app.timers.is_registered(panels.watch_kernels)
    addon.unregister()
    kernels._write_stamp(kernels.fingerprint(), 1.0)
    kernels.CHILD_STATE.update(state="idle")
    addon.register()
    assert kernels.state() == "cached" and "Kernels: loading" in _main_panel_labels()
    assert not bpy.app.timers.is_registered(panels.watch_kernels)
    assert kernels.wait(600) == "ready"


def test_a_failed_child_leaves_the_compile_to_a_thread(tmp_path, cache, monkeypatch, capfd):
    monkeypatch.setattr(kernels, "CHILD", "import sys; print('no numba here'); sys.exit(3)")
    addon.register()
    assert kernels.wait(600) == "ready"  # the thread loaded (or compiled) them in this process
    assert kernels.CHILD_STATE["error"] == "no numba here" and not (cache / kernels.STAMP).exists()
    assert "the background kernel compile failed: no numba here" in capfd.readouterr().err
    arm, rig, q = make_scene(tmp_path, count=4)
    job = _job(arm.name, perturbed(rig, q))
    run_job(job)
    assert job.error is None and job.done_frames == [1] and job.waited_s == 0


def test_when_nothing_prepares_them_the_estimate_compiles_them(tmp_path, cache, monkeypatch, capfd):
    import engine.warmup

    def broken():
        raise RuntimeError("no compiler")

    monkeypatch.setattr(kernels, "CHILD", "import sys; sys.exit(4)")
    monkeypatch.setattr(engine.warmup, "warm_all", broken)
    addon.register()
    assert kernels.wait(60) == "failed" and kernels.CHILD_STATE["error"] == "RuntimeError: no compiler"
    assert "loading the kernels failed: RuntimeError: no compiler" in capfd.readouterr().err
    assert any("could not be prepared" in t for t in _main_panel_labels())
    arm, rig, q = make_scene(tmp_path, count=4)
    job = _job(arm.name, perturbed(rig, q))
    run_job(job)
    assert job.error is None and job.done_frames == [1] and job.waited_s == 0
    assert np.abs(read_pose(arm, rig) - job.result()[1].pose).max() < 1e-3  # keyed and shown


def test_disable_stops_the_compile(cache):
    addon.register()
    proc = kernels.CHILD_STATE["proc"]
    assert kernels.state() == "compiling" and proc.poll() is None
    addon.unregister()
    assert proc.poll() is not None and kernels.state() == "idle"
    assert not bpy.app.timers.is_registered(panels.watch_kernels)


def test_a_child_that_cannot_start_leaves_the_compile_to_the_thread(tmp_path, cache, monkeypatch, capfd):
    monkeypatch.setattr(kernels.sys, "executable", str(tmp_path / "no-python-here"))
    addon.register()  # registering still succeeds, and imports no engine module yet
    assert kernels.state() == "pending" and "cannot start" in kernels.CHILD_STATE["error"]
    assert "did not start" in capfd.readouterr().err
    assert "background process did not start" in kernels.status_text()
    assert panels.watch_kernels() == 1.0  # the timer starts the thread
    assert kernels.wait(600) == "ready"
