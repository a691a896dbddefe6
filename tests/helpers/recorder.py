"""A stand-in for a Blender UI layout: panels draw into it in background mode."""

from functools import cache
from types import SimpleNamespace


@cache
def icons() -> frozenset:
    """The icon names the running Blender knows (they differ between versions)."""
    import bpy  # noqa: TID251 (add-on test helper)

    return frozenset(bpy.types.UILayout.bl_rna.functions["label"].parameters["icon"].enum_items.keys())


class Recorder:
    """Accepts every layout call; records operators (name and the button's settings), properties
    and labels; checks icon names."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        def call(*args, **kwargs):
            if "icon" in kwargs:  # an icon this Blender lacks would fail to draw
                assert kwargs["icon"] in icons(), kwargs["icon"]
                self.log.append(("icon", kwargs["icon"]))
            if name == "operator":  # the button's settings, as the panel sets them, are kept too
                button = SimpleNamespace()
                self.log.append(("operator", args[0], button))
                return button
            if name == "prop":
                owner, prop = args[0], args[1]
                assert prop in owner.bl_rna.properties, prop  # a typo would fail to draw
                self.log.append(("prop", prop))
            if name == "label":
                self.log.append(("label", kwargs.get("text", "")))
            return Recorder(self.log)

        return call
