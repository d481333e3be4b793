"""Denoising, binarisation and near-field suppression.

The blur is a Gaussian of ``sigma`` pixels with OpenCV's own kernel size rule for 8-bit images
(``round(6 * sigma + 1) | 1`` taps, 43 for sigma 7) and OpenCV's default border
(reflect-101). It is applied as two 1-D passes with `cv2.sepFilter2D`, which is three times
faster on one core than `cv2.GaussianBlur`'s bit-exact fixed-point path and differs from it
by at most one grey level on about 1 % of pixels; ``exact_cv2=True`` uses `cv2.GaussianBlur`.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.geometry import bearing_span, pixel_grid_m


def gaussian_ksize(sigma: float) -> int:
    """OpenCV's kernel size for an 8-bit Gaussian of ``sigma`` pixels (odd, >= 1)."""
    return max(1, int(round(sigma * 3 * 2 + 1)) | 1)


@lru_cache(maxsize=16)
def _kernel(sigma: float) -> NDArray[np.float64]:
    k = cv2.getGaussianKernel(gaussian_ksize(sigma), sigma)
    return np.asarray(k, dtype=np.float64)


def blur(image: NDArray[np.uint8], sigma: float, exact_cv2: bool = False) -> NDArray[np.uint8]:
    """Gaussian blur of a uint8 (H, W) image with ``sigma`` pixels; sigma 0 returns a copy."""
    if sigma <= 0.0:
        return np.array(image, dtype=np.uint8, copy=True)
    if exact_cv2:
        return np.asarray(cv2.GaussianBlur(image, (0, 0), sigma), dtype=np.uint8)
    k = _kernel(float(sigma))
    return np.asarray(cv2.sepFilter2D(image, -1, k, k), dtype=np.uint8)


def otsu(blurred: NDArray[np.uint8]) -> tuple[float, NDArray[np.bool_]]:
    """Otsu's threshold of a uint8 (H, W) image and the mask of pixels strictly above it."""
    thr, out = cv2.threshold(blurred, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    return float(thr), out.view(bool)


def above(blurred: NDArray[np.uint8], threshold: float) -> NDArray[np.bool_]:
    """Mask of the pixels of a uint8 (H, W) image strictly above ``threshold`` (as `otsu`)."""
    _, out = cv2.threshold(blurred, threshold, 1, cv2.THRESH_BINARY)
    return out.view(bool)


def faint_echoes(
    blurred: NDArray[np.uint8],
    threshold: float,
    strong: NDArray[np.bool_],
    col_x: NDArray[np.float64],
    row_y: NDArray[np.float64],
    range_m: NDArray[np.float64],
    ratio: float,
    min_range_m: float,
    min_pixels: int,
    ghost_m: float,
) -> NDArray[np.bool_]:
    """Isolated faint echoes beyond ``min_range_m``, bool (H, W).

    ``blurred`` uint8 (H, W); ``threshold`` its Otsu threshold and ``strong`` the mask above it;
    ``col_x`` (W,) / ``row_y`` (H,) pixel-centre coordinates (m) and ``range_m`` (H, W) their
    range from the sensor (m). The 8-connected regions of ``blurred > ratio * threshold`` are
    kept when they hold no ``strong`` pixel (a bright echo's blur halo is not grown), have
    >= ``min_pixels`` pixels, and, with ``ghost_m`` > 0, have no ``strong`` pixel in front of
    them: nearer to the sensor than the region's nearest pixel by at most ``ghost_m``, at a
    bearing inside the region's span (an echo's floor-bounce ghost and fainter far side lie
    straight behind it). Only their pixels at range >= ``min_range_m`` are returned; ``ratio``
    0 returns an empty mask.
    """
    out = np.zeros(blurred.shape, dtype=bool)
    if ratio <= 0.0 or threshold <= 0.0:  # threshold 0: every region holds a strong pixel
        return out
    strong = np.asarray(strong, dtype=bool)
    # uint8 > t  <=>  uint8 > floor(t), which is what cv2.threshold does on 8-bit images
    _, low = cv2.threshold(np.asarray(blurred, dtype=np.uint8), ratio * threshold, 1, cv2.THRESH_BINARY)
    n, lab = cv2.connectedComponents(low, connectivity=8)
    if n <= 1:
        return out
    # work on the (sparse) pixels above the low threshold only: labels, areas, strong members
    w = blurred.shape[1]
    flat = np.flatnonzero(low.view(bool))
    labs = np.asarray(lab, dtype=np.intp).ravel()[flat]
    ok = np.bincount(labs, minlength=n) >= min_pixels
    ok[labs[strong.ravel()[flat]]] = False
    ok[0] = False
    for c in np.flatnonzero(ok).tolist():
        rr, cc = np.divmod(flat[labs == c], w)
        if ghost_m > 0.0 and _strong_in_front(rr, cc, strong, col_x, row_y, ghost_m):
            continue
        far = range_m[rr, cc] >= min_range_m
        out[rr[far], cc[far]] = True
    return out


def _strong_in_front(
    rows: NDArray[np.intp],
    cols: NDArray[np.intp],
    strong: NDArray[np.bool_],
    col_x: NDArray[np.float64],
    row_y: NDArray[np.float64],
    ghost_m: float,
) -> bool:
    """Whether ``strong`` (bool (H, W)) has a pixel up to ``ghost_m`` (m) nearer to the sensor
    than the region of pixels ``rows``, ``cols`` (K,) at a bearing inside the region's span;
    ``col_x`` (W,) / ``row_y`` (H,) are pixel-centre coordinates (m). Only the bounding box of
    that sector is searched when the image lies in front of the sensor (every y > 0, bearings
    inside (-pi/2, pi/2))."""
    a0, a1, r0 = bearing_span(rows, cols, col_x, row_y)
    r_near = max(r0 - ghost_m, 0.0)
    # the sector in front lies inside the bounding box of its corners (and of bearing 0's
    # farthest point when it spans bearing 0)
    angs = [a0, a1] + ([0.0] if a0 < 0.0 < a1 else [])
    cx = [r * np.sin(a) for r in (r_near, r0) for a in angs]
    cy = [r * np.cos(a) for r in (r_near, r0) for a in angs]
    px = float(col_x[1] - col_x[0]) if col_x.size > 1 else 1.0
    c_lo, c_hi = np.searchsorted(col_x, [min(cx) - px, max(cx) + px])
    r_lo, r_hi = np.searchsorted(row_y, [min(cy) - px, max(cy) + px])
    if row_y[0] <= 0.0:  # a view reaching beside / behind the sensor: search everything
        c_lo, c_hi, r_lo, r_hi = 0, col_x.size, 0, row_y.size
    win = strong[r_lo:r_hi, c_lo:c_hi]
    if not win.any():
        return False
    wr, wc = np.nonzero(win)
    fx, fy = col_x[wc + c_lo], row_y[wr + r_lo]
    fa, fr = np.arctan2(fx, fy), np.hypot(fx, fy)
    return bool(np.any((fa >= a0) & (fa <= a1) & (fr < r0) & (fr >= r0 - ghost_m)))


def near_field_mask(sensor: SensorConfig, near_field_m: float, mode: str) -> NDArray[np.bool_]:
    """Pixels to zero near the sensor, bool (H, W).

    ``mode="radial"``: pixel centres with range sqrt(x**2 + y**2) < near_field_m (the text's
    "first 1.0 m of range"); ``mode="rows"``: whole rows whose centre has y < near_field_m
    (the published horizontal-band variant).
    """
    x, y = pixel_grid_m(sensor)
    if mode == "radial":
        return np.asarray(np.hypot(x, y) < near_field_m)
    if mode == "rows":
        return np.asarray(y < near_field_m)
    raise ValueError(f"near_field_mode: unknown mode {mode!r}, expected radial or rows")
