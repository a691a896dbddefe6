"""A small BVH reader and its forward kinematics, written from the format's description and
independent of the engine's writer (the tests check one against the other).

The format: ``HIERARCHY`` of ``ROOT`` / ``JOINT`` blocks with ``OFFSET x y z`` and ``CHANNELS n
...``, leaf ``End Site`` blocks with an ``OFFSET``; then ``MOTION``, ``Frames: n``,
``Frame Time: s`` and one line of channel values per frame in the order the channels were
declared (depth first). A joint's local transform is the translation by its offset plus its
position channels, then the rotations in the listed
channel order: ``Zrotation Xrotation Yrotation`` is ``Rz @ Rx @ Ry``, angles in degrees.
"""

from __future__ import annotations

import numpy as np


def read_bvh(text: str) -> dict:
    """-> {"names", "parents", "offsets" (n, 3), "channels" [list of str per joint],
    "end_sites" {joint: (3,)}, "frame_time", "motion" (frames, channels)}"""
    tok = text.split()
    pos = 0
    names, parents, offsets, channels, ends = [], [], [], [], {}
    stack = []
    assert tok[pos] == "HIERARCHY"
    pos += 1
    while tok[pos] != "MOTION":
        t = tok[pos]
        if t in ("ROOT", "JOINT"):
            names.append(tok[pos + 1])
            parents.append(stack[-1] if stack else -1)
            offsets.append(None)
            channels.append([])
            pos += 2
        elif t == "End":
            assert tok[pos + 1] == "Site" and tok[pos + 2] == "{" and tok[pos + 3] == "OFFSET"
            ends[stack[-1]] = np.array([float(v) for v in tok[pos + 4 : pos + 7]])
            assert tok[pos + 7] == "}"
            pos += 8
        elif t == "{":
            stack.append(len(names) - 1)
            pos += 1
        elif t == "}":
            stack.pop()
            pos += 1
        elif t == "OFFSET":
            offsets[stack[-1]] = np.array([float(v) for v in tok[pos + 1 : pos + 4]])
            pos += 4
        elif t == "CHANNELS":
            n = int(tok[pos + 1])
            channels[stack[-1]] = tok[pos + 2 : pos + 2 + n]
            pos += 2 + n
        else:
            raise ValueError(f"unexpected token {t!r}")
    assert tok[pos + 1] == "Frames:" and tok[pos + 3] == "Frame" and tok[pos + 4] == "Time:"
    n_frames = int(tok[pos + 2])
    frame_time = float(tok[pos + 5])
    values = np.array([float(v) for v in tok[pos + 6 :]])
    width = sum(len(c) for c in channels)
    assert values.size == n_frames * width, (values.size, n_frames, width)
    return {
        "names": names,
        "parents": np.array(parents),
        "offsets": np.array(offsets),
        "channels": channels,
        "end_sites": ends,
        "frame_time": frame_time,
        "motion": values.reshape(n_frames, width),
    }


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    if axis == "X":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "Y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def joint_positions(bvh: dict, frame: int, scale: float = 1.0) -> tuple:
    """World positions of every joint (n, 3) and of every end site {joint: (3,)} at ``frame``,
    times ``scale``."""
    row = bvh["motion"][frame]
    col = 0
    n = len(bvh["names"])
    G = [None] * n
    for j in range(n):
        local = np.eye(4)
        local[:3, 3] = bvh["offsets"][j]
        rot = np.eye(3)
        for ch in bvh["channels"][j]:
            v = row[col]
            col += 1
            if ch.endswith("position"):
                local["XYZ".index(ch[0]), 3] += v
            else:
                rot = rot @ _rot(ch[0], v)
        local[:3, :3] = rot
        p = bvh["parents"][j]
        G[j] = local if p < 0 else G[p] @ local
    heads = np.array([g[:3, 3] for g in G]) * scale
    ends = {j: (G[j][:3, :3] @ off + G[j][:3, 3]) * scale for j, off in bvh["end_sites"].items()}
    return heads, ends
