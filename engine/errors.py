"""Exceptions raised by the engine: every one says what is wrong and how to fix it.

All derive from :class:`HandHullError` (a ``ValueError``), which the command line turns into one
line on stderr and exit code 2, and the add-on into a UI error report.
"""


class HandHullError(ValueError):
    """Bad input to the engine: the message names the field or file and the fix."""


class RigError(HandHullError):
    """A rig file (rigs/*.toml) is malformed."""


class PoseError(HandHullError):
    """A pose (file or mapping) names unknown DOFs or has values outside the limits."""


class CameraError(HandHullError):
    """A camera calibration or cameras.json is malformed."""


class CameraFormatError(CameraError):
    """A camera file of another tool (anipose, EasyMocap, OpenCV, COLMAP) is missing, malformed or
    holds what the engine cannot represent (:mod:`engine.cameras.formats`)."""


class MaskError(HandHullError):
    """Silhouette masks are missing, unreadable or do not match the cameras."""


class HullError(HandHullError):
    """Bad carving parameters, an unusable hull file, or a query the hull cannot answer."""


class FitError(HandHullError):
    """A fitting solver was given an unknown solver name, an option it does not take, or an
    option value it cannot use."""


class FilterError(HandHullError):
    """A temporal filter's name or parameters are not valid."""


class CalibrationError(HandHullError):
    """Calibration input is unusable (no board found, too few views, cameras not linked)."""


class OutputError(HandHullError):
    """An output file or folder cannot be written (a file in the way, no space, no permission);
    the message names the path."""


class Cancelled(Exception):
    """A long call was stopped by its caller's ``cancel`` (e.g. :func:`engine.cameras.calib.calibrate`);
    it returns nothing and wrote nothing. Not a :class:`HandHullError`: the input was not wrong."""
