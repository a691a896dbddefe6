"""Motions written as the engine's files, for the export tests."""

import json

import numpy as np

from engine.model.pose import pose_to_dict
from engine.synth.motion import motion


def write_poses(path, rig, poses, first=1, quality=True):
    """``poses`` (n, d) as ``poses.jsonl`` lines from frame ``first``; returns the frames."""
    frames = np.arange(first, first + len(poses))
    lines = []
    for f, q in zip(frames, poses):
        d = {"frame": int(f), **pose_to_dict(rig, q)}
        if quality:
            d["quality"] = {"outside_fraction": 0.0, "residual_mm": 0.1, "lost": False}
        lines.append(json.dumps(d))
    path.write_text("\n".join(lines) + "\n")
    return frames


def sample_motion(rig, n=12):
    """``n`` frames of the test motion (open -> fist -> pointing, the wrist moving and turning)."""
    return motion(rig, n)
