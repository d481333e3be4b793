"""Proportional occlusion boxes behind red clusters (nearest-edge aligned), in pixel indices.

For a cluster bounding box (col0, row0, col1, row1) of width w and height h (pixels, inclusive):
the box has width ceil(sqrt(f) * w) and height ceil(sqrt(f) * h) (f = area factor, 3), is
anchored at the near edge row0 and grows away from the sensor (rows row0 .. row0 + height - 1).
Horizontally, with the midline x_c = floor((W - 1) / 2):

* col0 > x_c (right of the midline): from col0 rightwards (towards W - 1);
* col1 < x_c (left of the midline): from col1 leftwards (towards 0);
* otherwise (straddling): the text says "downward from y0"; by default the extra width is split
  evenly around the bounding box (``straddle="centred"``, odd pixel to the right), or the box
  keeps the bounding box's columns (``straddle="bbox"``).

The box is clipped to the image and never smaller than the bounding box. Nested suppression:
a box contained in another box is dropped (of identical boxes the first is kept).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from pipeline.detect.types import PixelBox


def occlusion_box(
    bbox: PixelBox, width: int, height: int, area_factor: float = 3.0, straddle: str = "centred"
) -> PixelBox:
    """The occlusion box of one cluster bounding box in an image of ``width`` x ``height`` px."""
    scale = math.sqrt(area_factor)
    bw = max(bbox.width, math.ceil(scale * bbox.width - 1e-9))
    bh = max(bbox.height, math.ceil(scale * bbox.height - 1e-9))
    xc = (width - 1) // 2
    if bbox.col0 > xc:
        c0, c1 = bbox.col0, bbox.col0 + bw - 1
    elif bbox.col1 < xc:
        c0, c1 = bbox.col1 - bw + 1, bbox.col1
    elif straddle == "centred":
        extra = bw - bbox.width
        c0, c1 = bbox.col0 - extra // 2, bbox.col1 + (extra - extra // 2)
    elif straddle == "bbox":
        c0, c1 = bbox.col0, bbox.col1
    else:
        raise ValueError(f"straddle: unknown mode {straddle!r}, expected centred or bbox")
    r0, r1 = bbox.row0, bbox.row0 + bh - 1
    c0 = min(max(c0, 0), bbox.col0)
    c1 = max(min(c1, width - 1), bbox.col1)
    r1 = max(min(r1, height - 1), bbox.row1)
    return PixelBox(col0=c0, row0=r0, col1=c1, row1=r1)


def suppress_nested(boxes: Sequence[PixelBox]) -> list[PixelBox]:
    """Drop boxes contained in another box (the first of identical boxes is kept), order kept."""
    kept: list[PixelBox] = []
    for i, b in enumerate(boxes):
        inside = False
        for j, o in enumerate(boxes):
            if i == j or not o.contains(b):
                continue
            if o == b and j > i:
                continue
            inside = True
            break
        if not inside:
            kept.append(b)
    return kept


def occlusion_boxes(
    bboxes: Sequence[PixelBox],
    width: int,
    height: int,
    area_factor: float = 3.0,
    straddle: str = "centred",
) -> list[PixelBox]:
    """Occlusion boxes of all cluster bounding boxes, after nested suppression."""
    return suppress_nested([occlusion_box(b, width, height, area_factor, straddle) for b in bboxes])


def boxes_mask(boxes: Sequence[PixelBox], shape: tuple[int, int]) -> NDArray[np.bool_] | None:
    """Union of boxes as bool (H, W), or None when there are no boxes."""
    if not boxes:
        return None
    out = np.zeros(shape, dtype=bool)
    for b in boxes:
        out[b.row0 : b.row1 + 1, b.col0 : b.col1 + 1] = True
    return out
