"""The files between the engine and a peer detector (``bench peer``): the render manifest the
engine writes and the 2-D detections the peer writes back. JSON; pixels in the OpenCV convention
(centres at integers, u = column, v = row); mm.

``DIR/render.json`` (:func:`write_manifest`, :func:`read_manifest`)::

    {"format": "handhull-peer-render/1", "kind": "organic", "seed": 2012, "side": "R",
     "width": 640, "height": 480, "cameras": "cameras.json", "keypoints": [21 names],
     "poses": [{"pose": 0, "class": "natural", "index": 0, "subject": "subject...",
                "wrist_deg": [flex, dev], "images": {"cam01": "pose000/cam01.png", ...}}, ...]}

``DIR/detections.json`` (the peer's; :func:`read_detections`)::

    {"format": "handhull-peer-2d/1", "detector": "free text",
     "views": [{"pose": 0, "camera": "cam01", "found": true, "score": 0.93,
                "handedness": "Right", "keypoints_px": [[u, v] x 21]}, ...]}

``keypoints_px`` follow the manifest's ``keypoints`` order, which is MediaPipe's hand landmark
order (wrist; thumb CMC, MCP, IP, tip; then MCP, PIP, DIP, tip of index, middle, ring, little):
the engine's 21 keypoints are in that order already (:mod:`engine.model.surface`), so the map
is the identity. ``handedness`` is that of the image as given (not MediaPipe's mirrored
convention). Every view of the manifest must be there exactly once; ``found: false`` views
carry no keypoints.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..errors import HandHullError
from ..jsonio import read_json

MANIFEST = "render.json"
DETECTIONS = "detections.json"
MANIFEST_FORMAT = "handhull-peer-render/1"
DETECTIONS_FORMAT = "handhull-peer-2d/1"
N_KEYPOINTS = 21


def write_manifest(folder: Path, manifest: dict) -> Path:
    path = Path(folder) / MANIFEST
    path.write_text(json.dumps({"format": MANIFEST_FORMAT, **manifest}, indent=1), encoding="utf-8")
    return path


def read_manifest(folder) -> dict:
    """``DIR/render.json``, checked for the keys the scoring needs."""
    path = Path(folder) / MANIFEST
    data = read_json(path, HandHullError, "peer render manifest")
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise HandHullError(f"{path}: not a {MANIFEST_FORMAT} manifest (run bench peer --render first)")
    for key in ("kind", "seed", "side", "width", "height", "cameras", "poses", "keypoints"):
        if key not in data:
            raise HandHullError(f"{path}: missing key {key!r}")
    if not isinstance(data["poses"], list) or not data["poses"]:
        raise HandHullError(f"{path}: 'poses' must be a non-empty list")
    for p in data["poses"]:
        for key in ("pose", "class", "index", "subject", "wrist_deg", "images"):
            if not isinstance(p, dict) or key not in p:
                raise HandHullError(f"{path}: a pose lacks {key!r}")
    return data


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def read_detections(path, manifest) -> dict:
    """The peer's detections: ``{(pose, camera): None | (uv (21, 2) float64, score, handedness)}``.

    Raises HandHullError naming the file and the view on any malformed, missing, unknown or
    repeated view.
    """
    path = Path(path)
    data = read_json(path, HandHullError, "peer detections")
    if not isinstance(data, dict) or data.get("format") != DETECTIONS_FORMAT:
        raise HandHullError(f"{path}: not a {DETECTIONS_FORMAT} file")
    views = data.get("views")
    if not isinstance(views, list):
        raise HandHullError(f"{path}: 'views' must be a list")
    wanted = {(int(p["pose"]), cam) for p in manifest["poses"] for cam in p["images"]}
    out = {}
    for n, v in enumerate(views):
        where = f"{path}: view {n}"
        if (
            not isinstance(v, dict)
            or not isinstance(v.get("pose"), int)
            or not isinstance(v.get("camera"), str)
        ):
            raise HandHullError(f"{where}: needs an integer 'pose' and a string 'camera'")
        key = (v["pose"], v["camera"])
        where = f"{path}: pose {key[0]} camera {key[1]!r}"
        if key not in wanted:
            raise HandHullError(f"{where} is not in the render manifest")
        if key in out:
            raise HandHullError(f"{where} appears twice")
        if not isinstance(v.get("found"), bool):
            raise HandHullError(f"{where}: 'found' must be true or false")
        if not v["found"]:
            out[key] = None
            continue
        score = v.get("score")
        if not _number(score) or not 0.0 <= score <= 1.0:
            raise HandHullError(f"{where}: 'score' must be a number in 0..1, got {score!r}")
        kp = v.get("keypoints_px")
        ok = isinstance(kp, list) and len(kp) == N_KEYPOINTS
        ok = ok and all(isinstance(p, list) and len(p) == 2 and all(_number(x) for x in p) for p in kp)
        if not ok:
            raise HandHullError(f"{where}: 'keypoints_px' must be {N_KEYPOINTS} pairs of finite numbers")
        hand = v.get("handedness")
        if hand not in ("Left", "Right", None):
            raise HandHullError(f"{where}: 'handedness' must be 'Left', 'Right' or absent, got {hand!r}")
        out[key] = (np.asarray(kp, np.float64), float(score), hand)
    missing = sorted(wanted - set(out))
    if missing:
        raise HandHullError(
            f"{path}: {len(missing)} view(s) of the manifest missing, first pose {missing[0][0]} "
            f"camera {missing[0][1]!r}"
        )
    return out


def views_of_pose(detections, pose: int, camera_names, handedness=None):
    """(uv (k, 21, 2) with NaN where not found, weights (k,)) of one pose's views in camera
    order; ``handedness`` ('Left'/'Right') keeps only views with that label."""
    k = len(camera_names)
    uv = np.full((k, N_KEYPOINTS, 2), np.nan)
    w = np.zeros(k)
    for i, name in enumerate(camera_names):
        d = detections.get((pose, name))
        if d is None or (handedness is not None and d[2] != handedness):
            continue
        uv[i], w[i] = d[0], d[1]
    return uv, w
