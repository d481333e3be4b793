"""Exact pixel-centre mapping between image pixels and metres, and polar helpers.

Pixel (row, col) has its centre at x = x_min + (col + 0.5) * px, y = y_min + (row + 0.5) * px.
Row 0 is nearest the sensor; the sensor sits at (x, y) = (0, 0), above the top-centre of the image.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pipeline.config import SensorConfig


def px_to_m(rows: ArrayLike, cols: ArrayLike, sensor: SensorConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pixel indices (rows, cols; any shape, may be fractional) -> (x, y) in metres."""
    r = np.asarray(rows, dtype=np.float64)
    c = np.asarray(cols, dtype=np.float64)
    x = sensor.fov_x[0] + (c + 0.5) * sensor.pixel_size
    y = sensor.fov_y[0] + (r + 0.5) * sensor.pixel_size
    return x, y


def m_to_px(x: ArrayLike, y: ArrayLike, sensor: SensorConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Metres (x, y) -> fractional pixel (rows, cols); the exact inverse of `px_to_m`."""
    xx = np.asarray(x, dtype=np.float64)
    yy = np.asarray(y, dtype=np.float64)
    cols = (xx - sensor.fov_x[0]) / sensor.pixel_size - 0.5
    rows = (yy - sensor.fov_y[0]) / sensor.pixel_size - 0.5
    return rows, cols


def m_to_px_index(x: ArrayLike, y: ArrayLike, sensor: SensorConfig) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Metres -> integer pixel (rows, cols) of the pixel containing the point (may lie outside)."""
    rows, cols = m_to_px(x, y, sensor)
    return np.floor(rows + 0.5).astype(np.int64), np.floor(cols + 0.5).astype(np.int64)


def pixel_grid_m(sensor: SensorConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Metric coordinates of every pixel centre: (X, Y), each of shape (H, W)."""
    rows = np.arange(sensor.height, dtype=np.float64)
    cols = np.arange(sensor.width, dtype=np.float64)
    x, y = px_to_m(rows[:, None], cols[None, :], sensor)
    return np.broadcast_to(x, (sensor.height, sensor.width)).copy(), np.broadcast_to(
        y, (sensor.height, sensor.width)
    ).copy()


def range_azimuth_grid(sensor: SensorConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range r (m) and azimuth theta (rad, 0 along +y, positive towards +x) of every pixel, (H, W)."""
    x, y = pixel_grid_m(sensor)
    return np.hypot(x, y), np.arctan2(x, y)


def bearing_span(
    rows: NDArray[np.integer], cols: NDArray[np.integer], col_x: NDArray[np.float64], row_y: NDArray[np.float64]
) -> tuple[float, float, float]:
    """(smallest bearing, largest bearing, nearest range) of the pixels ``rows``, ``cols`` (K,),
    K >= 1, given the pixel-centre coordinates ``col_x`` (W,) / ``row_y`` (H,) in metres; bearings
    in rad (0 along +y, positive towards +x), range in m from the sensor at the origin."""
    xs, ys = col_x[cols], row_y[rows]
    az = np.arctan2(xs, ys)
    return float(az.min()), float(az.max()), float(np.hypot(xs, ys).min())


def polar_to_cartesian(r: ArrayLike, theta: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Range / azimuth (theta from +y towards +x) -> (x, y) metres."""
    rr = np.asarray(r, dtype=np.float64)
    tt = np.asarray(theta, dtype=np.float64)
    return rr * np.sin(tt), rr * np.cos(tt)
