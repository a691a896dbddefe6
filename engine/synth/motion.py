"""The simulated test motion: an open hand closing into a fist, then pointing, with mild global motion.

Owns the motion used by ``bench track``, the demo and the sequence tests, and the helper that
renders its silhouettes as a mask sequence ``<folder>/<camera name>/<frame:06d>.png`` with the
engine's simulator (:func:`engine.raster.simulate`). Units are the rig's: degrees and mm, in the
rig frame (= world frame with the identity base).

The motion (``n`` frames, phase ``s = i / (n - 1)`` from 0 to 1):

- ``s`` in [0, 0.15]: the open hand (every DOF 0 but a slight natural flexion,
  :data:`engine.model.shapes.MOTION_OPEN`);
- [0.15, 0.5]: closes into a fist (:data:`~engine.model.shapes.MOTION_FIST`: fingers curled,
  thumb folded over them);
- [0.5, 0.6]: holds the fist;
- [0.6, 0.9]: opens the index finger and lifts the thumb into pointing
  (:data:`~engine.model.shapes.MOTION_POINTING`);
- [0.9, 1]: holds the pointing hand.

Transitions ease in and out (``3 t^2 - 2 t^3``), so joint speeds peak at 1.5 times their mean:
with 120 frames the fastest joint (the index PIP, 100 deg in 36 frames) moves 4.2 deg a frame.
The global pose drifts smoothly on top: the wrist translates along a Lissajous curve of
amplitude :data:`DRIFT_MM` and turns by up to :data:`TURN_DEG` about each axis, all zero at the
first frame, so a track that starts from the rest pose starts close to the truth.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..errors import HandHullError
from ..model.rig import Rig
from ..model.shapes import MOTION_FIST, MOTION_OPEN, MOTION_POINTING, NATURAL_SPREAD, NATURAL_THUMB_OPEN

#: Wrist translation amplitude (mm) along x, y, z of the Lissajous drift.
DRIFT_MM = (15.0, 10.0, 12.0)
#: Largest wrist rotation (deg) about x, y, z.
TURN_DEG = (12.0, 15.0, 10.0)
#: (phase start, phase end, pose from, pose to) of the finger motion.
PHASES = (
    (0.0, 0.15, "open", "open"),
    (0.15, 0.5, "open", "fist"),
    (0.5, 0.6, "fist", "fist"),
    (0.6, 0.9, "fist", "pointing"),
    (0.9, 1.0, "pointing", "pointing"),
)
#: The key poses the phases name.
KEY_POSES = {"open": MOTION_OPEN, "fist": MOTION_FIST, "pointing": MOTION_POINTING}


def _ease(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def motion(rig: Rig, n_frames: int = 120, global_motion: bool = True) -> np.ndarray:
    """The poses of the simulated motion (see the module doc).

    Parameters
    ----------
    rig : Rig
        A rig with hand31's DOF names (``thumb.cm.flex``, ``index.mp.flex``, ...).
    n_frames : int
        Number of frames, at least 2.
    global_motion : bool
        Add the wrist drift and turn (default); without it the wrist stays at the origin.

    Returns
    -------
    (n_frames, d) float64
        Pose vectors (deg / mm) within the rig's limits.
    """
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 2:
        raise HandHullError(f"n_frames must be an integer >= 2, got {n_frames!r}")
    keys = {name: rig.pose_vector(p) for name, p in KEY_POSES.items()}
    s = np.linspace(0.0, 1.0, int(n_frames))
    out = np.empty((len(s), rig.n_dofs))
    for i, si in enumerate(s):
        for a, b, p0, p1 in PHASES:
            if si <= b or b == 1.0:
                w = _ease((si - a) / (b - a))
                out[i] = (1.0 - w) * keys[p0] + w * keys[p1]
                break
    if global_motion:
        tau = 2.0 * math.pi * s
        drift = np.column_stack([np.sin(tau), np.sin(2.0 * tau), 0.5 * (1.0 - np.cos(tau))])
        turn = np.column_stack([np.sin(tau), 0.5 * (1.0 - np.cos(tau)), np.sin(2.0 * tau)])
        for axis, name in enumerate("xyz"):
            out[:, rig.dof_index(f"global.t{name}")] = DRIFT_MM[axis] * drift[:, axis]
            out[:, rig.dof_index(f"global.r{name}")] = TURN_DEG[axis] * turn[:, axis]
    return np.clip(out, rig.dof_min, rig.dof_max)


#: The calibration motion of the shape fit (engine.shape): the open hand with fingers spread and
#: the thumb out, held, then slowly closed into the fist (the thumb follows the fingers).
CALIBRATION_OPEN = {**MOTION_OPEN, **NATURAL_SPREAD, **NATURAL_THUMB_OPEN}


def calibration_motion(rig: Rig, n_frames: int = 30, global_motion: bool = True) -> np.ndarray:
    """The calibration motion (``engine.shape``'s module doc): the first fifth open and spread
    (:data:`CALIBRATION_OPEN`), then closing into :data:`~engine.model.shapes.MOTION_FIST`
    (eased; the thumb starts to fold when the fingers are half way). The global pose drifts as in
    :func:`motion` at half the amplitude. Returns (n_frames, d) float64 within the rig's limits."""
    if isinstance(n_frames, bool) or not isinstance(n_frames, (int, np.integer)) or n_frames < 2:
        raise HandHullError(f"n_frames must be an integer >= 2, got {n_frames!r}")
    open_, fist = rig.pose_vector(CALIBRATION_OPEN), rig.pose_vector(MOTION_FIST)
    thumb = np.array([n.startswith("thumb.") for n in rig.dof_names])
    s = np.linspace(0.0, 1.0, int(n_frames))
    fingers = _ease((s - 0.2) / 0.8)
    thumbs = _ease((s - 0.6) / 0.4)
    w = np.where(thumb[None, :], thumbs[:, None], fingers[:, None])
    out = (1.0 - w) * open_ + w * fist
    if global_motion:
        tau = math.pi * s
        for axis, name in enumerate("xyz"):
            out[:, rig.dof_index(f"global.t{name}")] = 0.5 * DRIFT_MM[axis] * np.sin(tau + axis)
            out[:, rig.dof_index(f"global.r{name}")] = 0.5 * TURN_DEG[axis] * np.sin(tau + 2 * axis)
    return np.clip(out, rig.dof_min, rig.dof_max)


def render_sequence(rig: Rig, poses, cameras, folder, first_frame: int = 1, surface=None) -> list:
    """Simulate the masks of every pose and write ``<folder>/<camera>/<frame:06d>.png``.

    Parameters
    ----------
    rig : Rig
    poses : (n, d) float64
        One pose per frame (e.g. :func:`motion`).
    cameras : list of Camera
    folder : path
    first_frame : int
        Frame number of ``poses[0]``; the others follow consecutively.

    Returns
    -------
    list of int
        The frame numbers written.
    """
    from ..capture.masks import save_masks
    from ..model.surface import build_surface
    from .raster import simulate

    surface = build_surface(rig) if surface is None else surface
    folder = Path(folder)
    frames = []
    for i, q in enumerate(np.atleast_2d(poses)):
        frame = int(first_frame) + i
        save_masks(folder, cameras, simulate(rig, q, cameras, surface=surface), frame=frame)
        frames.append(frame)
    return frames


def simulated_masks(rig: Rig, poses, cameras, surface=None) -> list:
    """In-memory masks of every pose: a list (one per frame) of lists (one per camera) of uint8."""
    from ..model.surface import build_surface
    from .raster import simulate

    surface = build_surface(rig) if surface is None else surface
    return [simulate(rig, q, cameras, surface=surface) for q in np.atleast_2d(poses)]
