"""Shared fixtures. Add-on tests (marked ``@pytest.mark.blender``) start from an empty Blender.

``bpy`` is imported only for those tests, so the engine tests never load Blender.
"""

import os

import pytest

# The CLI silences OpenCV's and FFmpeg's own log lines before it opens any video
# (engine.cli.common.quiet_opencv), and FFmpeg reads its level once, when a process first uses
# it. Tests that write or read videos in-process before they call the CLI would otherwise fix the
# level at FFmpeg's default for the rest of the run, and a broken video's "moov atom not found"
# would precede the CLI's one line (tests/test_fuzz.py checks that line is alone).
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")


@pytest.fixture
def blender_reset():
    """Reset Blender to empty factory settings (no objects, default scene) and return ``bpy``."""
    import bpy  # a missing bpy is an install failure, never a skip

    bpy.ops.wm.read_factory_settings(use_empty=True)
    return bpy


@pytest.fixture(autouse=True)
def _reset_blender_for_marked(request):
    """Autouse: every test marked ``blender`` gets :func:`blender_reset` first."""
    if request.node.get_closest_marker("blender") is not None:
        request.getfixturevalue("blender_reset")
    yield


def pytest_sessionfinish(session, exitstatus):
    """On bpy 4.2 only: leave Blender clean, then end the process without Python's and Blender's
    own teardown (:func:`pytest_unconfigure`). The whole add-on suite on bpy 4.2.23 passes and then
    the process dies in that teardown with SIGSEGV (after the background kernel compile of issue
    15; each of its parts run alone exits cleanly, and so does every version from 4.5)."""
    import sys

    bpy = sys.modules.get("bpy")
    if bpy is None or tuple(bpy.app.version[:2]) >= (4, 3) or "addon" not in sys.modules:
        return
    import addon
    from addon.core import kernels
    from addon.ui.panels import watch_kernels

    addon.unregister()
    if bpy.app.timers.is_registered(watch_kernels):
        bpy.app.timers.unregister(watch_kernels)
    kernels.stop()
    thread = kernels.CHILD_STATE.get("thread")
    if thread is not None:
        thread.join(600)
    session.config._handhull_exit = int(exitstatus)


def pytest_unconfigure(config):
    """After pytest's summary: on bpy 4.2 (above), exit with pytest's own status, skipping the
    teardown that crashes."""
    code = getattr(config, "_handhull_exit", None)
    if code is None:
        return
    import sys

    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
