"""Where the silhouettes touch the image border: the ``--forearm auto`` rule.

A bare forearm runs out of the picture, so its silhouette touches the image border; a hand alone
in the middle of the views does not. Masks are (h, w) arrays indexed [row, col] (any non-zero
pixel is the subject); sizes are pixels of the full-resolution image.

The rule (:func:`arm_in_view`): the arm is taken to be in view when, in at least
:data:`BORDER_MIN_VIEWS` views, the mask crosses the image border in one piece as wide as an
arm: its longest run of pixels along the border (:func:`border_run`) is at least
:data:`BORDER_MIN_PX` and at least :data:`BORDER_RUN_FRACTION` of the square root of the mask's
area (the silhouette's own size, so the rule does not depend on the resolution or the distance).
Measured on 640 x 480 renders of 8 sphere cameras: a finger or two of the rig's own hand leaving
the picture (spread, pointing) reach 0.20 at most; a bare forearm 0.47-1.6 in its best three views,
and over 0.2 in 6-8 of the 8 views. Failure modes, documented for the user: a hand alone whose
palm or closed fingers leave two pictures (a camera too close, or framed tightly) reads as an arm
and turns the forearm on (the fit then pays for a forearm it cannot see: ``--forearm off`` is the
answer); an arm hidden in a sleeve of the background's colour leaves it off, as it should.

A fisheye camera's mask remapped into its virtual pinhole (:mod:`engine.cameras.fisheye`) is
judged on the fisheye picture it came from, whose border is where the arm leaves the view.

The rule decides once per capture, on its first frame's masks: :func:`resolve_forearm` (a mode
to on/off) and :func:`forearm_rig` (a rig to the rig of that mode) are what the command line,
the tracker (:class:`engine.tracking.sequence.SequenceJob`'s ``forearm``) and Blender all use.
"""

from __future__ import annotations

import numpy as np

from ..errors import HandHullError

#: The values of ``--forearm``.
FOREARM_MODES = ("on", "off", "auto")
#: Views whose mask must touch the border for ``auto`` to turn the forearm on (two, so that one
#: camera that frames the hand too tightly does not decide it).
BORDER_MIN_VIEWS = 2
#: The shortest border run that can be an arm, px (speckle or a fingertip grazing the edge is not).
BORDER_MIN_PX = 10
#: The border run of an arm, as a fraction of sqrt(mask area): between the fingers' 0.20 and the
#: arms' 0.47 (module doc).
BORDER_RUN_FRACTION = 0.35


def border_pixels(mask) -> int:
    """Number of mask pixels on the image's outermost rows and columns (corners counted once)."""
    m = np.asarray(mask) > 0
    if m.ndim != 2 or m.size == 0:
        raise HandHullError(f"a mask must be a non-empty (height, width) array, got shape {m.shape}")
    if m.shape[0] <= 2 or m.shape[1] <= 2:
        return int(m.sum())
    return int(m[0].sum() + m[-1].sum() + m[1:-1, 0].sum() + m[1:-1, -1].sum())


def border_run(mask) -> int:
    """Longest run of mask pixels along the image border, px: the border walked once round as a
    closed loop (top row, right column, bottom row, left column), so a run may turn a corner."""
    m = np.asarray(mask) > 0
    if m.ndim != 2 or m.size == 0:
        raise HandHullError(f"a mask must be a non-empty (height, width) array, got shape {m.shape}")
    if m.shape[0] < 2 or m.shape[1] < 2:
        loop = m.ravel()
    else:
        loop = np.concatenate([m[0, :], m[1:, -1], m[-1, -2::-1], m[-2:0:-1, 0]])
    if loop.all() or not loop.any():
        return int(loop.sum())
    loop = np.roll(loop, -int(np.argmin(loop)))  # start on a background pixel: no run wraps round
    edges = np.flatnonzero(np.diff(np.concatenate([[0], loop.astype(np.int8), [0]])))
    return int((edges[1::2] - edges[::2]).max())


def arm_in_view(
    masks, min_views: int = BORDER_MIN_VIEWS, min_px: int = BORDER_MIN_PX, fraction=BORDER_RUN_FRACTION
) -> bool:
    """Does the subject run out of the pictures as an arm does (module doc: the ``auto`` rule)?"""
    touching = 0
    for m in masks:
        src = getattr(m, "fisheye", None)  # a remapped fisheye mask: the fisheye picture's border
        m = m if src is None else src
        run = border_run(m)
        touching += run >= min_px and run >= fraction * np.sqrt(np.count_nonzero(m))
    return bool(touching >= min(min_views, len(masks)))


def resolve_forearm(mode, masks=None) -> bool:
    """``"on"`` -> True, ``"off"`` -> False, ``"auto"`` -> :func:`arm_in_view` of ``masks``."""
    if isinstance(mode, bool):
        return mode
    if mode not in FOREARM_MODES:
        raise HandHullError(f"forearm must be one of {', '.join(FOREARM_MODES)}, not {mode!r}")
    if mode == "auto":
        if masks is None or not len(masks):
            raise HandHullError("forearm 'auto' decides on the masks: give at least one")
        return arm_in_view(masks)
    return mode == "on"


def forearm_rig(rig, mode, masks=None):
    """The rig a forearm mode asks for: ``rig`` with its forearm when :func:`resolve_forearm`
    of ``mode`` and ``masks`` says on, as the hand alone when it says off
    (:func:`engine.model.forearm.with_forearm`). ``masks`` are one frame's, in camera order.

    A rig file without a forearm (no ``optional = true`` link) stays the hand under ``auto``;
    ``on`` asks for what it cannot give and raises :class:`~engine.errors.RigError`."""
    from ..model.forearm import with_forearm

    on = resolve_forearm(mode, masks)
    if on and mode == "auto" and not rig.optional_links:
        return rig
    return with_forearm(rig, on)
