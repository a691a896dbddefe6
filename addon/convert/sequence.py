"""Key a tracked sequence (``poses.jsonl`` of ``python -m engine track``) on a HandHull rig, in bulk.

Every frame's pose goes onto the pose bones (``addon/convert/keyframes.py``: one bulk write per
F-curve, into a channelbag or, before Blender 4.4, the action) and its fit quality onto custom
properties of the armature, keyed on the same frames so bad frames stand out in the Graph Editor:
``handhull_outside`` (share of the surface outside the hull, 0..1), ``handhull_residual_mm`` (RMS
distance to the hull) and ``handhull_lost`` (1 on frames whose fit looked lost, else 0).
"""

from __future__ import annotations

import numpy as np

from ..core.runtime import engine_module
from .keyframes import OUTSIDE_PROP, key_pose, key_property

RESIDUAL_PROP = "handhull_residual_mm"
LOST_PROP = "handhull_lost"


def key_sequence(arm, rig, frames, poses, quality=None) -> int:
    """Key ``poses`` (n, d) at ``frames`` (n,) and, if given, their qualities (list of dicts).

    Returns the number of frames keyed. Keys on other frames are kept.
    """
    frames = np.asarray(frames, dtype=np.float64).ravel()
    poses = np.atleast_2d(np.asarray(poses, dtype=np.float64))
    if len(frames) == 0:
        raise engine_module("errors").HandHullError("the sequence is empty: no frame to key")
    for q in poses:
        rig.check_limits(q)
    key_pose(arm, rig, frames, poses)
    if quality is not None:
        if len(quality) != len(frames):
            raise ValueError(f"{len(quality)} qualities for {len(frames)} frames")
        for prop, key in (
            (OUTSIDE_PROP, "outside_fraction"),
            (RESIDUAL_PROP, "residual_mm"),
            (LOST_PROP, "lost"),
        ):
            vals = [float(q.get(key, np.nan)) for q in quality]
            if not np.isnan(vals).all():
                key_property(arm, prop, frames, np.nan_to_num(vals))
    return len(frames)


def key_sequence_file(arm, path) -> tuple:
    """Read ``poses.jsonl`` and key it on ``arm`` (its rig must match); returns (frames, poses, quality).

    A file whose poses carry the forearm's DOFs (``track --forearm on``) gives an armature built
    without its forearm the forearm bone first (:func:`addon.convert.rig.add_forearm`), so the
    wrist is keyed too; the poses of a file without them key the wrist straight (0).
    """
    from .rig import add_forearm, rig_from_object

    records = engine_module("tracking.records")
    rig = rig_from_object(arm)
    full = records.poses_rig(path, rig)
    frames, poses, quality = records.load_poses(path, full)  # refuses a bad file before any change
    if full is not rig:
        rig = add_forearm(arm, full)
    key_sequence(arm, rig, frames, poses, quality)
    return frames, poses, quality
