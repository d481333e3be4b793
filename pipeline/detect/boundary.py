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


def _pack(mask: NDArray[np.bool_], spare_bits: int) -> NDArray[np.uint64]:
    """Rows of a bool (H, W) mask as (H * nwords,) little-endian uint64 words (bit j of word k of
    a row = column 64k + j), with at least ``spare_bits`` zero bits after column W - 1."""
    h, w = mask.shape
    nwords = (w + spare_bits + 63) // 64
    packed = np.packbits(mask, axis=1, bitorder="little")
    buf = np.zeros((h, nwords * 8), dtype=np.uint8)
    buf[:, : packed.shape[1]] = packed
    return buf.view("<u8").ravel()


def _unpack(words: NDArray[np.uint64], h: int, width: int) -> NDArray[np.bool_]:
    bits = np.unpackbits(words.view(np.uint8).reshape(h, -1), axis=1, count=width, bitorder="little")
    return bits.view(bool)


def _shift_cols(words: NDArray[np.uint64], s: int) -> NDArray[np.uint64]:
    """Move set pixels s columns towards higher (s > 0) or lower (s < 0) columns, 0 < |s| < 64.

    Works on the flat word array: bits crossing a row end land in (or come from) the zero spare
    bits at the end of each row, which must number at least |s|."""
    out = np.empty_like(words)
    if s > 0:
        np.left_shift(words, np.uint64(s), out=out)
        out[1:] |= words[:-1] >> np.uint64(64 - s)
    else:
        np.right_shift(words, np.uint64(-s), out=out)
        out[:-1] |= words[1:] << np.uint64(64 + s)
    return out


def dilate_ellipse(mask: NDArray[np.bool_], rim_px: int) -> NDArray[np.bool_]:
    """Dilation of a bool (H, W) mask by the (2*rim+1)^2 elliptical element (same as cv2.dilate)."""
    h, w = mask.shape
    if rim_px <= 0:
        return mask.copy()
    if not mask.any():
        return np.zeros_like(mask)
    if rim_px >= 64:
        size = 2 * rim_px + 1
        el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        return cv2.dilate(mask.view(np.uint8), el).view(bool)
    half = ellipse_half_widths(rim_px)
    words = _pack(mask, rim_px)
    nw = words.shape[0] // h
    # horizontal run dilations D_t (offsets -t..t) for every half-width t the element needs,
    # by D_{p+q} = D_p | shift(D_p, q) | shift(D_p, -q), valid for q <= 2p + 1
    runs: dict[int, NDArray[np.uint64]] = {0: words}
    for t in sorted(set(half)):
        while t not in runs:
            p = max(runs)
            nxt = t if t - p <= 2 * p + 1 else 3 * p + 1
            base = runs[p]
            run = base | _shift_cols(base, nxt - p)
            run |= _shift_cols(base, p - nxt)
            runs[nxt] = run
    out = runs[half[rim_px]].copy()  # dy = 0
    for i, hw in enumerate(half):
        dy = i - rim_px  # element row offset: out[y] |= run[y - dy]
        if dy == 0 or abs(dy) >= h:
            continue
        src = runs[hw]
        n = (h - abs(dy)) * nw
        if dy > 0:
            out[dy * nw :] |= src[:n]
        else:
            out[:n] |= src[-dy * nw :]
    return _unpack(out, h, w)


def candidate_mask(
    blue: NDArray[np.bool_],
    red: NDArray[np.bool_],
    rim_px: int,
    boxes: NDArray[np.bool_] | None,
    exclusion: NDArray[np.bool_] | None,
) -> NDArray[np.bool_]:
    """Blue pixels outside the red rim, outside red / occlusion ``boxes`` and the exclusion mask."""
    keep = blue.copy()
    bx, by, bw, bh = cv2.boundingRect(blue.view(np.uint8))
    if bw and bh:
        # the rim only matters where there are blue pixels: dilate the red pixels that can
        # reach the blue pixels' bounding rectangle, on that rectangle grown by the rim
        h, w = blue.shape
        r = max(rim_px, 0)
        y0, y1 = max(by - r, 0), min(by + bh + r, h)
        x0, x1 = max(bx - r, 0), min(bx + bw + r, w)
        sub = np.ascontiguousarray(red[y0:y1, x0:x1])
        rim = dilate_ellipse(sub, rim_px) if rim_px > 0 else sub
        keep[y0:y1, x0:x1] &= ~rim
    if boxes is not None:
        keep &= ~boxes
    if exclusion is not None:
        keep &= ~exclusion
    return keep
