"""Object boundary filter: drop blue pixels near red structure and inside red / occlusion boxes.

The rim is a dilation of the red mask by OpenCV's elliptical structuring element of size
(2 * rim + 1) squared (41 x 41 for 20 px). The dilation is computed on bit-packed rows
(64 pixels per uint64 word): every row of the ellipse is a centred run, so the dilation is the
OR over the ellipse's rows of row-shifted horizontal run dilations. It equals `cv2.dilate` with
that element (tested) and costs a fraction of it on one core.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray


@lru_cache(maxsize=16)
def ellipse_half_widths(rim_px: int) -> tuple[int, ...]:
    """Half-width of each row (dy = -rim..rim) of the elliptical element of size 2*rim+1."""
    size = 2 * rim_px + 1
    el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    out = []
    for row in el:
        on = np.flatnonzero(row)
        hw = int(on.size // 2)
        if on.size == 0 or on[0] != rim_px - hw or on[-1] != rim_px + hw:
            raise ValueError(f"rim_px {rim_px}: elliptical element row is not a centred run")
        out.append(hw)
    return tuple(out)


def _pack(mask: NDArray[np.bool_]) -> NDArray[np.uint64]:
    h, w = mask.shape
    nwords = (w + 63) // 64
    packed = np.packbits(mask, axis=1, bitorder="little")
    buf = np.zeros((h, nwords * 8), dtype=np.uint8)
    buf[:, : packed.shape[1]] = packed
    return buf.view("<u8")


def _unpack(words: NDArray[np.uint64], width: int) -> NDArray[np.bool_]:
    bits = np.unpackbits(words.view(np.uint8), axis=1, count=width, bitorder="little")
    return bits.view(bool)


def _shift_cols(words: NDArray[np.uint64], s: int) -> NDArray[np.uint64]:
    """Move every set pixel s columns towards higher columns (s > 0) or lower (s < 0), 0 < |s| < 64."""
    out = np.empty_like(words)
    if s > 0:
        a, b = np.uint64(s), np.uint64(64 - s)
        np.left_shift(words, a, out=out)
        out[:, 1:] |= words[:, :-1] >> b
    else:
        a, b = np.uint64(-s), np.uint64(64 + s)
        np.right_shift(words, a, out=out)
        out[:, :-1] |= words[:, 1:] << b
    return out


def dilate_ellipse(mask: NDArray[np.bool_], rim_px: int) -> NDArray[np.bool_]:
    """Dilation of a bool (H, W) mask by the (2*rim+1)^2 elliptical element (same as cv2.dilate)."""
    h, w = mask.shape
    if rim_px <= 0:
        return mask.copy()
    if rim_px >= 64 or not mask.any():
        if not mask.any():
            return np.zeros_like(mask)
        size = 2 * rim_px + 1
        el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        return cv2.dilate(mask.view(np.uint8), el).view(bool)
    half = ellipse_half_widths(rim_px)
    words = _pack(mask)
    # keep only the rows that can matter
    runs: dict[int, NDArray[np.uint64]] = {0: words}
    cur = words
    for s in range(1, max(half) + 1):
        cur = cur | _shift_cols(words, s) | _shift_cols(words, -s)
        if s in half:
            runs[s] = cur
    out = np.zeros_like(words)
    for i, hw in enumerate(half):
        dy = i - rim_px  # element row offset; out[y] |= run[y - dy]
        src = runs[hw]
        if dy >= 0:
            if dy < h:
                out[dy:] |= src[: h - dy]
        elif -dy < h:
            out[: h + dy] |= src[-dy:]
    # clear the padding bits beyond the last column
    res = _unpack(out, w)
    return res


def candidate_mask(
    blue: NDArray[np.bool_],
    red: NDArray[np.bool_],
    rim_px: int,
    boxes: NDArray[np.bool_] | None,
    exclusion: NDArray[np.bool_] | None,
) -> NDArray[np.bool_]:
    """Blue pixels outside the red rim, outside red / occlusion ``boxes`` and the exclusion mask."""
    keep = blue & ~dilate_ellipse(red, rim_px) if rim_px > 0 else blue & ~red
    if boxes is not None:
        keep &= ~boxes
    if exclusion is not None:
        keep &= ~exclusion
    return keep
