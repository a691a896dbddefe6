"""A person's hand shape as bounded scale factors of a rig file, and the rig it makes.

Owns :class:`HandShape` (the factors), their parameter layout and bounds (:data:`BOUNDS`), the
rig file it writes (:func:`write_rig`, atomic; ``load_rig`` reads it back and ``--rig PATH`` uses
it everywhere) and the reshaped surface of a fixed topology (:func:`reshaped_surface`: the shape
fit's numerical derivatives need the same vertices at every shape). Units: mm; the rig frame of
``rigs/hand31.toml``.

The factors multiply the base rig file's values at the shape's ``hand_length_mm``:

* ``length[link]`` (the 19 links of the digits: each digit's metacarpal and phalanges): the link's
  ``length`` and ``span`` (the joints of its children move with it);
* ``thickness[group]`` (``thumb`` ... ``little``: every link of that digit; ``palm``: the root
  link): both capsule radii;
* ``thickness[link]`` (a link of a digit): both radii of that link alone, on top of its digit's
  factor (the effective thickness of one segment: a blended, fleshy hand is not one capsule radius
  per digit, its knuckles and the palm's metacarpals are thicker than the shafts);
* ``palm_width``: the root's half-width and the x of the digits' bases on the palm.

The forearm (an optional link) is written unchanged and stays optional. These are the ways
:mod:`engine.synth.subjects` makes hands that are not the rig; the bounds are its documented
ranges a little wider.
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import HandHullError, RigError
from ..model.rig import Rig, parse_rig, rig_path
from ..model.surface import DIGITS, Surface, _keypoints

#: Bounds of the factors: segments +-10 %, thickness +-15 %, palm width +-8 % (the generated
#: subjects' documented ranges), each a little wider; a link's own thickness factor (on top of its
#: digit's) +-12 %.
BOUNDS = {
    "length": (0.85, 1.15),
    "thickness": (0.80, 1.20),
    "palm_width": (0.88, 1.12),
    "link_thickness": (0.88, 1.12),
}
THICKNESS_GROUPS = (*DIGITS, "palm")


def base_data(base="hand31") -> dict:
    """The parsed TOML of a base rig file (a name in ``rigs/`` or a path)."""
    path = rig_path(base)
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise RigError(f"rig file {path} not found") from None
    except tomllib.TOMLDecodeError as e:
        raise RigError(f"{path}: not valid TOML: {e}") from None


def digit_links(data: dict) -> tuple:
    """Names of the links of the digits (not the root, not optional links), in file order."""
    return tuple(
        lk["name"]
        for lk in data["link"]
        if "parent" in lk and not lk.get("optional", False) and lk["name"].split(".")[0] in DIGITS
    )


@dataclass(frozen=True)
class HandShape:
    """A hand shape (module doc): factors of the base rig at ``hand_length_mm``.

    Attributes
    ----------
    hand_length_mm : float
        The rig's ``hand_length_mm`` the factors apply to (the base file's positions and fractions
        scale with it).
    length : dict link name -> float ; thickness : dict group -> float ; palm_width : float
        Factors (1.0: the base rig); links or groups not named are 1.0.
    base : str
        The base rig file (name in ``rigs/`` or path).
    """

    hand_length_mm: float
    length: dict = field(default_factory=dict)
    thickness: dict = field(default_factory=dict)
    palm_width: float = 1.0
    base: str = "hand31"

    # -- parameter vector ---------------------------------------------------------------------
    @staticmethod
    def names(base="hand31") -> tuple:
        """Parameter names in vector order: ``length.<link>``, ``thickness.<group>``,
        ``palm_width``, then ``thickness.<link>`` (each link's own factor)."""
        links = digit_links(base_data(base))
        return (
            *(f"length.{n}" for n in links),
            *(f"thickness.{g}" for g in THICKNESS_GROUPS),
            "palm_width",
            *(f"thickness.{n}" for n in links),
        )

    @staticmethod
    def kinds(base="hand31") -> tuple:
        """The kind of every parameter (a key of :data:`BOUNDS`), in vector order."""
        out = []
        for n in HandShape.names(base):
            kind, _, key = n.partition(".")
            out.append("link_thickness" if kind == "thickness" and "." in key else kind)
        return tuple(out)

    @staticmethod
    def bounds(base="hand31") -> tuple:
        """(lo (p,), hi (p,)) of the parameter vector."""
        kinds = HandShape.kinds(base)
        lo = np.array([BOUNDS[k][0] for k in kinds])
        hi = np.array([BOUNDS[k][1] for k in kinds])
        return lo, hi

    def vector(self) -> np.ndarray:
        out = []
        for n in self.names(self.base):
            kind, _, key = n.partition(".")
            if kind == "length":
                out.append(self.length.get(key, 1.0))
            elif kind == "thickness":
                out.append(self.thickness.get(key, 1.0))
            else:
                out.append(self.palm_width)
        return np.array(out, dtype=np.float64)

    @classmethod
    def from_vector(cls, x, hand_length_mm: float, base="hand31") -> HandShape:
        names = cls.names(base)
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (len(names),) or not np.isfinite(x).all():
            raise HandHullError(f"a shape vector has {len(names)} finite factors, got shape {x.shape}")
        length = {n[7:]: float(v) for n, v in zip(names, x) if n.startswith("length.")}
        thick = {n[10:]: float(v) for n, v in zip(names, x) if n.startswith("thickness.")}
        palm = float(x[names.index("palm_width")])
        return cls(float(hand_length_mm), length, thick, palm, base)

    def link_thickness(self, link: str) -> float:
        """The factor of both radii of ``link``: its digit's (or the palm's, for the root) times its
        own."""
        group = link.split(".")[0] if link.split(".")[0] in DIGITS else "palm"
        own = self.thickness.get(link, 1.0) if link != group else 1.0
        return float(self.thickness.get(group, 1.0)) * float(own)

    def check(self) -> None:
        """Raise :class:`HandHullError` for an unknown link or group, or a factor out of bounds."""
        data = base_data(self.base)
        links = set(digit_links(data))
        if not (math.isfinite(self.hand_length_mm) and 50.0 <= self.hand_length_mm <= 400.0):
            raise HandHullError(f"hand_length_mm = {self.hand_length_mm!r}: use 50-400 mm")
        for kind, table, valid in (
            ("length", self.length, links),
            ("thickness", self.thickness, set(THICKNESS_GROUPS) | links),
        ):
            for k, v in table.items():
                if k not in valid:
                    raise HandHullError(f"{kind} factor of unknown {k!r}; valid: {', '.join(sorted(valid))}")
                lo, hi = BOUNDS["link_thickness" if kind == "thickness" and k in links else kind]
                if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                    raise HandHullError(f"{kind}[{k!r}] = {v!r} is outside [{lo}, {hi}]")
        lo, hi = BOUNDS["palm_width"]
        if not (math.isfinite(self.palm_width) and lo <= self.palm_width <= hi):
            raise HandHullError(f"palm_width = {self.palm_width!r} is outside [{lo}, {hi}]")

    # -- the rig ------------------------------------------------------------------------------
    def rig_data(self, name="hand31_shape") -> dict:
        """The rig file's mapping (as ``tomllib`` reads it) with the factors applied."""
        data = base_data(self.base)
        data["rig"]["name"] = name
        data["rig"]["hand_length_mm"] = float(self.hand_length_mm)
        for lk in data["link"]:
            if lk.get("optional", False):
                continue
            n = lk["name"]
            if "parent" not in lk:  # the root: the palm's width and thickness
                g = float(self.thickness.get("palm", 1.0))
                rx, rz = (float(r) for r in lk["radius"])
                lk["radius"] = [rx * self.palm_width * g, rz * g]
                continue
            f = float(self.length.get(n, 1.0))
            lk["length"] = float(lk["length"]) * f
            if "span" in lk:
                lk["span"] = [float(s) * f for s in lk["span"]]
            g = self.link_thickness(n)
            lk["radius"] = [float(r) * g for r in lk["radius"]]
            if "head" in lk:  # a digit's base on the palm
                h = [float(v) for v in lk["head"]]
                lk["head"] = [h[0] * self.palm_width, h[1], h[2]]
        return data

    def rig(self, side="R", forearm=False, name="hand31_shape") -> Rig:
        """The reshaped :class:`Rig` (as ``load_rig`` of the written file gives it)."""
        return parse_rig(self.rig_data(name), side=side, source=f"<shape {name}>", forearm=forearm)


def reshaped_surface(ref_rig: Rig, ref_surface: Surface, rig: Rig) -> Surface:
    """The reference surface's vertices moved onto ``rig``'s capsules (same vertices and faces).

    Per link: x and z scale with the radii, y maps the reference span onto the new one and each
    round cap scales with its smaller radius. A capsule whose two radii scale alike (every factor
    of :class:`HandShape`) maps exactly onto the new capsule, so the surface is the new rig's,
    with the reference's ring layout. Keypoints are the new rig's.
    """
    if rig.link_names != ref_rig.link_names:
        raise HandHullError("reshaped_surface: the rigs have different links")
    v = np.array(ref_surface.local, dtype=np.float64)
    L = ref_surface.link
    r0, r1 = ref_rig.radius[L], rig.radius[L]
    a0, b0 = ref_rig.span[L, 0], ref_rig.span[L, 1]
    a1, b1 = rig.span[L, 0], rig.span[L, 1]
    c0, c1 = r0.min(axis=1), r1.min(axis=1)
    y = v[:, 1]
    t = np.where(b0 > a0, (y - a0) / np.where(b0 > a0, b0 - a0, 1.0), 0.0)
    y_new = np.where(
        y < a0, a1 + (y - a0) * c1 / c0, np.where(y > b0, b1 + (y - b0) * c1 / c0, a1 + t * (b1 - a1))
    )
    out = np.column_stack([v[:, 0] * r1[:, 0] / r0[:, 0], y_new, v[:, 2] * r1[:, 1] / r0[:, 1]])
    arm = np.asarray(ref_rig.arm)[L]
    out[arm] = v[arm]  # the forearm is not reshaped
    kp_local, kp_link, kp_names = _keypoints(rig)
    for a in (out, kp_local, kp_link):
        a.setflags(write=False)
    return Surface(out, ref_surface.faces, ref_surface.link, kp_local, kp_link, kp_names)


# -- the rig file --------------------------------------------------------------------------------


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(float(v)):
            raise HandHullError(f"cannot write a non-finite number ({v!r}) to a rig file")
        return repr(float(v))
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    if isinstance(v, (list, tuple)):
        if v and all(isinstance(x, dict) for x in v):
            return "[\n" + "".join(f"  {_value(x)},\n" for x in v) + "]"
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise HandHullError(f"cannot write {type(v).__name__} to a rig file")


def rig_toml(data: dict, comment: str = "") -> str:
    """A rig mapping (``[rig]``, ``[surface]``, ``[[link]]``) as TOML text; floats round-trip."""
    lines = [f"# {c}".rstrip() for c in comment.splitlines()] + ([""] if comment else [])
    for table in ("rig", "surface"):
        if table in data:
            lines.append(f"[{table}]")
            lines += [f"{k} = {_value(v)}" for k, v in data[table].items()]
            lines.append("")
    for lk in data["link"]:
        lines.append("[[link]]")
        lines += [f"{k} = {_value(v)}" for k, v in lk.items()]
        lines.append("")
    return "\n".join(lines)


def write_rig(shape: HandShape, path, name=None, comment="", overwrite=False) -> Path:
    """Write ``shape`` as a rig file at ``path`` atomically (a temporary file in the same folder,
    renamed); refuses an existing file unless ``overwrite``. Returns the path.

    The rig's name is ``name`` (default the file's stem). ``load_rig(path)`` gives the rig of
    :meth:`HandShape.rig`.
    """
    path = Path(path)
    if path.suffix != ".toml":
        raise HandHullError(f"the rig file must end in .toml: {path}")
    if path.exists() and not overwrite:
        raise HandHullError(f"{path} exists (give --force to replace it)")
    if path.is_dir():
        raise HandHullError(f"{path} is a folder")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise HandHullError(f"folder {folder} not found")
    shape.check()
    text = rig_toml(shape.rig_data(name or path.stem), comment)
    parse_rig(tomllib.loads(text), source=str(path), forearm=True)  # it loads, or nothing is written
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise HandHullError(f"cannot write in {folder}: {e.strerror}") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        raise HandHullError(f"cannot write {path}: {e.strerror}") from None
    return path
