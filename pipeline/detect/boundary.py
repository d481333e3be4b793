"""Object boundary filter: drop blue pixels near red structure and inside red / occlusion boxes.

The rim is a dilation of the red mask by OpenCV's elliptical structuring element of size
(2 * rim + 1) squared (41 x 41 for 20 px). Every row of the ellipse is a centred run, so:

* `dilate_ellipse` (the whole dilated mask) ORs row-shifted horizontal run dilations on
  bit-packed rows (64 pixels per uint64 word); it equals `cv2.dilate` with that element (tested);
* `candidate_mask` / `candidate_pixels` only need the rim at the blue pixels that survive the
  boxes and the exclusion mask, so they test those pixels alone (`rim_hits`): a pixel is in the
  rim when the element around it holds a red pixel, i.e. when a zero-padded integral image of the
  red mask gives a non-zero count (the square inside the
  element decides most pixels with one rectangle sum, the square around it most others; the
  rest are summed over the element's maximal centred rectangles, 13 for a 20 px rim).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.detect.dbscan import PaddedIntegral
from pipeline.detect.types import PixelBox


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


@lru_cache(maxsize=16)
def _element_sums(rim_px: int) -> tuple[int, tuple[tuple[int, int, int], ...]]:
    """The elliptical element of `ellipse_half_widths` as (inner, rects): ``inner`` the half
    side of the largest centred square inside it; ``rects`` (dy0, dy1, half_width), for each
    distinct half-width t the tallest centred rectangle of half-width t inside the element.
    The rectangles overlap and their union is the element, so the element holds a red pixel
    exactly when the sum of their red counts is non-zero."""
    half = ellipse_half_widths(rim_px)
    inner = max(a for a in range(rim_px + 1) if all(half[rim_px + d] >= a for d in range(-a, a + 1)))
    rects = []
    for t in sorted(set(half)):
        a = max(abs(i - rim_px) for i, hw in enumerate(half) if hw >= t)
        rects.append((-a, a, t))
    return inner, tuple(rects)


def rim_hits(
    red: NDArray[np.bool_], ys: NDArray[np.int64], xs: NDArray[np.int64], rim_px: int
) -> NDArray[np.bool_]:
    """For the pixels (ys, xs) (int (N,) each): does the elliptical element of ``rim_px`` around
    the pixel hold a red pixel, i.e. is the pixel in ``dilate_ellipse(red, rim_px)``; bool (N,)."""
    n = ys.shape[0]
    out = np.zeros(n, dtype=bool)
    if n == 0:
        return out
    if rim_px <= 0:
        out[:] = red[ys, xs]
        return out
    h, w = red.shape
    # the red pixels that can reach the points: the points' bounding rectangle grown by the rim
    y0, y1 = max(int(ys.min()) - rim_px, 0), min(int(ys.max()) + rim_px + 1, h)
    x0, x1 = max(int(xs.min()) - rim_px, 0), min(int(xs.max()) + rim_px + 1, w)
    sub = red[y0:y1, x0:x1]
    bx, by, bw, bh = cv2.boundingRect(sub.view(np.uint8))
    if bw == 0 or bh == 0:
        return out
    # only the points within the rim of the red pixels' bounding rectangle can be hit
    ry0, ry1 = y0 + by, y0 + by + bh - 1
    rx0, rx1 = x0 + bx, x0 + bx + bw - 1
    near = (ys >= ry0 - rim_px) & (ys <= ry1 + rim_px) & (xs >= rx0 - rim_px) & (xs <= rx1 + rim_px)
    idx = np.flatnonzero(near)
    if idx.size == 0:
        return out
    cy0, cx0 = max(ry0 - rim_px, 0), max(rx0 - rim_px, 0)
    crop = red[cy0 : min(ry1 + rim_px + 1, h), cx0 : min(rx1 + rim_px + 1, w)]
    integ = PaddedIntegral(crop, rim_px)
    base = integ.base(ys[idx] - cy0, xs[idx] - cx0)
    inner, strips = _element_sums(rim_px)
    hit = integ.rect(base, -inner, inner, -inner, inner) > 0
    if inner < rim_px:
        amb = np.flatnonzero(~hit)
        if amb.size:
            b = base[amb]
            amb = amb[integ.rect(b, -rim_px, rim_px, -rim_px, rim_px) > 0]
            if amb.size:
                hit[amb] = integ.strip_sums(base[amb], strips) > 0
    out[idx] = hit
    return out


def _drop_rim(keep: NDArray[np.bool_], red: NDArray[np.bool_], rim_px: int) -> NDArray[np.int64]:
    """Clear (in place) the pixels of ``keep`` inside the rim of ``red``; returns the flat
    indices of the pixels left (ascending)."""
    flat = np.flatnonzero(keep)
    if flat.size == 0:
        return flat
    ys, xs = np.divmod(flat, keep.shape[1])
    hit = rim_hits(red, ys, xs, max(rim_px, 0))
    if hit.any():
        keep.ravel()[flat[hit]] = False
        flat = flat[~hit]
    return flat


def candidate_mask(
    blue: NDArray[np.bool_],
    red: NDArray[np.bool_],
    rim_px: int,
    boxes: NDArray[np.bool_] | None,
    exclusion: NDArray[np.bool_] | None,
) -> NDArray[np.bool_]:
    """Blue pixels outside the red rim, outside red / occlusion ``boxes`` and the exclusion mask."""
    keep = np.ascontiguousarray(blue, dtype=bool).copy()
    if boxes is not None:
        np.greater(keep, boxes, out=keep)  # keep and not boxes
    if exclusion is not None:
        np.greater(keep, exclusion, out=keep)
    _drop_rim(keep, red, rim_px)
    return keep


def candidate_pixels(
    blue: NDArray[np.bool_],
    red: NDArray[np.bool_],
    rim_px: int,
    boxes: Sequence[PixelBox],
    exclusion: NDArray[np.bool_] | None,
    also: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.bool_], NDArray[np.int64]]:
    """`candidate_mask` with the boxes given as `PixelBox` es (inclusive pixel indices) instead of
    a mask; ``also`` (bool (H, W) or None): a mask the candidates must also be in. Returns the
    mask and the flat indices of its pixels (ascending)."""
    keep = np.ascontiguousarray(blue, dtype=bool).copy()
    for b in boxes:
        keep[b.row0 : b.row1 + 1, b.col0 : b.col1 + 1] = False
    if exclusion is not None:
        np.greater(keep, exclusion, out=keep)
    if also is not None:
        np.logical_and(keep, also, out=keep)
    flat = _drop_rim(keep, red, rim_px)
    return keep, flat
