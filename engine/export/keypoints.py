"""The 21 3-D hand keypoints of every frame of a motion, as CSV, NPY or NPZ (world mm).

The keypoints are the benchmark's own (:func:`engine.model.surface.posed_keypoints`: the points
the MPJPE is scored on), in the MediaPipe / OpenPose hand order: the wrist, then per digit, thumb
to little, 4 points from proximal to the tip. Each is a point of the rig (hand31's links):

- 0 ``wrist``: the head of ``hand`` (the wrist crease, the rig's origin);
- 1-3 ``thumb_cmc``, ``thumb_mcp``, ``thumb_ip``: the heads of ``thumb.meta``, ``thumb.prox``,
  ``thumb.dist``; 4 ``thumb_tip``: the tip of ``thumb.dist``;
- 5-7 ``index_mcp``, ``index_pip``, ``index_dip``: the heads of ``index.prox``, ``index.mid``,
  ``index.dist``; 8 ``index_tip``: the tip of ``index.dist``;
- 9-12 ``middle_*``, 13-16 ``ring_*``, 17-20 ``little_*``: the same four points of each finger.

A **tip** is the end of the distal link's surface capsule on its axis, ``span_end + min(radius)``
along the link's Y_b from its head: the fingertip's skin (for hand31 at 189 mm about 0.04 mm from
the bone's tail, the end of the link's length). Coordinates are in the world frame of the poses
(the rig frame moved by the global DOFs; in Blender the armature object's frame), millimetres.

Files (by suffix): ``.csv`` one row per frame, ``frame`` then ``<name>_x, <name>_y, <name>_z`` per
keypoint in the order above; ``.npy`` one (n, 21, 3) float64 array in mm, rows in the order of
the frames read (frame numbers are not stored: use ``.csv`` or ``.npz`` when they matter);
``.npz`` the arrays ``keypoints`` (n, 21, 3) mm, ``frames`` (n,) int64 and ``names`` (21,) str.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import HandHullError, RigError

#: The keypoint names of the files, in the MediaPipe / OpenPose hand order.
NAMES = (
    "wrist",
    "thumb_cmc",
    "thumb_mcp",
    "thumb_ip",
    "thumb_tip",
    *(f"{f}_{j}" for f in ("index", "middle", "ring", "little") for j in ("mcp", "pip", "dip", "tip")),
)
#: Keypoint file suffixes this module writes.
SUFFIXES = (".csv", ".npy", ".npz")
#: Decimals of the CSV's millimetres (1 nm: below any error the engine reports).
CSV_DECIMALS = 6


def check_rig_keypoints(rig, surface) -> None:
    """Refuse a rig whose keypoints are not the 21 of the MediaPipe layout (the wrist and 4 per
    digit, thumb to little), naming what it has."""
    names = surface.keypoint_names
    digits = [n.split(".")[0] for n in names[1:]]
    want = [d for d in ("thumb", "index", "middle", "ring", "little") for _ in range(4)]
    if len(names) != len(NAMES) or names[0] != "wrist" or digits != want:
        raise RigError(
            f"rig {rig.name} ({rig.source}) has {len(names)} keypoints ({', '.join(names)}); the export "
            "needs the 21 of the MediaPipe hand: the wrist and 4 per digit, thumb to little"
        )


def motion_keypoints(rig, poses) -> np.ndarray:
    """World keypoints of every pose.

    Parameters
    ----------
    rig : Rig
    poses : (n, d) float64
        Pose vectors of ``rig`` (deg / mm).

    Returns
    -------
    (n, 21, 3) float64, mm : in the order of :data:`NAMES`.
    """
    from ..model.kinematics import forward_nb
    from ..model.surface import build_surface, posed_keypoints

    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != rig.n_dofs:
        raise HandHullError(f"poses have shape {poses.shape}; expected (n, {rig.n_dofs}) for rig {rig.name}")
    surface = build_surface(rig)
    check_rig_keypoints(rig, surface)
    out = np.empty((len(poses), len(NAMES), 3))
    for i, q in enumerate(poses):
        out[i] = posed_keypoints(surface, forward_nb(rig, q))
    return out


def check_keypoints_path(path) -> Path:
    """Refuse an output name whose suffix is not one of :data:`SUFFIXES` (before any work)."""
    path = Path(path)
    if path.suffix.lower() not in SUFFIXES:
        raise HandHullError(
            f"{path.name}: keypoint files end in {', '.join(SUFFIXES)} (CSV, NumPy array, NumPy archive)"
        )
    return path


def write_keypoints(path, frames, keypoints) -> Path:
    """Write ``keypoints`` (n, 21, 3) mm of ``frames`` (n,) to ``path``, atomically, in the format of
    its suffix (module doc). Returns the path."""
    from ..io.atomic import atomic_file

    path = check_keypoints_path(path)
    kp = np.asarray(keypoints, dtype=np.float64)
    frames = np.asarray(frames, dtype=np.int64).ravel()
    if kp.shape != (len(frames), len(NAMES), 3):
        raise HandHullError(f"keypoints have shape {kp.shape}; expected ({len(frames)}, {len(NAMES)}, 3)")
    if len(frames) == 0:
        raise HandHullError("no frames: nothing to write")
    suffix = path.suffix.lower()
    with atomic_file(path) as tmp:
        if suffix == ".npy":
            with open(tmp, "wb") as fh:
                np.save(fh, kp)
        elif suffix == ".npz":
            with open(tmp, "wb") as fh:
                np.savez(fh, keypoints=kp, frames=frames, names=np.array(NAMES))
        else:
            header = ",".join(["frame", *(f"{n}_{a}" for n in NAMES for a in "xyz")])
            rows = [
                ",".join([str(int(f)), *(f"{v:.{CSV_DECIMALS}f}" for v in k.ravel())])
                for f, k in zip(frames, kp)
            ]
            Path(tmp).write_text("\n".join([header, *rows]) + "\n", encoding="utf-8")
    return path


def read_keypoints_csv(path) -> tuple:
    """Read a keypoint CSV written by :func:`write_keypoints` -> (frames (n,) int64, (n, 21, 3) mm)."""
    path = Path(path)
    lines = path.read_text(encoding="utf-8").splitlines()
    want = ",".join(["frame", *(f"{n}_{a}" for n in NAMES for a in "xyz")])
    if not lines or lines[0] != want:
        raise HandHullError(f"{path}: not a HandHull keypoint CSV (its header differs)")
    try:
        table = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:] if ln.strip()])
    except ValueError as e:
        raise HandHullError(f"{path}: {e}") from None
    table = table.reshape(-1, 1 + 3 * len(NAMES))
    return table[:, 0].astype(np.int64), table[:, 1:].reshape(-1, len(NAMES), 3)
