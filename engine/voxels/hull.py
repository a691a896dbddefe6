"""The voxel hull produced by carving: flat octree arrays, occupied voxels, point queries, npz I/O.

Owns :class:`Hull` and its file format. Units mm, frame = the cameras' world frame. Voxel
``(i, j, k)`` at the finest level is the half-open cube ``origin_mm + voxel_size_mm * ([i, i+1) x
[j, j+1) x [k, k+1))``, its centre ``origin_mm + (ijk + 0.5) * voxel_size_mm``.

Queries for the fitter run on a dense grid over the occupied bounding box grown by a margin of
``max(2 voxels, GRID_MARGIN_MM)``, built lazily on first use (occupancy for :meth:`Hull.contains`,
then the exact EDT of :mod:`engine.edt` for :meth:`Hull.distance` / :meth:`Hull.nearest`):

* ``contains(p)``: p lies in an occupied voxel (O(1): one grid lookup, the rule of
  :mod:`engine.voxels.contain`).
* ``distance(p)``: 0 inside; outside, the Euclidean distance (mm) from p to the occupied voxel
  cube found through the 8 grid cells around p, and ``nearest(p)`` the closest point of that
  cube (p itself inside). The EDT is exact on cell centres; for an arbitrary point the chosen
  cube is the best of the 8 surrounding centres' nearest cubes, so ``d_true <= distance(p) <=
  d_true + 3 sqrt(3) / 2 * voxel`` (triangle inequality; in practice it is almost always exact).
  The distance is 0 on the closed hull surface and grows continuously outside.
* Points outside the grid are clamped into it to choose the candidate cubes, but the distance
  is measured from the point itself, so it stays a true distance to an occupied cube (an upper
  bound of the distance to the hull, at most ``|p - clamp(p)| + distance(clamp(p))``).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HullError

#: Node states (int8) in :attr:`Hull.node_state`.
EMPTY, FULL, PARTIAL = 0, 1, 2
#: Dense query grid margin around the occupied box, mm (>= 2 voxels): model vertices near the hull
#: are looked up directly, farther ones through the clamped-grid rule of the module doc.
GRID_MARGIN_MM = 10.0
HULL_FORMAT = 1


@dataclass(frozen=True, eq=False)
class Hull:
    """A carved voxel hull.

    Attributes
    ----------
    voxel_size_mm : float
        Edge of a finest-level voxel, ``root_edge_mm / 2**level``.
    origin_mm : (3,) float64, mm
        Min corner of the root cube.
    level : int
        Finest level.
    root_edge_mm : float
        Root cube edge.
    partial : str
        Partial-leaf policy used ("keep" or "drop").
    ijk : (N, 3) int32
        Every occupied voxel at the finest level (full nodes expanded).
    node_level : (M,) int8 ; node_ijk : (M, 3) int32 ; node_state : (M,) int8
        Every tested node of every level: its level, index at that level, state (EMPTY 0, FULL 1,
        PARTIAL 2), level by level (root first).
    node_child : (M,) int32
        Index of a partial node's first child (its 8 children are consecutive, child
        ``a + 2 b + 4 c`` at ``2 ijk + (a, b, c)``), -1 for none.
    level_start : (level + 2,) int64
        Nodes of level l are ``level_start[l]:level_start[l + 1]``.
    stats : dict
        Per level (lists, root first): "tests" (nodes tested), "camera_tests" (node-view tests),
        "full", "partial", "empty"; "n_cameras", "pad_px", "seconds" (carving time).
    """

    voxel_size_mm: float
    origin_mm: np.ndarray
    level: int
    root_edge_mm: float
    partial: str
    ijk: np.ndarray
    node_level: np.ndarray
    node_ijk: np.ndarray
    node_state: np.ndarray
    node_child: np.ndarray
    level_start: np.ndarray
    stats: dict
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        for a in (
            self.origin_mm,
            self.ijk,
            self.node_level,
            self.node_ijk,
            self.node_state,
            self.node_child,
            self.level_start,
        ):
            a.setflags(write=False)

    # -- summary -----------------------------------------------------------------------------
    @property
    def n_voxels(self) -> int:
        return int(self.ijk.shape[0])

    @property
    def is_empty(self) -> bool:
        """No occupied voxel: the hand was not seen (the fitter refuses such a hull)."""
        return self.n_voxels == 0

    @property
    def volume_mm3(self) -> float:
        return self.n_voxels * self.voxel_size_mm**3

    @property
    def occupied_leaves(self) -> np.ndarray:
        """Indices (L,) int64 into the node arrays of the occupied octree leaves: full nodes, plus
        the finest level's partial nodes under ``partial="keep"``."""
        occ = self.node_state == FULL
        if self.partial == "keep":
            occ |= (self.node_state == PARTIAL) & (self.node_level == self.level)
        return np.flatnonzero(occ)

    def nodes(self, level: int):
        """(ijk (m, 3) int32, state (m,) int8) of the nodes tested at ``level``."""
        s = slice(int(self.level_start[level]), int(self.level_start[level + 1]))
        return self.node_ijk[s], self.node_state[s]

    def centers(self) -> np.ndarray:
        """Voxel centres (N, 3) float64, mm."""
        return self.origin_mm + (self.ijk + 0.5) * self.voxel_size_mm

    def bounds_mm(self) -> np.ndarray:
        """(2, 3) min and max corner of the occupied voxels, mm (NaN when empty)."""
        if self.is_empty:
            return np.full((2, 3), np.nan)
        from .octree_kernels import ijk_range

        lo, hi = ijk_range(np.ascontiguousarray(self.ijk))
        return self.origin_mm + np.stack([lo, hi + 1]) * self.voxel_size_mm

    def summary(self) -> str:
        s = self.stats
        ms = f", {1e3 * s['seconds']:.1f} ms" if "seconds" in s else ""
        tests = f", {sum(s['tests'])} node tests" if "tests" in s else ""
        cams = f", {s['n_cameras']} cameras" if "n_cameras" in s else ""
        empty = " (EMPTY: no voxel is inside every silhouette)" if self.is_empty else ""
        return (
            f"{self.n_voxels} voxels of {self.voxel_size_mm:g} mm (level {self.level}, "
            f"{self.partial}), {self.volume_mm3 / 1e3:.1f} cm^3{cams}{tests}{ms}{empty}"
        )

    # -- queries -----------------------------------------------------------------------------
    def _grid(self):
        g = self._cache.get("grid")
        if g is None:
            h = self.voxel_size_mm
            margin = max(2, math.ceil(GRID_MARGIN_MM / h))
            if self.is_empty:
                lo = np.zeros(3, np.int64)
                occ = np.zeros((1, 1, 1), np.uint8)
            else:
                from .octree_kernels import ijk_range, occupancy

                ijk = np.ascontiguousarray(self.ijk)
                lo, hi = ijk_range(ijk)
                lo -= margin
                shape = tuple(int(v) for v in hi + 1 + margin - lo)
                occ = occupancy(ijk, lo, *shape)
            g = {"g0": np.ascontiguousarray(self.origin_mm + lo * h), "occ": occ}
            self._cache["grid"] = g
        return g

    def occupancy_grid(self):
        """The dense grid behind :meth:`contains`, for kernels that query it themselves.

        Returns
        -------
        g0 : (3,) float64, mm
            World position of cell (0, 0, 0)'s min corner.
        occ : (nx, ny, nz) uint8
            1 where a voxel is occupied; cell size ``voxel_size_mm``; a margin of empty cells.
        """
        g = self._grid()
        return g["g0"], g["occ"]

    def _field(self):
        g = self._grid()
        if "ax" not in g:
            if self.is_empty:
                raise HullError(
                    "the hull is empty (no voxel is inside every silhouette), so it has no "
                    "distance field: check that every camera sees the hand"
                )
            from .edt import edt_nearest

            _, g["ax"], g["ay"], g["az"] = edt_nearest(g["occ"])
        return g

    @staticmethod
    def _points(points) -> np.ndarray:
        try:
            p = np.ascontiguousarray(points, dtype=np.float64)
        except (TypeError, ValueError):
            raise HullError("points must be an (n, 3) array of numbers, mm") from None
        if p.ndim == 1 and p.shape == (3,):
            p = p[None]
        if p.ndim != 2 or p.shape[1] != 3:
            raise HullError(f"points must have shape (n, 3), got {p.shape}")
        if not np.isfinite(p).all():
            raise HullError("points contain NaN or infinity")
        return p

    def contains(self, points_mm) -> np.ndarray:
        """Whether each point lies in an occupied voxel.

        Parameters
        ----------
        points_mm : (n, 3) float, mm

        Returns
        -------
        (n,) bool
        """
        from .contain import contains_parallel

        p = self._points(points_mm)
        g = self._grid()
        out = np.empty(p.shape[0], np.bool_)
        contains_parallel(p, g["g0"], float(self.voxel_size_mm), g["occ"], out)
        return out

    def distance_and_nearest(self, points_mm):
        """(distance (n,) float64 mm, nearest (n, 3) float64 mm); see :meth:`distance`."""
        from .edt import _nearest

        p = self._points(points_mm)
        g = self._field()
        dist = np.empty(p.shape[0])
        near = np.empty((p.shape[0], 3))
        _nearest(p, g["g0"], float(self.voxel_size_mm), g["occ"], g["ax"], g["ay"], g["az"], dist, near)
        return dist, near

    def distance(self, points_mm) -> np.ndarray:
        """Distance from each point to the hull (0 inside), mm (module doc: the exact rule).

        Parameters
        ----------
        points_mm : (n, 3) float, mm

        Returns
        -------
        (n,) float64, mm

        Raises
        ------
        HullError
            The hull is empty.
        """
        return self.distance_and_nearest(points_mm)[0]

    def nearest(self, points_mm) -> np.ndarray:
        """Nearest occupied point of each point (itself inside), (n, 3) float64 mm."""
        return self.distance_and_nearest(points_mm)[1]

    # -- I/O ---------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """Write the hull as ``.npz`` (keys: voxel_size_mm, origin_mm, level, ijk, root_edge_mm,
        partial, node_level, node_ijk, node_state, node_child, level_start, stats (JSON), format)."""
        from ..io.atomic import atomic_file

        path = Path(path)
        arrays = {
            "format": np.int64(HULL_FORMAT),
            "voxel_size_mm": np.float64(self.voxel_size_mm),
            "origin_mm": self.origin_mm,
            "level": np.int64(self.level),
            "ijk": self.ijk,
            "root_edge_mm": np.float64(self.root_edge_mm),
            "partial": np.str_(self.partial),
            "node_level": self.node_level,
            "node_ijk": self.node_ijk,
            "node_state": self.node_state,
            "node_child": self.node_child,
            "level_start": self.level_start,
            "stats": np.str_(json.dumps(self.stats)),
        }
        buf = io.BytesIO()  # whole in memory first: a failing device never sees half a zip
        np.savez(buf, **arrays)
        with atomic_file(path) as tmp, open(tmp, "wb") as fh:
            fh.write(buf.getvalue())
        return path


def load_hull(path) -> Hull:
    """Read a hull ``.npz`` written by :meth:`Hull.save` (or any npz with voxel_size_mm,
    origin_mm, level and ijk; the octree arrays are then empty)."""
    path = Path(path)
    if not path.is_file():
        raise HullError(f"hull file {path} not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise HullError(f"{path} is not a readable .npz hull ({e})") from None
    missing = [k for k in ("voxel_size_mm", "origin_mm", "level", "ijk") if k not in data]
    if missing:
        raise HullError(f"{path} lacks {', '.join(missing)}: not a hull file (write it with Hull.save)")
    h = float(data["voxel_size_mm"])
    level = int(data["level"])
    origin = np.asarray(data["origin_mm"], dtype=np.float64)
    ijk = np.asarray(data["ijk"])
    if not (math.isfinite(h) and h > 0) or origin.shape != (3,) or not np.isfinite(origin).all():
        raise HullError(f"{path}: voxel_size_mm must be > 0 and origin_mm 3 finite numbers")
    if ijk.ndim != 2 or ijk.shape[1] != 3 or ijk.dtype.kind not in "iu":
        raise HullError(f"{path}: ijk must be an (N, 3) integer array, got {ijk.shape} {ijk.dtype}")
    root = float(data["root_edge_mm"]) if "root_edge_mm" in data else h * 2**level
    empty_nodes = {
        "node_level": np.zeros(0, np.int8),
        "node_ijk": np.zeros((0, 3), np.int32),
        "node_state": np.zeros(0, np.int8),
        "node_child": np.zeros(0, np.int32),
        "level_start": np.zeros(level + 2, np.int64),
    }
    dtypes = {
        "node_level": np.int8,
        "node_ijk": np.int32,
        "node_state": np.int8,
        "node_child": np.int32,
        "level_start": np.int64,
    }
    nodes = {
        k: np.ascontiguousarray(data[k], dtype=dtypes[k]) if k in data else v for k, v in empty_nodes.items()
    }
    stats = json.loads(str(data["stats"])) if "stats" in data else {}
    return Hull(
        voxel_size_mm=h,
        origin_mm=origin,
        level=level,
        root_edge_mm=root,
        partial=str(data["partial"]) if "partial" in data else "keep",
        ijk=np.ascontiguousarray(ijk, dtype=np.int32),
        stats=stats,
        **nodes,
    )
