"""HandHull as a Blender extension: this folder is the package; the add-on lives in addon/."""

from .addon import register, unregister  # noqa: F401
