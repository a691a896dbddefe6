"""Cameras in the file formats capture rigs already have, for File > Import / Export
(``engine.cameras.formats``: HandHull ``cameras.json``, anipose / FreeMoCap ``calibration.toml``,
EasyMocap ``intri.yml`` + ``extri.yml``, OpenCV FileStorage per camera, COLMAP text models).

``handhull.import_camera_file`` reads a file (or a folder format: pick one of its files, e.g.
``intri.yml`` or ``cameras.txt``, or the folder) and creates or updates the camera objects in the
"HandHull cameras" collection (lens distortion kept on the ``handhull_dist`` property), through the
one Blender <-> OpenCV conversion (``addon.convert.cameras``). ``handhull.export_camera_file``
writes the cameras in use. The format is guessed from the name unless one is chosen; the
translation unit is the format's own unless one is chosen. Bad files change nothing.
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import EnumProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ...convert import inputs
from ...core.runtime import engine_module
from .base import _first, _object_mode, _refuse, _Reporting

#: Kept alive for Blender (an enum callback's strings must outlive the call).
_ITEMS: list = []
UNITS = [
    ("DEFAULT", "Format's own", "The translation unit the format uses (see the README's table)"),
    ("mm", "mm", "Translations in millimetres"),
    ("cm", "cm", "Translations in centimetres"),
    ("m", "m", "Translations in metres"),
]


def _format_items(self, context):
    """("AUTO", guessed from the name) and one item per engine format (its label)."""
    if not _ITEMS:
        formats = engine_module("cameras.formats")
        _ITEMS.append(("AUTO", "From the name", "Guess the format from the file or folder name"))
        _ITEMS.extend((f, formats.LABELS[f], formats.LABELS[f]) for f in formats.FORMATS)
    return _ITEMS


def _path(op) -> Path:
    return Path(bpy.path.abspath(op.filepath))


def _options(op) -> dict:
    fmt = None if op.file_format == "AUTO" else op.file_format
    units = None if op.units == "DEFAULT" else op.units
    return {"fmt": fmt, "units": units}


class HANDHULL_OT_import_camera_file(_Reporting, bpy.types.Operator, ImportHelper):
    """Import cameras from a calibration file: cameras.json, anipose/FreeMoCap, EasyMocap, OpenCV, COLMAP"""

    bl_idname = "handhull.import_camera_file"
    bl_label = "Import Cameras"
    bl_options = {"REGISTER", "UNDO"}
    filter_glob: StringProperty(default="*.json;*.toml;*.yml;*.yaml;*.xml;*.txt", options={"HIDDEN"})
    file_format: EnumProperty(name="Format", items=_format_items)
    units: EnumProperty(name="Units", items=UNITS, default="DEFAULT")
    width: IntProperty(name="Image width", default=0, min=0, description="For files without image sizes")
    height: IntProperty(name="Image height", default=0, min=0, description="For files without image sizes")

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _object_mode(context))

    def execute(self, context):
        def run():
            from ...convert.cameras import cameras_to_blender, check_importable
            from .cameras import _camera_collection

            opts = _options(self)
            size = (self.width, self.height) if self.width and self.height else None
            path = _path(self)
            cams = engine_module("cameras.formats").read_cameras(
                path, opts["fmt"], units=opts["units"], size=size
            )
            check_importable(cams, allow_distortion=True)  # refused before the collection is made
            coll = _camera_collection(context)
            objs = cameras_to_blender(cams, context.scene, collection=coll, allow_distortion=True)
            inputs.settings(context).camera_collection = coll
            self.report({"INFO"}, f"imported {len(objs)} cameras from {path.name}")

        return self.guard(run)


class HANDHULL_OT_export_camera_file(_Reporting, bpy.types.Operator, ExportHelper):
    """Export the cameras in use: cameras.json, anipose/FreeMoCap, EasyMocap, OpenCV or COLMAP"""

    bl_idname = "handhull.export_camera_file"
    bl_label = "Export Cameras"
    filename_ext = ".json"
    check_extension = None  # the name decides the format (a folder format has no extension)
    filter_glob: StringProperty(default="*.json;*.toml;*.yml;*.yaml;*.xml;*.txt", options={"HIDDEN"})
    file_format: EnumProperty(name="Format", items=_format_items)
    units: EnumProperty(name="Units", items=UNITS, default="DEFAULT")

    @classmethod
    def poll(cls, context):
        return _refuse(cls, _first(_object_mode(context), inputs.why_no_cameras(context)))

    def execute(self, context):
        def run():
            from ...convert.cameras import camera_from_blender

            opts = _options(self)
            path = _path(self)
            scene = context.scene
            cams = [camera_from_blender(o, scene) for o in inputs.camera_objects(context)]
            engine_module("cameras.formats").write_cameras(path, cams, opts["fmt"], units=opts["units"])
            self.report({"INFO"}, f"wrote {len(cams)} cameras to {path}")

        return self.guard(run)


CLASSES = (HANDHULL_OT_import_camera_file, HANDHULL_OT_export_camera_file)
