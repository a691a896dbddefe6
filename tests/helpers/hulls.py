"""Hulls made of given voxels, for tests of the queries on a hull (containment, grid, bounds)."""

import numpy as np

from engine.voxels.hull import Hull


def voxel_hull(ijk, h=2.0, origin_mm=(-20.0, 5.0, 3.0)) -> Hull:
    """A level-8 hull whose occupied voxels are the integer indices ``ijk`` (n, 3) (no octree
    nodes): voxel ``(i, j, k)`` spans ``origin_mm + h * [i, i + 1)`` along each axis."""
    z = np.zeros(0, np.int8)
    return Hull(
        voxel_size_mm=h,
        origin_mm=np.array(origin_mm, np.float64),
        level=8,
        root_edge_mm=512.0,
        partial="keep",
        ijk=np.ascontiguousarray(ijk, np.int32),
        node_level=z,
        node_ijk=np.zeros((0, 3), np.int32),
        node_state=z,
        node_child=np.zeros(0, np.int32),
        level_start=np.zeros(10, np.int64),
        stats={},
    )
