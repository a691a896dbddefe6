"""Pose files: JSON ``{"rig": "hand31", "side": "R", "dofs": {"<dof name>": value, ...}}``.

Translations in mm, angles in degrees; DOFs left out are 0; unknown names and values outside
the limits are refused (:class:`~engine.errors.PoseError`) with the valid names or range.
Optional keys: ``"hand_length_mm"``, ``"name"`` (a label, e.g. for the demo contact sheet),
``"stats"`` (a fit's statistics) and ``"lost"`` (``true`` when the fit that wrote the pose says
it looks lost; a file without it is not lost). A pose without the forearm's DOFs is valid for a
rig with its forearm (they are 0), and the forearm's DOFs of a pose are ignored by a rig loaded
without it (``Rig.optional_dofs``).
"""

from __future__ import annotations

import json

import numpy as np

from ..errors import PoseError
from ..jsonio import read_json
from .rig import Rig

_KEYS = {"rig", "side", "dofs", "hand_length_mm", "name", "stats", "lost"}


def pose_from_dict(data, rig: Rig, where="pose") -> np.ndarray:
    """Validate a pose mapping against ``rig`` -> (d,) vector."""
    if not isinstance(data, dict) or not isinstance(data.get("dofs"), dict):
        raise PoseError(f'{where}: expected {{"rig": ..., "side": ..., "dofs": {{...}}}}')
    extra = sorted(set(data) - _KEYS)
    if extra:
        raise PoseError(f"{where}: unknown key {extra[0]!r} (allowed: {', '.join(sorted(_KEYS))})")
    if data.get("rig", rig.name) != rig.name:
        raise PoseError(f"{where}: pose is for rig {data['rig']!r}, not {rig.name!r}")
    if data.get("side", rig.side) != rig.side:
        raise PoseError(f"{where}: pose is for side {data['side']!r}, the rig is side {rig.side!r}")
    if not isinstance(data.get("lost", False), bool):
        raise PoseError(f'{where}: "lost" must be true or false, not {data["lost"]!r}')
    dofs = {k: v for k, v in data["dofs"].items() if k in rig.dof_names or k not in rig.optional_dofs}
    try:
        return rig.pose_vector(dofs)
    except PoseError as e:
        raise PoseError(f"{where}: {e}") from None


def load_pose(path, rig: Rig, with_lost: bool = False):
    """Read a pose file -> (d,) vector for ``rig``; with ``with_lost``, (vector, lost) where
    ``lost`` is the file's ``"lost"`` (False when it has none)."""
    data = read_json(path, PoseError, "pose file")
    q = pose_from_dict(data, rig, str(path))
    return (q, bool(data.get("lost", False))) if with_lost else q


def pose_to_dict(rig: Rig, q, name=None, stats=None, lost=None) -> dict:
    """The pose-file mapping of ``q`` (module doc); ``lost`` None leaves the key out."""
    d = {
        "rig": rig.name,
        "side": rig.side,
        "hand_length_mm": rig.hand_length_mm,
        "dofs": {k: round(v, 6) for k, v in rig.pose_dict(q).items()},
    }
    if name:
        d["name"] = name
    if stats:
        d["stats"] = stats
    if lost is not None:
        d["lost"] = bool(lost)
    return d


def save_pose(path, rig: Rig, q, name=None, stats=None, lost=None) -> None:
    """Write a pose file (module doc); ``lost`` (a fit's verdict) is written when given."""
    from ..io.atomic import write_text

    write_text(path, json.dumps(pose_to_dict(rig, q, name, stats, lost), indent=1) + "\n")


def convert_pose(q, source: Rig, target: Rig) -> np.ndarray:
    """A pose vector of ``source`` as one of ``target`` (e.g. the same rig with and without its
    forearm, :func:`engine.model.forearm.with_forearm`), matched by DOF name.

    DOFs that ``target`` has and ``source`` lacks are 0; the DOFs of ``source`` that ``target``
    lacks must be ``target``'s optional ones (the forearm's: they are dropped). Raises
    :class:`PoseError` for another rig's DOF, a vector of the wrong shape, NaN or values outside
    ``target``'s limits.
    """
    return pose_from_dict({"dofs": source.pose_dict(q)}, target, f"pose of rig {source.name}")
