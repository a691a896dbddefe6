"""Shaded renders of a triangle mesh: the colour images a peer method (an RGB hand detector) sees.

Where :mod:`engine.synth.raster` makes binary masks, this module makes RGB pictures of the same
mesh from the same cameras: z-buffered triangles, Lambert-shaded with smooth vertex normals, a
skin albedo with a low-frequency blotch texture, on a plain background with a soft gradient and
texture, anti-aliased by ``SUPERSAMPLE`` x ``SUPERSAMPLE`` samples per pixel.

Two passes, both numba kernels:

1. :func:`raster_ids`: per sample, the nearest front face (``-1`` for none), its camera depth and
   its perspective-correct barycentric weights. Sample ``(i, j)`` of pixel ``(r, c)`` sits at
   ``(c + (j + 0.5) / s - 0.5, r + (i + 0.5) / s - 0.5)`` in OpenCV pixel coordinates (pixel
   centres at integers, :mod:`engine.cameras.camera`); a sample is covered when it lies inside or
   on the edge of a projected front face (the rule of :mod:`engine.synth.raster`, so ``s = 1``
   gives its mask exactly). Depth is the camera z, interpolated as 1/z (perspective-correct);
   the nearer face wins, the first drawn on a tie. Back faces are culled as there.
2. the shading of every covered sample; the pixel is the mean of its samples (linear light,
   then the sRGB curve), and its alpha the share of covered samples.

Vertices are projected with distortion through :mod:`engine.cameras.projection`; edges are
straight between projected vertices. Units: mm; colours are linear RGB in 0..1 until the image,
which is (h, w, 3) uint8 sRGB, RGB order.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..cameras.projection import NEAR_MM, world_to_camera, world_to_pixel
from ..errors import HandHullError
from .raster import camera_centre, front_triangle, stack_cameras

#: Samples per pixel edge (3 x 3 = 9 per pixel: edges anti-aliased to about 1/9 of a pixel).
SUPERSAMPLE = 3
#: Skin tones (sRGB 0..1) a subject's albedo is drawn between (light to medium brown).
SKIN_LIGHT = (0.90, 0.72, 0.62)
SKIN_DARK = (0.58, 0.40, 0.30)
#: Background (sRGB 0..1): a plain blue-grey wall, lighter at the top.
BACKGROUND_TOP = (0.52, 0.56, 0.60)
BACKGROUND_BOTTOM = (0.36, 0.39, 0.43)
#: Lights in the camera frame (x right, y down, z forward), unit vectors towards the light: a key
#: light above-left of the camera and a weaker fill from the camera itself; plus ambient.
KEY_DIR_CAM = (-0.35, -0.55, -0.76)
KEY, FILL, AMBIENT = 0.70, 0.25, 0.18
#: Skin texture: relative albedo variation and its two wavelengths (mm).
SKIN_BLOTCH, SKIN_BLOTCH_MM, SKIN_FINE, SKIN_FINE_MM = 0.10, 14.0, 0.04, 2.5
#: Sensor noise added to the 8-bit image (standard deviation, in 8-bit levels).
NOISE_LEVELS = 1.5


@njit(cache=True)
def _raster_ids_one(verts, faces, intr, R, t, dist, near, h, w, s, depth, fid, bary):
    nv = verts.shape[0]
    uv = np.empty((nv, 2))
    zc = np.empty(nv)
    for i in range(nv):
        _, u, v = world_to_pixel(R, t, intr, dist, verts[i, 0], verts[i, 1], verts[i, 2], near)
        uv[i, 0] = u
        uv[i, 1] = v
        zc[i] = world_to_camera(R, t, verts[i, 0], verts[i, 1], verts[i, 2])[2]
    cx, cy, cz = camera_centre(R, t)
    hs = h * s
    ws = w * s
    for f in range(faces.shape[0]):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0, x1, y1, x2, y2, area = front_triangle(verts, uv, faces[f], cx, cy, cz)
        if area == 0.0:
            continue  # a back face, edge-on, or not projectable
        sg = 1.0 if area > 0 else -1.0
        inv_area = 1.0 / (sg * area)
        # sample index k sits at pixel coordinate (k + 0.5) / s - 0.5
        c0 = max(0, int(np.ceil((min(x0, min(x1, x2)) + 0.5) * s - 0.5)))
        c1 = min(ws - 1, int(np.floor((max(x0, max(x1, x2)) + 0.5) * s - 0.5)))
        r0 = max(0, int(np.ceil((min(y0, min(y1, y2)) + 0.5) * s - 0.5)))
        r1 = min(hs - 1, int(np.floor((max(y0, max(y1, y2)) + 0.5) * s - 0.5)))
        iz0 = 1.0 / zc[a]
        iz1 = 1.0 / zc[b]
        iz2 = 1.0 / zc[c]
        for r in range(r0, r1 + 1):
            py = (r + 0.5) / s - 0.5
            for col in range(c0, c1 + 1):
                px = (col + 0.5) / s - 0.5
                e0 = sg * ((x1 - x0) * (py - y0) - (y1 - y0) * (px - x0))
                e1 = sg * ((x2 - x1) * (py - y1) - (y2 - y1) * (px - x1))
                e2 = sg * ((x0 - x2) * (py - y2) - (y0 - y2) * (px - x2))
                if e0 >= 0.0 and e1 >= 0.0 and e2 >= 0.0:
                    la = e1 * inv_area  # screen-space weight of a (opposite edge b-c)
                    lb = e2 * inv_area
                    lc = e0 * inv_area
                    iz = la * iz0 + lb * iz1 + lc * iz2
                    z = 1.0 / iz
                    if z < depth[r, col]:
                        depth[r, col] = z
                        fid[r, col] = f
                        bary[r, col, 0] = la * iz0 * z
                        bary[r, col, 1] = lb * iz1 * z


def _check_mesh(vertices, faces):
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if verts.ndim != 2 or verts.shape[1] != 3 or not np.isfinite(verts).all():
        raise HandHullError("vertices must be a finite (v, 3) array")
    if (
        faces.ndim != 2
        or faces.shape[1] != 3
        or (faces.size and (faces.min() < 0 or faces.max() >= len(verts)))
    ):
        raise HandHullError(f"faces must be (f, 3) indices into the {len(verts)} vertices")
    return verts, faces


def raster_ids(vertices, faces, camera, supersample: int = SUPERSAMPLE):
    """The nearest front face of every sample of one camera (module doc, pass 1).

    Parameters
    ----------
    vertices : (v, 3) float64, world mm
    faces : (f, 3) int, outward-wound
    camera : Camera
    supersample : int >= 1, samples per pixel edge

    Returns
    -------
    depth : (h*s, w*s) float64, camera z in mm (inf where no face)
    fid : (h*s, w*s) int32, face index (-1 where no face)
    bary : (h*s, w*s, 3) float64, perspective-correct weights of the face's vertices (sum 1)
    """
    verts, faces = _check_mesh(vertices, faces)
    s = int(supersample)
    if s < 1:
        raise HandHullError(f"supersample must be an integer >= 1, got {supersample!r}")
    intr, R, t, dist, sizes = stack_cameras([camera])
    h, w = int(sizes[0, 0]), int(sizes[0, 1])
    depth = np.full((h * s, w * s), np.inf)
    fid = np.full((h * s, w * s), -1, np.int32)
    bary = np.zeros((h * s, w * s, 3))
    _raster_ids_one(verts, faces, intr[0], R[0], t[0], dist[0], NEAR_MM, h, w, s, depth, fid, bary)
    bary[..., 2] = np.where(fid >= 0, 1.0 - bary[..., 0] - bary[..., 1], 0.0)
    return depth, fid, bary


def vertex_normals(vertices, faces) -> np.ndarray:
    """Smooth unit normals (v, 3): the area-weighted sum of the faces around each vertex."""
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 x area
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


@njit(cache=True)
def _hash3(i, j, k, seed):
    h = (i * 73856093) ^ (j * 19349663) ^ (k * 83492791) ^ (seed * 2654435761)
    h = (h ^ (h >> 13)) * 1274126177
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) / float(0xFFFFFF)


@njit(cache=True)
def value_noise(x, y, z, seed):
    """Smooth value noise in -1..1 at (x, y, z) (lattice spacing 1; trilinear with smoothstep)."""
    i0 = int(math.floor(x))
    j0 = int(math.floor(y))
    k0 = int(math.floor(z))
    fx = x - i0
    fy = y - j0
    fz = z - k0
    ux = fx * fx * (3.0 - 2.0 * fx)
    uy = fy * fy * (3.0 - 2.0 * fy)
    uz = fz * fz * (3.0 - 2.0 * fz)
    acc = 0.0
    for di in range(2):
        wx = ux if di else 1.0 - ux
        for dj in range(2):
            wy = uy if dj else 1.0 - uy
            for dk in range(2):
                wz = uz if dk else 1.0 - uz
                acc += wx * wy * wz * _hash3(i0 + di, j0 + dj, k0 + dk, seed)
    return 2.0 * acc - 1.0


@njit(parallel=True, cache=True)
def _shade(verts, normals, faces, fid, bary, s, albedo, key_w, fill_w, tex, bg_top, bg_bot, seed, out, alpha):
    h, w = out.shape[0], out.shape[1]
    for r in prange(h):
        for c in range(w):
            acc0 = 0.0
            acc1 = 0.0
            acc2 = 0.0
            hit = 0
            gy = r / max(h - 1, 1)
            bgn = 1.0 + 0.04 * value_noise(c / 37.0, r / 37.0, 0.5, seed + 17)
            for i in range(s):
                for j in range(s):
                    rs = r * s + i
                    cs = c * s + j
                    f = fid[rs, cs]
                    if f < 0:
                        for k in range(3):
                            v = (bg_top[k] * (1.0 - gy) + bg_bot[k] * gy) * bgn
                            if k == 0:
                                acc0 += v
                            elif k == 1:
                                acc1 += v
                            else:
                                acc2 += v
                        continue
                    hit += 1
                    nx = 0.0
                    ny = 0.0
                    nz = 0.0
                    px = 0.0
                    py = 0.0
                    pz = 0.0
                    for m in range(3):
                        vi = faces[f, m]
                        b = bary[rs, cs, m]
                        nx += b * normals[vi, 0]
                        ny += b * normals[vi, 1]
                        nz += b * normals[vi, 2]
                        px += b * verts[vi, 0]
                        py += b * verts[vi, 1]
                        pz += b * verts[vi, 2]
                    nn = math.sqrt(nx * nx + ny * ny + nz * nz)
                    if nn > 0.0:
                        nx /= nn
                        ny /= nn
                        nz /= nn
                    dk = max(nx * key_w[0] + ny * key_w[1] + nz * key_w[2], 0.0)
                    df = max(nx * fill_w[0] + ny * fill_w[1] + nz * fill_w[2], 0.0)
                    light = tex[4] + tex[5] * dk + tex[6] * df
                    t1 = value_noise(px / tex[1], py / tex[1], pz / tex[1], seed)
                    t2 = value_noise(px / tex[3], py / tex[3], pz / tex[3], seed + 1)
                    var = 1.0 + tex[0] * t1 + tex[2] * t2
                    acc0 += albedo[0] * var * light
                    acc1 += albedo[1] * var * light
                    acc2 += albedo[2] * var * light
            n = s * s
            out[r, c, 0] = acc0 / n
            out[r, c, 1] = acc1 / n
            out[r, c, 2] = acc2 / n
            alpha[r, c] = hit / n


def srgb_to_linear(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    c = np.clip(np.asarray(c, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def skin_tone(rng) -> tuple:
    """A skin albedo (sRGB 0..1) between :data:`SKIN_LIGHT` and :data:`SKIN_DARK`, with a small
    per-channel tint, drawn from ``rng``."""
    a = rng.uniform(0.0, 1.0)
    base = (1 - a) * np.array(SKIN_LIGHT) + a * np.array(SKIN_DARK)
    return tuple(float(x) for x in np.clip(base * rng.uniform(0.96, 1.04, 3), 0, 1))


def render_shaded(
    vertices, faces, cameras, *, skin=SKIN_LIGHT, seed=0, supersample=SUPERSAMPLE, noise=NOISE_LEVELS
):
    """Shaded RGB images of a closed mesh, one per camera (module doc).

    Parameters
    ----------
    vertices : (v, 3) float64, world mm
    faces : (f, 3) int, outward-wound
    cameras : list of Camera
    skin : (3,) sRGB 0..1, the albedo (:func:`skin_tone` draws one)
    seed : int, the texture's and the sensor noise's seed
    supersample : int >= 1, samples per pixel edge
    noise : float >= 0, sensor noise in 8-bit levels

    Returns
    -------
    images : list of (h, w, 3) uint8, sRGB, RGB order
    alphas : list of (h, w) float64, the share of each pixel's samples covered by the mesh
    """
    verts, faces = _check_mesh(vertices, faces)
    skin = np.asarray(skin, np.float64)
    if skin.shape != (3,) or not np.all((skin >= 0) & (skin <= 1)):
        raise HandHullError(f"skin must be 3 sRGB values in 0..1, got {skin!r}")
    if not (np.isfinite(noise) and noise >= 0):
        raise HandHullError(f"noise must be >= 0 levels, got {noise!r}")
    normals = vertex_normals(verts, faces)
    albedo = srgb_to_linear(skin)
    tex = np.array([SKIN_BLOTCH, SKIN_BLOTCH_MM, SKIN_FINE, SKIN_FINE_MM, AMBIENT, KEY, FILL])
    bg_top, bg_bot = srgb_to_linear(BACKGROUND_TOP), srgb_to_linear(BACKGROUND_BOTTOM)
    key_c = np.array(KEY_DIR_CAM) / np.linalg.norm(KEY_DIR_CAM)
    rng = np.random.default_rng([int(seed), 77])
    images, alphas = [], []
    for cam in cameras:
        _, fid, bary = raster_ids(verts, faces, cam, supersample)
        key_w = np.ascontiguousarray(cam.R.T @ key_c)  # camera -> world direction
        fill_w = np.ascontiguousarray(cam.R.T @ np.array([0.0, 0.0, -1.0]))
        lin = np.zeros((cam.height, cam.width, 3))
        alpha = np.zeros((cam.height, cam.width))
        _shade(
            verts,
            normals,
            faces,
            fid,
            bary,
            int(supersample),
            albedo,
            key_w,
            fill_w,
            tex,
            bg_top,
            bg_bot,
            int(seed),
            lin,
            alpha,
        )
        img = 255.0 * linear_to_srgb(lin) + (rng.normal(0.0, noise, lin.shape) if noise else 0.0)
        images.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        alphas.append(alpha)
    return images, alphas
