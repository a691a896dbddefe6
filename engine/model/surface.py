"""The surface hand model: a closed triangle mesh generated from a rig, rigidly bound to links.

Every link carries one closed capsule with an elliptic cross-section (see ``rigs/hand31.toml``);
every vertex belongs to exactly one link, as in the paper. Vertices are stored in their link's
rest frame (mm), so posing is one rigid transform per vertex: ``v = M[link] @ v_local``.
Faces wind counter-clockwise seen from outside (outward normals). Keypoints: the 21 points of
the field's MPJPE metric (wrist + 4 per digit), also in link frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .rig import Rig

DIGITS = ("thumb", "index", "middle", "ring", "little")


@dataclass(frozen=True, eq=False)
class Surface:
    """A rig's surface mesh.

    Attributes
    ----------
    local : (v, 3) float64, mm
        Vertex positions in their link's rest frame.
    faces : (f, 3) int32
        Triangles, counter-clockwise seen from outside.
    link : (v,) int32
        The link every vertex is bound to.
    keypoint_local : (21, 3) float64, mm ; keypoint_link : (21,) int32 ; keypoint_names : tuple
        Wrist, then per digit (thumb..little) its 4 joints/tip from proximal to tip.
    """

    local: np.ndarray
    faces: np.ndarray
    link: np.ndarray
    keypoint_local: np.ndarray
    keypoint_link: np.ndarray
    keypoint_names: tuple

    @property
    def n_vertices(self) -> int:
        return self.local.shape[0]


def hand_vertices(rig: Rig, surface: Surface) -> np.ndarray:
    """(v,) bool: the vertices of the hand, not of the arm links (the forearm, ``rig.arm``). Fit
    quality is measured on these: the forearm leaves the pictures and the hull is cut there."""
    return ~np.asarray(rig.arm)[surface.link]


def hand_only(rig: Rig, surface: Surface) -> Surface:
    """The surface without the arm links' vertices (the surface itself when it has none); its faces
    are those between hand vertices, renumbered."""
    keep = hand_vertices(rig, surface)
    if keep.all():
        return surface
    new = np.cumsum(keep) - 1
    faces = surface.faces[keep[surface.faces].all(axis=1)]
    out = Surface(
        surface.local[keep],
        new[faces].astype(np.int32),
        surface.link[keep],
        surface.keypoint_local,
        surface.keypoint_link,
        surface.keypoint_names,
    )
    return out


def capsule(
    rx: float,
    rz: float,
    y0: float,
    y1: float,
    segments: int,
    cap_rings: int,
    spacing: float,
    rx_end: float | None = None,
    rz_end: float | None = None,
):
    """Closed capsule along +Y with elliptic section (rx along X, rz along Z).

    The straight part spans ``y0..y1``; each round cap adds ``min(rx, rz)`` beyond it. With
    ``rx_end`` / ``rz_end`` the section tapers linearly from (rx, rz) at ``y0`` to (rx_end, rz_end)
    at ``y1``, and the far cap takes the end's radii. Returns vertices (v, 3) and outward-wound
    faces (f, 3).
    """
    rx1 = rx if rx_end is None else rx_end
    rz1 = rz if rz_end is None else rz_end
    c = min(rx, rz)
    c1 = min(rx1, rz1)
    rings = []  # (y, scale x, scale z)
    for k in range(1, cap_rings + 1):
        phi = k * (math.pi / 2) / cap_rings
        rings.append((y0 - c * math.cos(phi), rx * math.sin(phi), rz * math.sin(phi)))
    nseg = max(1, math.ceil((y1 - y0) / spacing - 1e-9)) if y1 > y0 else 0
    for j in range(1, nseg + 1):
        a = j / nseg
        rings.append((y0 + (y1 - y0) * j / nseg, rx + a * (rx1 - rx), rz + a * (rz1 - rz)))
    for k in range(cap_rings - 1, 0, -1):
        phi = k * (math.pi / 2) / cap_rings
        rings.append((y1 + c1 * math.cos(phi), rx1 * math.sin(phi), rz1 * math.sin(phi)))
    theta = 2 * math.pi * np.arange(segments) / segments
    ct, st = np.cos(theta), np.sin(theta)
    verts = [np.array([[0.0, y0 - c, 0.0]])]
    for y, sx, sz in rings:
        verts.append(np.column_stack([sx * ct, np.full(segments, y), sz * st]))
    verts.append(np.array([[0.0, y1 + c1, 0.0]]))
    verts = np.concatenate(verts)
    nr = len(rings)
    top = 1 + nr * segments
    faces = []
    j = np.arange(segments)
    jn = (j + 1) % segments
    # Seen from outside, a ring point advances with theta from +X to +Z; with the Y axis
    # running along the capsule, (d/dtheta) x (d/dy) points inwards, so wind y-first.
    faces.append(np.column_stack([np.zeros(segments, int), 1 + j, 1 + jn]))
    for r in range(nr - 1):
        a = 1 + r * segments
        b = a + segments
        faces.append(np.column_stack([a + j, b + j, a + jn]))
        faces.append(np.column_stack([a + jn, b + j, b + jn]))
    last = 1 + (nr - 1) * segments
    faces.append(np.column_stack([last + j, np.full(segments, top), last + jn]))
    return verts, np.concatenate(faces).astype(np.int32)


def build_surface(rig: Rig) -> Surface:
    """Generate the rig's closed surface mesh (one capsule per link, tapered where the rig says so)
    and its keypoints. The arm links (``rig.arm``, the forearm) come last, as in the rig."""
    res = rig.surface
    locals_, faces, links = [], [], []
    offset = 0
    for i in range(rig.n_links):
        rx, rz = rig.radius[i]
        y0, y1 = rig.span[i]
        taper = {}
        if (rig.radius_end[i] != rig.radius[i]).any():
            taper = dict(rx_end=float(rig.radius_end[i, 0]), rz_end=float(rig.radius_end[i, 1]))
        v, f = capsule(rx, rz, y0, y1, res["segments"], res["cap_rings"], float(rig.ring_spacing[i]), **taper)
        locals_.append(v)
        faces.append(f + offset)
        links.append(np.full(len(v), i, np.int32))
        offset += len(v)
    local = np.concatenate(locals_)
    faces = np.concatenate(faces).astype(np.int32)
    if rig.side == "L":
        # Link frames of the left hand are mirror images: mirror local x and keep faces outward.
        local = local * np.array([-1.0, 1.0, 1.0])
        faces = faces[:, ::-1].copy()
    kp_local, kp_link, kp_names = _keypoints(rig)
    for a in (local, faces, kp_local, kp_link):
        a.setflags(write=False)
    link = np.concatenate(links)
    link.setflags(write=False)
    return Surface(local, faces, link, kp_local, kp_link, kp_names)


def _keypoints(rig: Rig):
    """Wrist (root head) and per digit: the heads of its 3 distal links plus the fingertip."""
    names, local, link = ["wrist"], [np.zeros(3)], [0]
    for d in DIGITS:
        chain = [i for i, n in enumerate(rig.link_names) if n.split(".")[0] == d]
        if not chain:
            continue
        # the digit's last three links (prox, [mid], dist) and the metacarpal's head for the thumb
        joints = chain[-3:] if len(chain) >= 4 else chain
        for i in joints:
            names.append(f"{rig.link_names[i]}.head")
            local.append(np.zeros(3))
            link.append(i)
        tip = chain[-1]
        names.append(f"{d}.tip")
        local.append(np.array([0.0, rig.span[tip, 1] + min(rig.radius[tip]), 0.0]))
        link.append(tip)
    return np.array(local), np.array(link, np.int32), tuple(names)


def pose_points(frames: np.ndarray, local: np.ndarray, link: np.ndarray) -> np.ndarray:
    """Rigidly transform link-local points: (n, 4, 4) frames, (v, 3) local, (v,) link -> (v, 3)."""
    r = frames[link, :3, :3]
    t = frames[link, :3, 3]
    return np.einsum("vij,vj->vi", r, local) + t


def posed_vertices(surface: Surface, frames: np.ndarray) -> np.ndarray:
    """World vertex positions (v, 3) mm for posed link frames (n, 4, 4) mm."""
    return pose_points(frames, surface.local, surface.link)


def posed_keypoints(surface: Surface, frames: np.ndarray) -> np.ndarray:
    """World positions (21, 3) mm of the keypoints."""
    return pose_points(frames, surface.keypoint_local, surface.keypoint_link)


def write_obj(path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a Wavefront OBJ (vertices in mm, 1-based faces), atomically (:mod:`engine.io.atomic`)."""
    from ..io.atomic import atomic_file

    lines = ["# HandHull posed surface, world millimetres\n"]
    lines += [f"v {v[0]:.6f} {v[1]:.6f} {v[2]:.6f}\n" for v in vertices]
    lines += [f"f {f[0]} {f[1]} {f[2]}\n" for f in faces + 1]
    with atomic_file(path) as tmp, open(tmp, "w", encoding="utf-8") as fh:
        fh.write("".join(lines))
