"""MediaPipe Hands on the shaded renders of ``python -m engine bench peer --render DIR``.

Runs in ``.venv-peer`` only (``make peer-venv``; bench/peer/requirements.txt): never imported by
the engine or by the main venv's tests. Reads ``DIR/render.json``, runs MediaPipe Hands (the
legacy ``solutions.hands`` API, whose models ship inside the mediapipe 0.10.14 wheel: no
download) in static image mode, one hand at most, on every view, and writes
``DIR/detections.json`` in the format of ``engine/bench/peer_io.py``:

* ``keypoints_px``: the 21 landmarks in pixels, OpenCV convention (pixel centres at integers):
  MediaPipe's normalised x, y span the image from its left/top edge, so ``u = x * width - 0.5``;
  MediaPipe's landmark order is the engine's keypoint order (identity map);
* ``score``: the detector's handedness classification score (the legacy API exposes no
  per-landmark or presence score; it is the confidence of the hand that was kept);
* ``handedness``: MediaPipe labels hands as if the image were mirrored (a selfie camera); the
  renders are not, so the label is swapped to the image's own ("Right" for a right hand).

Usage: ``.venv-peer/bin/python bench/peer/mediapipe_views.py DIR [--complexity 1]
[--min-confidence 0.2]``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

SWAP = {"Left": "Right", "Right": "Left"}
#: MediaPipe's min_detection_confidence. Chosen on the tuning seed 0 (21 organic poses, 8 views):
#: the default 0.5 found the hand in 110 of 168 views and triangulated to 13.4 mm MPJPE mean,
#: 0.2 in 119 views and 13.0 mm; the peer gets the better setting.
MIN_CONFIDENCE = 0.2


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", type=Path, help="the folder of bench peer --render")
    p.add_argument("--complexity", type=int, choices=(0, 1), default=1, help="hand landmark model (1: full)")
    p.add_argument("--min-confidence", type=float, default=MIN_CONFIDENCE, help="min_detection_confidence")
    p.add_argument("--out", type=Path, default=None, help="default DIR/detections.json")
    a = p.parse_args(argv)
    try:
        import cv2
        import mediapipe as mp
    except ImportError as e:
        print(f"error: {e}: run this in .venv-peer (make peer-venv)", file=sys.stderr)
        return 2
    manifest_path = a.folder / "render.json"
    if not manifest_path.is_file():
        print(
            f"error: {manifest_path} not found: run python -m engine bench peer --render first",
            file=sys.stderr,
        )
        return 2
    manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    w, h = int(manifest["width"]), int(manifest["height"])
    settings = dict(
        static_image_mode=True,
        max_num_hands=1,
        model_complexity=a.complexity,
        min_detection_confidence=a.min_confidence,
    )
    views, t0 = [], time.perf_counter()
    with mp.solutions.hands.Hands(**settings) as hands:
        for pose in manifest["poses"]:
            for cam, rel in pose["images"].items():
                bgr = cv2.imread(str(a.folder / rel), cv2.IMREAD_COLOR)
                if bgr is None or bgr.shape[:2] != (h, w):
                    print(f"error: cannot read {a.folder / rel} as a {w}x{h} image", file=sys.stderr)
                    return 2
                res = hands.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
                view = {"pose": pose["pose"], "camera": cam, "found": False}
                if res.multi_hand_landmarks:
                    lm = res.multi_hand_landmarks[0].landmark
                    cls = res.multi_handedness[0].classification[0]
                    view.update(
                        found=True,
                        score=float(cls.score),
                        handedness=SWAP[cls.label],
                        keypoints_px=[[l.x * w - 0.5, l.y * h - 0.5] for l in lm],
                    )
                views.append(view)
            found = sum(v["found"] for v in views if v["pose"] == pose["pose"])
            print(
                f"[{time.perf_counter() - t0:5.0f} s] pose {pose['pose']}: "
                f"hand found in {found}/{len(pose['images'])} views"
            )
    detector = f"mediapipe {mp.__version__} solutions.hands " + " ".join(
        f"{k}={v}" for k, v in settings.items()
    )
    out = a.out or a.folder / "detections.json"
    out.write_text(
        json.dumps({"format": "handhull-peer-2d/1", "detector": detector, "views": views}), encoding="utf-8"
    )
    print(f"wrote {out} ({sum(v['found'] for v in views)}/{len(views)} views with a hand)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
