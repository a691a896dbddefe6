"""What the LM fit works on, prepared once per fit: the model's arrays and the observations.

Owns the surface's local vertex normals and per-link parameter chains (cached per surface), the
silhouette pyramid (per camera and pyramid factor: the distance outside the mask on a crop around
the hand, and sampled contour points with outward normals) and the hull's surface points for the
hull-only mode. Units: mm (world = the cameras' frame), level pixels (pixel centres at integers,
OpenCV convention, masks indexed [row, col]).
"""

from __future__ import annotations

import weakref

import numpy as np
from numba import njit

from ...errors import HandHullError
from ...model.rig import Rig
from ..base import joint_sets
from . import config as C


def vertex_normals(surface) -> np.ndarray:
    """Unit outward normals (v, 3) of the surface in link-local frames (area-weighted faces)."""
    v = surface.local
    f = surface.faces
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n = np.zeros_like(v)
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def chains(rig: Rig, surface, with_scale: bool):
    """Parameter columns of every link: (n, 12) int64 padded with -1, and their counts (n,)."""
    desc = joint_sets(rig, surface).descendant
    root = [k for k in range(rig.n_dofs) if rig.dof_link[k] == 0]
    out = np.full((rig.n_links, 12), -1, np.int64)
    counts = np.zeros(rig.n_links, np.int64)
    for L in range(rig.n_links):
        cols = list(root) + [
            k for k in range(rig.n_dofs) if rig.dof_link[k] != 0 and desc[rig.dof_link[k], L]
        ]
        if with_scale:
            cols.append(rig.n_dofs)
        if len(cols) > 12:
            raise HandHullError(
                f"link {rig.link_names[L]!r} depends on {len(cols)} parameters; the LM "
                "kernels take at most 12 per link"
            )
        out[L, : len(cols)] = cols
        counts[L] = len(cols)
    return out, counts


_MODEL_CACHE = weakref.WeakKeyDictionary()


def model_arrays(rig: Rig, surface, with_scale: bool):
    """Local normals and parameter chains of (rig, surface), cached per surface object."""
    per = _MODEL_CACHE.setdefault(surface, {})
    key = (id(rig), with_scale)
    if key not in per:
        chain, nchain = chains(rig, surface, with_scale)
        per[key] = (np.ascontiguousarray(vertex_normals(surface)), chain, nchain)
    return per[key]


# ---------------------------------------------------------------------------------------------
# the observations: silhouette pyramids and the hull's surface


_GRADIENT_KERNELS = []


def _smoothed_gradient(img, ix, iy) -> np.ndarray:
    """(n, 2) float64: the x and y Sobel (3x3) of ``img`` blurred by a Gaussian of sigma 1 px,
    at the pixels (ix, iy) only (borders reflected as OpenCV's default). The contour normals need
    a few hundred of them, not the whole crop's."""
    import cv2

    r = 5  # the blur's 9 taps and the Sobel's 3 make an 11 x 11 kernel
    kernels = _GRADIENT_KERNELS[0] if _GRADIENT_KERNELS else None
    if kernels is None:  # the impulse responses: exactly OpenCV's kernels
        imp = np.zeros((4 * r + 1, 4 * r + 1), np.float32)
        imp[2 * r, 2 * r] = 1.0
        sm = cv2.GaussianBlur(imp, (0, 0), 1.0)
        kernels = tuple(
            cv2.Sobel(sm, cv2.CV_32F, dx, dy, ksize=3)[r : 3 * r + 1, r : 3 * r + 1].astype(np.float64)
            for dx, dy in ((1, 0), (0, 1))
        )
        _GRADIENT_KERNELS[:] = [kernels]  # one item, whole: a tracker's read-ahead thread prepares too
    out = np.empty((len(ix), 2))
    gradient_at(np.ascontiguousarray(img), ix, iy, kernels[0], kernels[1], out)
    return out


def _hand_box(m8) -> tuple:
    """(x, y, w, h) full-resolution box of a 0/1 mask's hand, ignoring speckle: the box of the
    mask at 1/4 resolution (area-averaged, half covered or more), grown by one coarse pixel. A
    lone pixel of noise far from the hand would otherwise stretch every crop to the image.
    Only the blocks inside the mask's plain bounding box are counted (none outside has a pixel)."""
    import cv2

    h, w = m8.shape
    f = 4
    plain = cv2.boundingRect(m8)
    if h < 2 * f or w < 2 * f or plain[2] == 0:
        return plain
    px, py, pw, ph = plain
    bx0, by0 = px // f, py // f  # the coarse blocks the plain box touches, within the 1/4 image
    bx1, by1 = min((px + pw + f - 1) // f, w // f), min((py + ph + f - 1) // f, h // f)
    if bx1 <= bx0 or by1 <= by0:
        return plain  # the hand lies in the strip beyond the last whole coarse pixel
    small = np.empty((by1 - by0, bx1 - bx0), np.uint8)
    block_mask(m8, by0 * f, bx0 * f, f, small)
    x, y, bw, bh = cv2.boundingRect(small)
    if bw == 0:
        return plain  # a hand smaller than a coarse pixel: the plain box
    x, y = x + bx0, y + by0
    x0, y0 = max((x - 1) * f, 0), max((y - 1) * f, 0)
    x1, y1 = min((x + bw + 1) * f, w), min((y + bh + 1) * f, h)
    return x0, y0, x1 - x0, y1 - y0


def prepare_silhouettes(masks, cameras, centre_mm, factors=C.PYRAMID, cache=None):
    """Per pyramid factor the arrays of :func:`~engine.solvers.lm.kernels_objective.silhouette_rows`.

    Parameters
    ----------
    masks : list of (h, w) bool
    cameras : list of Camera
    centre_mm : (3,) float64
        A point at the hand (the hull's centroid): sets each camera's mm per pixel.
    cache : dict, optional
        Levels prepared before for the same masks and cameras (a frame's other fits): a level of
        the same factor and centre is taken from it, and every level prepared here is added to it.
    """
    import cv2

    centre_mm = np.asarray(centre_mm, np.float64)
    key = centre_mm.tobytes()
    cache = {} if cache is None else cache
    levels = {}
    todo = []
    for f in factors:
        if (f, key) in cache:
            levels[f] = cache[(f, key)]
        else:
            todo.append(f)
    if not todo:
        return levels
    full = cache.get("boxes")  # per camera: the mask as 0/1 and its bounding box at full resolution
    if full is None:
        full = []
        for m in masks:
            m = np.ascontiguousarray(m)
            m8 = m.view(np.uint8) if m.dtype == np.bool_ else (m > 0).astype(np.uint8)  # 0/1, no copy
            full.append((m8, _hand_box(m8)))
        cache["boxes"] = full
    depth = [max(float(cam.to_camera(centre_mm[None])[0, 2]), 1.0) for cam in cameras]
    for f in todo:
        fields, offs, sizes, orgs, pts, nrms, coff, mmpp, isz = [], [], [], [], [], [], [0], [], []
        total = 0
        n_keep = C.CONTOUR_POINTS.get(f, C.CONTOUR_POINTS_OTHER)
        for (m8, (bx, by, bw, bh)), cam, z in zip(full, cameras, depth):
            # the level's crop: the box and a margin, at whole level pixels
            lh, lw = cam.height // f, cam.width // f
            y0 = max(by // f - C.CROP_MARGIN_PX, 0)
            y1 = min((by + bh + f - 1) // f + C.CROP_MARGIN_PX, lh)
            x0 = max(bx // f - C.CROP_MARGIN_PX, 0)
            x1 = min((bx + bw + f - 1) // f + C.CROP_MARGIN_PX, lw)
            # a level pixel is hand when half its f x f pixels or more are (OpenCV's area average
            # of the 0/255 mask, >= 128)
            crop = np.empty((max(y1 - y0, 0), max(x1 - x0, 0)), np.uint8)
            if f == 1:
                crop[:] = m8[y0:y1, x0:x1]
            elif crop.size:
                block_mask(m8, y0 * f, x0 * f, f, crop)
            if bw == 0 or not crop.size or not cv2.countNonZero(crop):
                raise HandHullError(
                    f"camera {cam.name!r}: its mask shows no hand at 1/{f} resolution; "
                    "every camera must see the hand"
                )
            fg_shape = (lh, lw)
            # distance of every background pixel to the hand (0 on it), level px
            dt = cv2.distanceTransform(cv2.compare(crop, 0, cv2.CMP_EQ), cv2.DIST_L2, cv2.DIST_MASK_5)
            fields.append(dt.ravel())
            offs.append(total)
            total += dt.size
            sizes.append(dt.shape)
            orgs.append((x0, y0))
            contours, _ = cv2.findContours(crop, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
            cs = [c.reshape(-1, 2) for c in contours if len(c) >= C.MIN_CONTOUR_PX]
            p = np.zeros((0, 2))
            if cs:
                p = np.concatenate(cs).astype(np.float64)
                # the image border cuts the silhouette there: not an outline of the hand
                gxp, gyp = p[:, 0] + x0, p[:, 1] + y0
                p = p[(gxp > 0) & (gyp > 0) & (gxp < fg_shape[1] - 1) & (gyp < fg_shape[0] - 1)]
            if len(p):
                if len(p) > n_keep > 1:  # n_keep evenly spaced: np.linspace's own arithmetic, whose
                    keep = np.arange(n_keep, dtype=np.float64)  # steps exceed 1 (no repeat to drop)
                    keep *= (len(p) - 1.0) / (n_keep - 1)
                    keep[-1] = len(p) - 1
                    p = p[keep.astype(np.int64)]
                elif n_keep < 1:
                    p = p[:0]
                elif n_keep == 1:
                    p = p[:1]
                n = -_smoothed_gradient(crop, p[:, 0].astype(np.int64), p[:, 1].astype(np.int64))
                nn = np.sqrt(n[:, 0] * n[:, 0] + n[:, 1] * n[:, 1])
                good = nn > 1e-6
                p, n = p[good], n[good] / nn[good, None]
                p = p + 0.5 * n + np.array([x0, y0], np.float64)  # onto the fg/bg boundary
            else:
                p, n = np.zeros((0, 2)), np.zeros((0, 2))
            pts.append(p)
            nrms.append(n)
            coff.append(coff[-1] + len(p))
            isz.append(fg_shape)
            mmpp.append(z * f / cam.K[0, 0])
        levels[f] = cache[(f, key)] = {
            "fields": np.ascontiguousarray(np.concatenate(fields), np.float32),
            "f_off": np.array(offs, np.int64),
            "f_size": np.array(sizes, np.int64),
            "f_org": np.array(orgs, np.float64),
            "cpts": np.ascontiguousarray(np.concatenate(pts), np.float64),
            "cnrm": np.ascontiguousarray(np.concatenate(nrms), np.float64),
            "c_off": np.array(coff, np.int64),
            "mm_per_px": np.array(mmpp, np.float64),
            "inv_f": 1.0 / f,
            "img_size": np.array(isz, np.int64),
        }
    return {f: levels[f] for f in factors}


def prepare_ahead(masks, cameras, hull, factors, cache=None) -> dict:
    """The silhouette pyramid of a frame, prepared before its fit (the tracker's read-ahead
    thread, beside the fit of the frame before): ``cache`` (a new dict by default) filled with the
    levels ``factors`` exactly as :class:`~engine.solvers.lm.fit.LMFit`'s set-up prepares them
    (the masks checked as it checks them, the hull's voxel centroid as the centre), so that the
    fit given it as ``prepared`` takes them from it. Masks the fit would refuse (no hand in a
    camera, the wrong size) leave the cache as it was: the fit then raises its own error."""
    from ...capture.masks import check_masks
    from .setup import hull_extent

    cache = {} if cache is None else cache
    try:
        checked = check_masks(masks, cameras)
        part = {}  # filled here, merged whole: a refused mask leaves no half-prepared level
        prepare_silhouettes(checked, cameras, hull_extent(hull)[0], tuple(factors), cache=part)
    except HandHullError:
        return cache
    cache.update(part)
    return cache


def hull_surface_points(hull, max_points=C.HULL_POINTS) -> np.ndarray:
    """Centres (k, 3) mm of the hull's surface voxels (an empty 6-neighbour), evenly subsampled."""
    g0, occ = hull.occupancy_grid()
    occ = occ.astype(bool)
    inner = occ.copy()
    inner[1:] &= occ[:-1]
    inner[:-1] &= occ[1:]
    inner[:, 1:] &= occ[:, :-1]
    inner[:, :-1] &= occ[:, 1:]
    inner[:, :, 1:] &= occ[:, :, :-1]
    inner[:, :, :-1] &= occ[:, :, 1:]
    ijk = np.argwhere(occ & ~inner)
    if len(ijk) > max_points:
        ijk = ijk[np.linspace(0, len(ijk) - 1, max_points).astype(np.int64)]
    return np.ascontiguousarray(g0 + (ijk + 0.5) * hull.voxel_size_mm)


@njit(cache=True, nogil=True)
def gradient_at(img, ix, iy, kx, ky, out):
    """``out[n] = (sum kx * img, sum ky * img)`` over the (2r+1)^2 window at (ix[n], iy[n]), the
    window's pixel at offset (dy, dx) being ``img[iy - dy, ix - dx]`` (a convolution), borders
    reflected as OpenCV's BORDER_REFLECT_101."""
    h, w = img.shape
    r = kx.shape[0] // 2
    for n in range(ix.shape[0]):
        gx = 0.0
        gy = 0.0
        for a in range(2 * r + 1):
            y = iy[n] - (a - r)
            y = -y if y < 0 else y
            y = 2 * (h - 1) - y if y > h - 1 else y
            for b in range(2 * r + 1):
                x = ix[n] - (b - r)
                x = -x if x < 0 else x
                x = 2 * (w - 1) - x if x > w - 1 else x
                v = float(img[y, x])
                gx += kx[a, b] * v
                gy += ky[a, b] * v
        out[n, 0] = gx
        out[n, 1] = gy


@njit(cache=True, nogil=True)
def block_mask(m8, y0, x0, f, out):
    """``out[i, j]`` = 1 where half or more of the f x f pixels of the 0/1 mask ``m8`` at
    (y0 + f i, x0 + f j) are set, else 0: OpenCV's area-averaged downsampling of the 0/255 mask
    thresholded at 128 (its integer rounding puts exactly half at 128), on the blocks of ``out``
    only. The block rows must lie inside ``m8``."""
    bh, bw = out.shape
    acc = np.zeros(bw, np.int64)
    need = f * f
    for i in range(bh):
        for j in range(bw):
            acc[j] = 0
        for y in range(y0 + i * f, y0 + i * f + f):
            for j in range(bw):
                s = 0
                xb = x0 + j * f
                for x in range(xb, xb + f):
                    s += m8[y, x]
                acc[j] += s
        for j in range(bw):
            out[i, j] = 1 if 2 * acc[j] >= need else 0
