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
from pipeline.geometry import pixel_grid_m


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
