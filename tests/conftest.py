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

# The engine's thread policy (numba's pool size among it) before any test module imports numba:
# numba refuses a pool size that changes after its threads start (engine.runtime), and which
# test module comes first must not decide the pool.
from engine import runtime  # noqa: E402

runtime.configure()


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
