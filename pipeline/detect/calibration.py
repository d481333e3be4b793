"""Site calibration: the noise map and static exclusion masks.

The noise map is the per-pixel share of frames in which the pixel is foreground (after the
near-field cut), accumulated incrementally in the detection state. Exclusion masks (a PNG
mask, non-zero = excluded, and/or polygons in metres) remove pixels before candidate selection.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.frames import FrameError, decode_png, encode_png
from pipeline.geometry import px_to_m


def noise_share(counts: NDArray[np.integer], n_frames: int) -> NDArray[np.float64]:
    """Foreground share per pixel, float (H, W) in [0, 1] (zeros before the first frame)."""
    if n_frames <= 0:
        return np.zeros(counts.shape, dtype=np.float64)
    return counts.astype(np.float64) / float(n_frames)


def exclusion_from_noise_map(
    noise: NDArray[np.floating], threshold: float, grow_px: int = 0
) -> NDArray[np.bool_]:
    """Exclusion mask of pixels whose noise share is >= ``threshold``, bool (H, W), optionally
    grown by ``grow_px`` pixels (elliptical element)."""
    if not 0.0 <= threshold <= 1.0:
        raise ValueError(f"threshold: {threshold} is outside [0, 1]")
    mask = np.asarray(noise) >= threshold
    if grow_px > 0 and mask.any():
        size = 2 * grow_px + 1
        el = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
        mask = cv2.dilate(mask.view(np.uint8), el).view(bool)
    return mask


def polygons_mask(
    polygons_m: Sequence[Sequence[tuple[float, float]]], sensor: SensorConfig
) -> NDArray[np.bool_]:
    """Pixels whose centres lie inside any polygon ((x, y) vertices in metres; even-odd rule),
    bool (H, W)."""
    out = np.zeros((sensor.height, sensor.width), dtype=bool)
    cx, _ = px_to_m(0, np.arange(sensor.width), sensor)  # (W,) pixel-centre x (m)
    _, cy = px_to_m(np.arange(sensor.height), 0, sensor)  # (H,) pixel-centre y (m)
    for k, poly in enumerate(polygons_m):
        pts = np.asarray(poly, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] < 3:
            raise ValueError(f"exclusion.polygons_m[{k}]: a polygon needs at least 3 vertices")
        c_sel = (cx >= pts[:, 0].min()) & (cx <= pts[:, 0].max())
        r_sel = (cy >= pts[:, 1].min()) & (cy <= pts[:, 1].max())
        if not c_sel.any() or not r_sel.any():
            continue
        xs = cx[c_sel][None, :]
        ys = cy[r_sel][:, None]
        inside = np.zeros((ys.shape[0], xs.shape[1]), dtype=bool)
        for (x0, y0), (x1, y1) in zip(pts, np.roll(pts, -1, axis=0), strict=True):
            if y0 == y1:
                continue
            crosses = (y0 > ys) != (y1 > ys)
            x_at = x0 + (ys - y0) * (x1 - x0) / (y1 - y0)
            inside ^= crosses & (xs < x_at)
        rows = np.flatnonzero(r_sel)
        cols = np.flatnonzero(c_sel)
        out[rows[0] : rows[-1] + 1, cols[0] : cols[-1] + 1] |= inside
    return out


def load_mask_png(path: str | Path, sensor: SensorConfig) -> NDArray[np.bool_]:
    """A PNG mask (non-zero = excluded) of the sensor's size, as bool (H, W)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise FrameError(f"{p}: cannot read exclusion mask ({exc.strerror})") from exc
    return decode_png(data, str(p), sensor) > 0


def save_mask_png(mask: NDArray[np.bool_], path: str | Path) -> None:
    """Write a bool mask as an 8-bit PNG (255 = excluded)."""
    Path(path).write_bytes(encode_png(np.where(mask, 255, 0).astype(np.uint8)))


def exclusion_mask(
    mask_path: str | None,
    polygons_m: Sequence[Sequence[tuple[float, float]]],
    sensor: SensorConfig,
) -> NDArray[np.bool_] | None:
    """The static exclusion mask from a PNG and/or polygons, or None when neither is given."""
    out: NDArray[np.bool_] | None = None
    if mask_path:
        out = load_mask_png(mask_path, sensor)
    if polygons_m:
        poly = polygons_mask(polygons_m, sensor)
        out = poly if out is None else (out | poly)
    return out
