"""The rig with or without its forearm, and pose vectors moved between the two.

A rig file's optional links (``optional = true``: hand31's forearm, DOFs ``wrist.flex`` and
``wrist.dev`` after the hand's 31) are loaded only on request (:func:`engine.model.rig.load_rig`
with ``forearm=True``). :func:`with_forearm` gives the same rig (file, side, hand length) with
or without them; :func:`engine.model.pose.convert_pose` moves a pose vector between the two by
DOF name. Whether a capture needs the forearm is the rule of :mod:`engine.capture.border`
(``on``/``off``/``auto``); :func:`engine.capture.border.forearm_rig` applies it to a rig.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import RigError
from .rig import Rig, load_rig


def with_forearm(rig: Rig, on: bool) -> Rig:
    """``rig`` with its forearm (``on=True``) or as the hand alone (``on=False``).

    Returns ``rig`` itself when it already is so; otherwise the rig file ``rig.source`` is loaded
    again with the same side and hand length. Raises :class:`RigError` when ``on`` is not a bool,
    when the file has no optional link to turn on, or when the rig was not loaded from a file.
    """
    if not isinstance(on, bool):
        raise RigError(f"forearm must be True or False, not {on!r}")
    if rig.has_forearm == on:
        return rig
    if on and not rig.optional_links:
        raise RigError(
            f"rig {rig.name} ({rig.source}) has no forearm: its file marks no link optional = true"
        )
    if not Path(rig.source).is_file():
        raise RigError(
            f"rig {rig.name} was not loaded from a rig file ({rig.source}): load it with "
            "engine.model.rig.load_rig(..., forearm=True) instead"
        )
    return load_rig(rig.source, side=rig.side, hand_length_mm=rig.hand_length_mm, forearm=on)
