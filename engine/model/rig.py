"""The hand rig as data: load ``rigs/<name>.toml`` into a :class:`Rig` (links, DOFs, limits).

Owns the rig frame (see the comment block of ``rigs/hand31.toml``): millimetres, +Y distal,
+Z dorsal, +X ulnar for a right hand. A left hand is the mirror image in x of the right hand,
derived here (``side="L"``), never written as a second file. DOF values are in the units of
their kind: degrees for rotations, millimetres for locations, and one vector of values means
the same anatomical pose on either side.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import PoseError, RigError
from .rig_checks import (  # noqa: F401  (AXES, KINDS, KIND_ROTATION: part of this module's names)
    AXES,
    KIND_LOCATION,
    KIND_ROTATION,
    KINDS,
    _frame,
    _number,
    _toposort,
    _unknown,
    _vector,
    link_dofs,
)

RIGS_DIR = Path(__file__).resolve().parents[2] / "rigs"

#: Blender's Euler rotation modes; for mode "ABC" the matrix is R_C @ R_B @ R_A.
EULER_MODES = ("XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX")
UNITS = {KIND_ROTATION: "deg", KIND_LOCATION: "mm"}

_RIG_KEYS = {"name", "side", "hand_length_mm", "reference_length_mm"}
_SURFACE_KEYS = {"segments", "cap_rings", "ring_spacing_mm"}
_LINK_KEYS = {
    "name",
    "parent",
    "head",
    "direction",
    "z_hint",
    "length",
    "radius",
    "span",
    "dofs",
    "rotation_mode",
    "palm",
    "radius_end",
    "ring_spacing_mm",
    "optional",
}
_TOP_KEYS = {"rig", "surface", "link"}


@dataclass(frozen=True, eq=False)
class Rig:
    """A hand rig, ready for kinematics. Arrays are read-only.

    Attributes
    ----------
    name, side : str
        Rig name (``"hand31"``) and ``"R"`` or ``"L"``.
    hand_length_mm : float
        Wrist crease to middle fingertip.
    link_names : tuple of str
        Link names without side suffix, parents before children.
    parents : (n,) int64
        Parent link index, -1 for the root.
    rest : (n, 4, 4) float64, mm
        Rest frame of every link in the rig frame (columns X_b, Y_b, Z_b, head).
    rest_rel : (n, 4, 4) float64, mm
        Rest frame relative to the parent's rest frame (``rest[p]^-1 @ rest[i]``).
    lengths : (n,) float64, mm
        Link lengths (head to tail along Y_b).
    euler_order : (n, 3) int64
        Axis indices of each link's rotation mode in application order ("XYZ" -> 0, 1, 2).
    rotation_modes : tuple of str
        Blender rotation mode of each link.
    radius : (n, 2) float64, mm
        Capsule half-width (X_b) and half-thickness (Z_b).
    span : (n, 2) float64, mm
        Straight part of the capsule along Y_b, from the head.
    palm : (n,) bool
        Links whose surface is the palm (``palm = true`` in the file).
    radius_end : (n, 2) float64, mm
        The capsule's radii at the end of its span (``radius_end``; = ``radius`` for a straight
        capsule): the section tapers linearly along the span.
    ring_spacing : (n,) float64, mm
        Largest distance between the capsule's rings (the link's ``ring_spacing_mm``, default the
        surface's).
    arm : (n,) bool
        Links that are not the hand: the optional links (``optional = true``, the forearm), loaded
        only with ``forearm=True``. Their surface may leave the pictures; fit quality is the hand's.
    optional_dofs : tuple of str
        The DOFs of the file's optional links, loaded or not (``wrist.flex``, ``wrist.dev``): a
        pose file may name them for a rig loaded without them (they are then ignored).
    optional_links : tuple of str
        The file's optional link names (``("forearm",)``), loaded or not (see :attr:`arm`).
    dof_names : tuple of str
        Stable DOF names (``"index.mp.flex"``) in vector order.
    dof_link, dof_kind, dof_axis : (d,) int64
        Link, kind (0 rotation, 1 location) and axis (0..2) of each DOF.
    dof_sign : (d,) float64
        +1 or -1: the DOF rotates/moves along ``dof_sign * axis``.
    dof_min, dof_max : (d,) float64
        Limits in the DOF's unit (degrees or millimetres).
    surface : dict
        Mesh resolution (segments, cap_rings, ring_spacing_mm).
    source : str
        The file it came from.
    """

    name: str
    side: str
    hand_length_mm: float
    link_names: tuple
    parents: np.ndarray
    rest: np.ndarray
    rest_rel: np.ndarray
    lengths: np.ndarray
    euler_order: np.ndarray
    rotation_modes: tuple
    radius: np.ndarray
    span: np.ndarray
    palm: np.ndarray
    dof_names: tuple
    dof_link: np.ndarray
    dof_kind: np.ndarray
    dof_axis: np.ndarray
    dof_sign: np.ndarray
    dof_min: np.ndarray
    dof_max: np.ndarray
    surface: dict
    source: str
    radius_end: np.ndarray = None
    ring_spacing: np.ndarray = None
    arm: np.ndarray = None
    optional_dofs: tuple = ()
    optional_links: tuple = ()

    def __post_init__(self):
        n = len(self.link_names)
        defaults = (
            ("radius_end", self.radius),
            ("ring_spacing", np.full(n, float(self.surface.get("ring_spacing_mm", 8.0)))),
            ("arm", np.zeros(n, bool)),
        )
        for name, value in defaults:
            if getattr(self, name) is None:
                a = np.array(value)
                a.setflags(write=False)
                object.__setattr__(self, name, a)

    @property
    def has_forearm(self) -> bool:
        """Whether the rig was loaded with its optional arm links (``forearm=True``)."""
        return bool(self.arm.any())

    @property
    def hand_dofs(self) -> np.ndarray:
        """(d,) bool: the DOFs of the hand (the 31 of hand31), not those of the arm links."""
        return ~self.arm[self.dof_link]

    # -- names -------------------------------------------------------------------------------
    @property
    def n_links(self) -> int:
        return len(self.link_names)

    @property
    def n_dofs(self) -> int:
        return len(self.dof_names)

    @property
    def bone_names(self) -> tuple:
        """Blender bone names: link name plus the side suffix (``index.prox.R``)."""
        return tuple(f"{n}.{self.side}" for n in self.link_names)

    @property
    def dof_units(self) -> tuple:
        return tuple(UNITS[int(k)] for k in self.dof_kind)

    def dof_index(self, name: str) -> int:
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise PoseError(
                f"unknown DOF {name!r} for rig {self.name}; valid names: {', '.join(self.dof_names)}"
            ) from None

    def link_index(self, name: str) -> int:
        names = self.link_names
        bare = name[: -len(self.side) - 1] if name.endswith("." + self.side) else name
        if bare not in names:
            raise RigError(f"unknown link {name!r}; valid links: {', '.join(names)}")
        return names.index(bare)

    def dof_table(self) -> list:
        """``[{"name", "min", "max", "unit"}, ...]`` in vector order."""
        return [
            {"name": n, "min": float(lo), "max": float(hi), "unit": u}
            for n, lo, hi, u in zip(self.dof_names, self.dof_min, self.dof_max, self.dof_units)
        ]

    # -- poses -------------------------------------------------------------------------------
    def zero_pose(self) -> np.ndarray:
        """The rest pose (flat open hand at the origin): all DOFs 0."""
        return np.zeros(self.n_dofs)

    def pose_vector(self, dofs: dict) -> np.ndarray:
        """DOF mapping -> (d,) float64 vector; missing DOFs are 0.

        Raises :class:`PoseError` for unknown names, non-numbers, NaN, or values outside the limits.
        """
        q = self.zero_pose()
        for name, value in dofs.items():
            i = self.dof_index(name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise PoseError(f"DOF {name!r}: value {value!r} is not a number")
            if isinstance(value, int) and abs(value) > 1e15:  # (a float of it overflows or is absurd)
                raise PoseError(f"DOF {name!r}: an integer of {len(str(abs(value)))} digits is out of range")
            if not math.isfinite(value):
                raise PoseError(f"DOF {name!r}: value {value!r} is not finite")
            q[i] = float(value)
        self.check_limits(q)
        return q

    def pose_dict(self, q) -> dict:
        q = self._as_vector(q)
        return {n: float(v) for n, v in zip(self.dof_names, q)}

    def check_limits(self, q, tol: float = 1e-9) -> None:
        """Raise :class:`PoseError` naming the first DOF outside its limits (or NaN)."""
        q = self._as_vector(q)
        bad = ~np.isfinite(q) | (q < self.dof_min - tol) | (q > self.dof_max + tol)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise PoseError(
                f"DOF {self.dof_names[i]!r} = {q[i]:g} {self.dof_units[i]} is outside its range "
                f"[{self.dof_min[i]:g}, {self.dof_max[i]:g}]"
            )

    def clamp(self, q) -> np.ndarray:
        return np.clip(self._as_vector(q), self.dof_min, self.dof_max)

    def _as_vector(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (self.n_dofs,):
            raise PoseError(f"pose vector has shape {q.shape}; rig {self.name} needs ({self.n_dofs},)")
        return q


# ---------------------------------------------------------------------------------------------
# loading


def rig_path(name_or_path) -> Path:
    """Resolve ``"hand31"`` to ``rigs/hand31.toml``; a path is returned as it is."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists() or len(p.parts) > 1:
        return p
    return RIGS_DIR / f"{name_or_path}.toml"


def load_rig(
    name_or_path="hand31", side: str = "R", hand_length_mm: float | None = None, forearm: bool = False
) -> Rig:
    """Load a rig file.

    Parameters
    ----------
    name_or_path : str or Path
        A rig name in ``rigs/`` (``"hand31"``) or a path to a ``.toml`` file.
    side : {"R", "L"}
        The hand to build; "L" mirrors the file's right hand in x.
    hand_length_mm : float, optional
        Overrides the file's ``hand_length_mm``; every length and position scales with it.
    forearm : bool
        Also load the optional links (``optional = true``: hand31's forearm and its DOFs
        ``wrist.flex``, ``wrist.dev``, after the hand's). Without them the rig is the hand alone.
    """
    path = rig_path(name_or_path)
    if side not in ("R", "L"):
        raise RigError(f"side must be 'R' or 'L', not {side!r}")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        avail = ", ".join(sorted(p.stem for p in RIGS_DIR.glob("*.toml")))
        raise RigError(f"rig file {path} not found (rigs available: {avail})") from None
    except OSError as e:
        raise RigError(f"cannot read rig file {path}: {e.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RigError(f"{path}: not valid TOML: {e}") from None
    return parse_rig(data, side=side, hand_length_mm=hand_length_mm, source=str(path), forearm=forearm)


def parse_rig(data: dict, side="R", hand_length_mm=None, source="<dict>", forearm=False) -> Rig:
    """Build a :class:`Rig` from the parsed TOML mapping (see :func:`load_rig`)."""
    if not isinstance(forearm, bool):
        raise RigError(f"forearm must be True or False, not {forearm!r}")
    _unknown(data.keys(), _TOP_KEYS, source)
    meta = data.get("rig")
    if not isinstance(meta, dict):
        raise RigError(f"{source}: missing [rig] table")
    _unknown(meta.keys(), _RIG_KEYS, "[rig]")
    name = meta.get("name")
    if not isinstance(name, str) or not name:
        raise RigError("[rig].name: missing or not a string")
    if meta.get("side", "R") != "R":
        raise RigError("[rig].side: rig files describe a right hand ('R'); the left is mirrored")
    ref = _number(meta.get("reference_length_mm", 189.0), "[rig].reference_length_mm", positive=True)
    length = _number(meta.get("hand_length_mm", ref), "[rig].hand_length_mm", positive=True)
    if hand_length_mm is not None:
        length = _number(hand_length_mm, "hand_length_mm", positive=True)
        if not 50.0 <= length <= 400.0:
            raise RigError(f"hand_length_mm = {length:g} is outside the plausible range [50, 400] mm")
    scale = length / ref

    surf = data.get("surface", {})
    _unknown(surf.keys(), _SURFACE_KEYS, "[surface]")
    surface = {
        "segments": int(_number(surf.get("segments", 20), "[surface].segments", positive=True)),
        "cap_rings": int(_number(surf.get("cap_rings", 4), "[surface].cap_rings", positive=True)),
        "ring_spacing_mm": _number(
            surf.get("ring_spacing_mm", 8.0), "[surface].ring_spacing_mm", positive=True
        )
        * scale,
    }
    if surface["segments"] < 6:
        raise RigError("[surface].segments: at least 6")

    links = data.get("link")
    if not isinstance(links, list) or not links:
        raise RigError(f"{source}: no [[link]] entries")
    for k, lk in enumerate(links):
        if not isinstance(lk, dict) or not isinstance(lk.get("name"), str) or not lk["name"]:
            raise RigError(f"link #{k + 1}: missing 'name'")
        _unknown(lk.keys(), _LINK_KEYS, f"link {lk['name']!r}")
        if not isinstance(lk.get("optional", False), bool):
            raise RigError(f"link {lk['name']!r}.optional: expected true or false")
    optional_dofs = tuple(
        d.get("name")
        for lk in links
        if lk.get("optional", False) and isinstance(lk.get("dofs"), list)
        for d in lk["dofs"]
        if isinstance(d, dict) and isinstance(d.get("name"), str)
    )
    optional_links = tuple(lk["name"] for lk in links if lk.get("optional", False))
    if not forearm:
        links = [lk for lk in links if not lk.get("optional", False)]
    names = [lk["name"] for lk in links]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise RigError(f"duplicate link name {sorted(dup)[0]!r}")
    order = _toposort(links)
    links = [links[i] for i in order]
    names = [lk["name"] for lk in links]
    index = {n: i for i, n in enumerate(names)}

    n = len(links)
    parents = np.array([index[lk["parent"]] if "parent" in lk else -1 for lk in links], np.int64)
    rest = np.tile(np.eye(4), (n, 1, 1))
    lengths = np.zeros(n)
    radius = np.zeros((n, 2))
    radius_end = np.zeros((n, 2))
    ring_spacing = np.zeros(n)
    span = np.zeros((n, 2))
    euler_order = np.zeros((n, 3), np.int64)
    modes = []
    dirs, hints, heads = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3))
    dof_rows = []
    for i, lk in enumerate(links):
        where = f"link {lk['name']!r}"
        p = parents[i]
        lengths[i] = _number(lk.get("length"), f"{where}.length", positive=True) * length
        if "head" in lk:
            heads[i] = _vector(lk["head"], 3, f"{where}.head") * scale
        elif p >= 0:
            heads[i] = heads[p] + dirs[p] * lengths[p]
        else:
            raise RigError(f"{where}.head: the root link needs a head")
        if "direction" in lk:
            d = _vector(lk["direction"], 3, f"{where}.direction")
            if np.linalg.norm(d) < 1e-9:
                raise RigError(f"{where}.direction: zero vector")
            dirs[i] = d / np.linalg.norm(d)
        elif p >= 0:
            dirs[i] = dirs[p]
        else:
            raise RigError(f"{where}.direction: the root link needs a direction")
        if "z_hint" in lk:
            hints[i] = _vector(lk["z_hint"], 3, f"{where}.z_hint")
        elif p >= 0:
            hints[i] = hints[p]
        else:
            raise RigError(f"{where}.z_hint: the root link needs a z_hint")
        rest[i, :3, :3] = _frame(dirs[i], hints[i], where)
        rest[i, :3, 3] = heads[i]
        if "radius" not in lk:
            raise RigError(f"{where}.radius: missing ([half-width, half-thickness] mm)")
        radius[i] = _vector(lk["radius"], 2, f"{where}.radius") * scale
        if (radius[i] <= 0).any():
            raise RigError(f"{where}.radius: must be > 0")
        radius_end[i] = radius[i]
        if "radius_end" in lk:
            radius_end[i] = _vector(lk["radius_end"], 2, f"{where}.radius_end") * scale
            if (radius_end[i] <= 0).any():
                raise RigError(f"{where}.radius_end: must be > 0")
        ring_spacing[i] = surface["ring_spacing_mm"]
        if "ring_spacing_mm" in lk:
            ring_spacing[i] = (
                _number(lk["ring_spacing_mm"], f"{where}.ring_spacing_mm", positive=True) * scale
            )
        if "span" in lk:
            span[i] = _vector(lk["span"], 2, f"{where}.span") * scale
            if span[i, 1] < span[i, 0]:
                raise RigError(f"{where}.span: end {span[i, 1]:g} is before start {span[i, 0]:g}")
        else:
            span[i] = (0.0, lengths[i])
        if not isinstance(lk.get("palm", False), bool):
            raise RigError(f"{where}.palm: expected true or false")
        mode = lk.get("rotation_mode", "XYZ")
        if mode not in EULER_MODES:
            raise RigError(f"{where}.rotation_mode: {mode!r} is not one of {', '.join(EULER_MODES)}")
        modes.append(mode)
        euler_order[i] = ["XYZ".index(c) for c in mode]
        dofs = lk.get("dofs", [])
        if not isinstance(dofs, list):
            raise RigError(f"{where}.dofs: expected a list of tables")
        dof_rows += link_dofs(dofs, i, where)
    dnames = [r[0] for r in dof_rows]
    dup = {x for x in dnames if dnames.count(x) > 1}
    if dup:
        raise RigError(f"duplicate DOF name {sorted(dup)[0]!r}")

    dof_sign = np.array([r[4] for r in dof_rows])
    dof_kind = np.array([r[2] for r in dof_rows], np.int64)
    dof_axis = np.array([r[3] for r in dof_rows], np.int64)
    if side == "L":
        mirror = np.diag([-1.0, 1.0, 1.0, 1.0])
        rest = mirror @ rest @ mirror
        # Rotation about X is unchanged by the x mirror, about Y and Z it reverses;
        # a location along X reverses, along Y and Z it is unchanged.
        flip = np.where(dof_kind == KIND_ROTATION, dof_axis != 0, dof_axis == 0)
        dof_sign = np.where(flip, -dof_sign, dof_sign)

    rest_rel = np.empty_like(rest)
    for i in range(n):
        rest_rel[i] = rest[i] if parents[i] < 0 else np.linalg.inv(rest[parents[i]]) @ rest[i]

    arrays = dict(
        parents=parents,
        rest=rest,
        rest_rel=rest_rel,
        lengths=lengths,
        euler_order=euler_order,
        radius=radius,
        span=span,
        palm=np.array([bool(lk.get("palm", False)) for lk in links]),
        radius_end=radius_end,
        ring_spacing=ring_spacing,
        arm=np.array([bool(lk.get("optional", False)) for lk in links]),
        dof_link=np.array([r[1] for r in dof_rows], np.int64),
        dof_kind=dof_kind,
        dof_axis=dof_axis,
        dof_sign=dof_sign,
        dof_min=np.array([r[5] for r in dof_rows]),
        dof_max=np.array([r[6] for r in dof_rows]),
    )
    for a in arrays.values():
        a.setflags(write=False)
    return Rig(
        name=name,
        side=side,
        hand_length_mm=length,
        link_names=tuple(names),
        rotation_modes=tuple(modes),
        dof_names=tuple(dnames),
        optional_dofs=optional_dofs,
        optional_links=optional_links,
        surface=surface,
        source=source,
        **arrays,
    )
