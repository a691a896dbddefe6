"""Benchmarks (``python -m engine bench ...``, dispatched by :mod:`engine.cli.bench`): they print
tables and are never run as tests.

Times are medians over repeats after a warm-up call (numba compiled and cached); this machine
is shared and noisy, so compare rows of one run, not runs. :mod:`.common` holds the timing and
table helpers; one module per benchmark (simulate, carve, track, accuracy and its subject rows
in subjects, table1, peer: HandHull against MediaPipe Hands + triangulation, its files in
peer_io; calib: calibration against ground truth on rendered rigs, its rigs in calib_rig).
"""
