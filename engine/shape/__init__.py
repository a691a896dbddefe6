"""A person's own hand: the shape (bone lengths, thicknesses, palm width) estimated from a few
frames of a calibration motion jointly with their poses, written as a rig file.

:mod:`.model` owns the factors (:class:`HandShape`), the rig file they make and the reshaped
surface; :mod:`.fit` the estimation (:func:`fit_shape`). Units: mm and degrees, the rig frame.
"""

from .fit import ShapeResult, fit_shape
from .model import BOUNDS, HandShape, reshaped_surface, write_rig

__all__ = ["BOUNDS", "HandShape", "ShapeResult", "fit_shape", "reshaped_surface", "write_rig"]
