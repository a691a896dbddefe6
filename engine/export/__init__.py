"""Exports of a tracked motion that need no Blender: the 21 keypoints per frame (CSV, NPY, NPZ)
and BVH, read from ``poses.jsonl`` or a pose file.

Modules: :mod:`.motion` (reading the poses, checked against the rig), :mod:`.keypoints` (the
21-keypoint tables), :mod:`.bvh` (the skeleton and its motion as BVH). The command line is
``python -m engine export keypoints|bvh`` (:mod:`engine.cli.export`).
"""
