"""Silhouettes from captured images and video: background subtraction, chroma key, clean-up.

Owns the cut from camera images to masks (:mod:`engine.capture.masks` format: (h, w) uint8,
255 = hand, row 0 at the top; the ``silhouettes`` command is :mod:`engine.cli.silhouettes`).
Images are OpenCV BGR uint8.

Methods (:class:`SilhouetteParams`):

- ``"plate"``: difference against a clean plate (the empty scene, same camera): CIE Lab colour
  difference (Delta E 1976, so brightness and colour count as the eye sees them) of the lightly
  blurred image and plate, thresholded; then clean-up; then the edge refinement below.
- ``"chroma"``: a green or blue backdrop: a pixel is background when its key channel exceeds
  both others by ``key_threshold`` (8-bit units); then clean-up.
- ``"learn"`` (video): an OpenCV background subtractor (MOG2 or KNN) learns the background from
  the frames themselves, then labels each frame (shadows count as background); then clean-up.
  It streams (:class:`LearnedBackground`): the frames are read again for every pass and for the
  labelling, so its memory is the model's, whatever the number of frames.

Clean-up: morphological opening (removes specks) and closing (bridges cracks), the largest
``components`` connected components above ``min_area`` of the image, hole filling.

Edge refinement (plate method): a pixel near the outline counts as hand when more than half of it
is hand, as the rasteriser of the simulator decides. Its linear-RGB colour ``I`` is unmixed
between the plate's colour ``B`` there and the nearby hand colour ``F`` (the average of interior
hand pixels around it): ``alpha = (I - B).(F - B) / |F - B|^2``, hand when ``alpha >= 0.5``. A
fixed threshold alone would put the outline where ``alpha = threshold / contrast``, which moves
with the backdrop's texture.

Inputs (``--images DIR``): one frame as ``DIR/<camera>.png``; a sequence as
``DIR/<camera>/<frame:06d>.png``; or one video file per camera ``DIR/<camera>.<ext>``. Plates:
``PLATES/<camera>.png``. Frames are matched by index; a camera's ``offset`` N means its frame
``f + N`` is frame ``f`` of the output. Output: ``OUT/<camera>.png`` or
``OUT/<camera>/<frame:06d>.png``.

Modules: :mod:`.params` (the tunables), :mod:`.background` (plate, chroma, learned background,
edge refinement), :mod:`.cleanup` (morphology, components, holes), :mod:`.media` (reading images
and videos), :mod:`.cut` (images to masks, one image or a folder). The names below are the
package's public interface.
"""

from .background import (
    BACKGROUND_RATIO,
    LearnedBackground,
    chroma_background,
    learn_background,
    learn_masks,
    plate_difference,
    refine_edges,
)
from .cleanup import clean_mask, fill_holes
from .cut import CutJob, contact_sheet, cut, cut_folder, iou, overlay
from .media import IMAGE_SUFFIXES, VIDEO_SUFFIXES, FrameSource, find_sources, load_plates
from .params import DEFAULTS, LEARN_DEFAULTS, METHODS, SilhouetteParams

__all__ = [
    "BACKGROUND_RATIO",
    "CutJob",
    "DEFAULTS",
    "IMAGE_SUFFIXES",
    "LEARN_DEFAULTS",
    "METHODS",
    "VIDEO_SUFFIXES",
    "FrameSource",
    "LearnedBackground",
    "SilhouetteParams",
    "chroma_background",
    "clean_mask",
    "contact_sheet",
    "cut",
    "cut_folder",
    "fill_holes",
    "find_sources",
    "iou",
    "learn_background",
    "learn_masks",
    "load_plates",
    "overlay",
    "plate_difference",
    "refine_edges",
]
