"""Silhouette masks on disk: ``<folder>/<camera name>.png``, 255 = hand, 0 = background.

The engine writes masks as one-bit PNGs (:func:`encode_mask`, :data:`MASK_PNG_PARAMS`), which any
PNG reader returns as 8-bit 0/255; it reads any 8-bit or 16-bit PNG (below). Its own one-bit PNGs
are decoded by :func:`engine.capture.png1.decode_bilevel` (the same 0/255 mask as OpenCV's reader
and the rule below, 2-3 times cheaper); every other image by OpenCV.

In memory a mask is a (height, width) uint8 array indexed [row, col], row 0 at the top; any
non-zero pixel counts as hand when read. Sequences use ``<folder>/<camera name>/<frame:06d>.png``.

Other images are read by a fixed rule: RGB, any non-black pixel is hand; RGBA (a render with
transparency), the alpha channel is the silhouette when it varies, and an RGBA image whose alpha
is the same everywhere (all opaque or all clear) is refused, since it holds no silhouette. A mask
read from a file must show some background: one that is hand everywhere is refused ("no
background in view X"), since a view that sees no background carves nothing away.

Fisheye cameras. Masks on disk are the fisheye pictures; carving and fitting take the virtual
pinhole of each fisheye camera (:func:`engine.cameras.fisheye.pinhole_views`): :func:`load_masks`
given such a virtual camera reads the fisheye mask, checks it against the fisheye's size and
remaps it (conservatively, :func:`engine.cameras.fisheye.remap_mask`). :func:`check_masks` refuses
a fisheye camera itself, which the pinhole carver and solvers cannot project.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import MaskError, OutputError
from .png1 import decode_bilevel


def read_mask(path) -> np.ndarray:
    """Read one mask image -> (h, w) uint8 in {0, 255}."""
    path = Path(path)
    if not path.is_file():
        raise MaskError(f"mask {path} not found")
    if path.suffix.lower() == ".png":  # read once: one-bit masks decoded here, the rest by OpenCV
        try:
            data = path.read_bytes()
        except OSError:
            data = b""  # unreadable now: reported as an unreadable image
        out = decode_bilevel(data) if data else None
        if out is not None:
            return out
        buf = np.frombuffer(data, np.uint8)
        return _as_mask(cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None, path)
    return _as_mask(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), path)


def decode_mask(data, name="mask") -> np.ndarray:
    """Decode one mask image's encoded bytes (a PNG file's content) by :func:`read_mask`'s rule ->
    (h, w) uint8 in {0, 255}; ``name`` names it in errors."""
    buf = np.frombuffer(data, np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else data
    buf = np.asarray(buf)
    if buf.dtype != np.uint8 or buf.ndim != 1 or not buf.size:
        raise MaskError(f"mask {name}: expected the encoded image's bytes (a non-empty uint8 buffer)")
    out = decode_bilevel(np.ascontiguousarray(buf))  # the engine's one-bit PNGs (capture.png1)
    if out is not None:
        return out
    return _as_mask(cv2.imdecode(buf, cv2.IMREAD_UNCHANGED), name)


def _as_mask(img, path) -> np.ndarray:
    """A decoded image (None: unreadable) -> (h, w) uint8 in {0, 255} by the module's rule."""
    if img is None:
        raise MaskError(f"mask {path} is not a readable image (PNG, 8-bit, one channel expected)")
    if img.ndim == 3 and img.shape[2] == 4:
        alpha = img[:, :, 3]
        if alpha.min() == alpha.max():
            raise MaskError(
                f"mask {path} is RGBA with the same alpha ({int(alpha.flat[0])}) everywhere: the alpha "
                "holds no silhouette; render with a transparent background or save a one-channel mask"
            )
        img = alpha
    elif img.ndim == 3:
        img = img.max(axis=2)  # RGB: any non-black pixel
    out = (img > 0).view(np.uint8)  # 0/1 in a fresh array (a bool is one byte), then 0/255 in place:
    out *= 255  # 30x cheaper than np.where's int64 temporary on a 640x480 mask
    return out


#: Mask files decoded at once by :func:`read_masks` (threads: OpenCV's decoder releases the GIL).
#: A 640x480 PNG mask takes about 2 ms to inflate and unfilter, longer than carving it, so the 8
#: masks of a frame are decoded side by side on the machine's cores.
READ_THREADS = 4


def read_masks(paths) -> list:
    """:func:`read_mask` of every path, in order, decoded on up to ``READ_THREADS`` threads (as
    many as cores); the first failing path in order raises, as a loop would."""
    return _in_threads(read_mask, list(paths))


def decode_masks(buffers, names=None) -> list:
    """:func:`decode_mask` of every encoded image (``names`` for the errors), in order, on
    :func:`read_masks`' threads."""
    buffers = list(buffers)
    names = [f"#{i}" for i in range(len(buffers))] if names is None else list(names)
    return _in_threads(lambda a: decode_mask(*a), list(zip(buffers, names)))


def _in_threads(fn, items) -> list:
    import os

    n = min(len(items), READ_THREADS, os.cpu_count() or 1)
    if n <= 1:
        return [fn(a) for a in items]
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(n) as pool:  # no thread outlives the call (Blender's exit, bpy42)
        return list(pool.map(fn, items))


def load_masks(folder, cameras, frame: int | None = None) -> list:
    """Masks of one frame for ``cameras``, in camera order, checked against their sizes.

    ``frame=None`` reads ``<folder>/<name>.png``; an integer reads ``<folder>/<name>/<frame:06d>.png``.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise MaskError(f"masks folder {folder} not found")
    names = [c.name for c in cameras]
    paths = [folder / (f"{n}.png" if frame is None else f"{n}/{frame:06d}.png") for n in names]
    missing = [p for p in paths if not p.is_file()]
    if missing:
        found = sorted(p.name for p in folder.iterdir())
        hint = f"; the folder holds: {', '.join(found[:12])}" if found else "; the folder is empty"
        raise MaskError(
            f"{len(missing)} of {len(paths)} masks missing, first {missing[0]} "
            f"(one mask per camera, named after it{hint})"
        )
    from ..cameras.fisheye import remap_mask, source_of

    masks = []
    for cam, p, m in zip(cameras, paths, read_masks(paths)):
        src = source_of(cam) or cam  # a virtual pinhole's mask is its fisheye's picture
        if m.shape != (src.height, src.width):
            raise MaskError(
                f"mask {p} is {m.shape[1]}x{m.shape[0]} but camera {cam.name!r} is "
                f"{src.width}x{src.height}; render the masks at the cameras' resolution"
            )
        if m.min() > 0:
            raise MaskError(
                f"no background in view {cam.name} ({p} is hand everywhere): check the mask or the "
                "threshold that cut it"
            )
        masks.append(m if src is cam else remap_mask(m, cam))
    return masks


def check_sequence(folder, cameras, frames) -> None:
    """Refuse, before any work, a sequence with a frame of a camera missing: every
    ``<folder>/<camera>/<frame:06d>.png`` of ``frames`` must be a file."""
    folder = Path(folder)
    if not folder.is_dir():
        raise MaskError(f"masks folder {folder} not found")
    missing, total = [], 0
    for cam in cameras:
        sub = folder / cam.name
        have = {p.name for p in sub.iterdir() if p.is_file()} if sub.is_dir() else set()
        for f in frames:
            total += 1
            if f"{f:06d}.png" not in have:
                missing.append(sub / f"{f:06d}.png")
    if missing:
        raise MaskError(
            f"{len(missing)} of {total} sequence masks missing, first {missing[0]} (every frame "
            f"{frames[0]}-{frames[-1]} of every camera must exist before tracking starts)"
        )


def validate_masks(masks, cameras) -> list:
    """Validate in-memory masks against the cameras -> the list of (h, w) arrays as given
    (``np.asarray``, no copy); values > 0 are foreground (see :func:`check_masks`)."""
    if len(masks) != len(cameras):
        raise MaskError(f"{len(masks)} masks for {len(cameras)} cameras: give one mask per camera")
    out = []
    for m, cam in zip(masks, cameras):
        if getattr(cam, "is_fisheye", False):
            raise MaskError(
                f"camera {cam.name!r} has a fisheye lens: carve and fit with its virtual pinhole "
                "(engine.cameras.fisheye.pinhole_views; load_masks remaps the masks for it)"
            )
        m = np.asarray(m)
        if m.shape != (cam.height, cam.width):
            raise MaskError(
                f"mask for camera {cam.name!r} has shape {m.shape}, expected ({cam.height}, {cam.width})"
            )
        if m.dtype.kind not in "biuf":
            raise MaskError(f"mask for camera {cam.name!r} has dtype {m.dtype}; use bool or uint8")
        if m.dtype.kind == "f" and not np.isfinite(m).all():
            raise MaskError(f"mask for camera {cam.name!r} contains NaN")
        out.append(m)
    return out


def check_masks(masks, cameras) -> list:
    """Validate in-memory masks against the cameras -> list of (h, w) bool arrays (``m > 0``)."""
    return [m > 0 for m in validate_masks(masks, cameras)]


#: OpenCV's PNG parameters for a mask the engine writes: one bit a pixel (bilevel), zlib level 3.
#: Read back (OpenCV, libpng, Blender) it is the 8-bit 0/255 mask. Measured on `bench track`'s
#: 640x480 masks, one thread's CPU a mask: decoding 0.63 ms against 2.0 ms for OpenCV's default
#: 8-bit PNG (its RLE strategy, the rows' filters to undo), encoding 0.39 ms against 0.84, about
#: 1.3 kB against 2.4 kB.
MASK_PNG_PARAMS = (cv2.IMWRITE_PNG_BILEVEL, 1, cv2.IMWRITE_PNG_COMPRESSION, 3)


def _mask_u8(mask) -> np.ndarray:
    m = np.asarray(mask)
    if m.ndim != 2 or not m.size:
        raise MaskError(f"a mask is a non-empty (h, w) array, got shape {m.shape}")
    out = (m > 0).view(np.uint8)
    out *= 255
    return out


def encode_mask(mask) -> np.ndarray:
    """A mask's PNG file content as the engine writes it (:data:`MASK_PNG_PARAMS`; values > 0 are
    hand) -> 1-d uint8 bytes; :func:`decode_mask` returns the 0/255 mask."""
    ok, buf = cv2.imencode(".png", _mask_u8(mask), MASK_PNG_PARAMS)
    if not ok:
        raise OutputError("cannot encode the mask as PNG")
    return buf.ravel()


def write_mask(path, mask) -> bool:
    """Write one mask PNG (:func:`encode_mask`'s format) to ``path``; False when OpenCV cannot."""
    return bool(cv2.imwrite(str(path), _mask_u8(mask), MASK_PNG_PARAMS))


def save_masks(folder, cameras, masks, frame: int | None = None) -> list:
    """Write masks as PNGs (:func:`write_mask`, see the module doc); returns the paths."""
    folder = Path(folder)
    paths = []
    for cam, m in zip(cameras, masks):
        p = folder / (f"{cam.name}.png" if frame is None else f"{cam.name}/{frame:06d}.png")
        p.parent.mkdir(parents=True, exist_ok=True)
        if not write_mask(p, m):
            raise OutputError(f"cannot write mask {p}")
        paths.append(p)
    return paths
