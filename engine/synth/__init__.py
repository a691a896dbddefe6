"""Simulated data: the silhouette rasteriser, shaded RGB renders, the test motion, the benchmark
pose sets, and generated subjects (hands that are not the rig: other proportions, a forearm,
organic surfaces)."""
