"""Calibrated cameras in the OpenCV pinhole convention (x right, y down, z forward;
x_pix = K (R X + t)), ``cameras.json`` I/O, camera layouts, the one projection kernel with lens
distortion, triangulation of a point from its pixels in several views, ChArUco calibration,
the camera files of other tools (anipose, EasyMocap, OpenCV, COLMAP: ``formats``), fisheye
lenses (:mod:`.fisheye_lens` the model, :mod:`.fisheye` the virtual pinhole carving and fitting
use) and cameras' frame offsets from the board seen moving (:mod:`.offsets`).
"""
