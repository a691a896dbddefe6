"""Shared fixtures. Add-on tests (marked ``@pytest.mark.blender``) start from an empty Blender.

``bpy`` is imported only for those tests, so the engine tests never load Blender.
"""

import pytest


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
