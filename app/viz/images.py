"""Image layers of the map: a frame's Otsu / red / blue masks, the noise map and the exclusion
mask composed over the raw frame into an RGB image, and that image as a scene texture.

Pure numpy / OpenCV (no viser). Colours of the bands here; the vector layers' in `app.viz.draw`,
which re-exports these names.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig

RGB = tuple[int, int, int]

COLOR_RED_BAND: RGB = (235, 45, 45)
COLOR_BLUE_BAND: RGB = (45, 120, 255)
COLOR_OTSU: RGB = (255, 220, 60)
COLOR_EXCLUSION: RGB = (160, 0, 255)


@dataclass(frozen=True)
class LayerImages:
    """The image layers of one frame, (H, W) arrays in sensor orientation (row 0 nearest)."""

    otsu_mask: NDArray[np.bool_] = field(repr=False)
    red_mask: NDArray[np.bool_] = field(repr=False)
    blue_mask: NDArray[np.bool_] = field(repr=False)


def noise_map(masks: Sequence[NDArray[np.bool_]] | NDArray[np.bool_]) -> NDArray[np.float32]:
    """Per-pixel temporal activity (Fig. 11): the share of frames in which a pixel is foreground.

    masks: (T, H, W) or a sequence of (H, W) boolean foreground masks. Returns (H, W) float32 in
    [0, 1]; zeros when there are no frames.
    """
    arr = np.asarray(masks, dtype=bool)
    if arr.ndim != 3 or arr.shape[0] == 0:
        raise ValueError(f"masks must be (T, H, W) with T >= 1, got shape {arr.shape}")
    return arr.mean(axis=0, dtype=np.float64).astype(np.float32)


def exclusion_mask(noise: NDArray[np.floating], threshold: float, dilate_px: int = 0) -> NDArray[np.bool_]:
    """Pixels whose activity is >= ``threshold`` (share of frames in [0, 1]), optionally dilated."""
    mask = np.asarray(noise) >= threshold
    if dilate_px > 0 and mask.any():
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * dilate_px + 1, 2 * dilate_px + 1))
        mask = cv2.dilate(mask.astype(np.uint8), k).astype(bool)
    return mask


def mask_polygons(
    mask: NDArray[np.bool_], sensor: SensorConfig, max_polygons: int = 64, epsilon_px: float = 1.0, min_area_px: float = 4.0
) -> list[list[tuple[float, float]]]:
    """Outline a boolean (H, W) mask as polygons in metres (for ``ExclusionParams.polygons_m``).

    The mask is grown by one pixel so that the outline (through boundary pixel centres) covers
    the masked pixels; outlines are simplified by ``epsilon_px`` (Douglas-Peucker) and the
    ``max_polygons`` largest (area >= ``min_area_px``) are kept. Holes are not represented.
    """
    m = np.asarray(mask, dtype=np.uint8)
    if not m.any():
        return []
    grown = np.asarray(cv2.dilate(m, np.ones((3, 3), np.uint8)), np.uint8)
    contours, _ = cv2.findContours(grown, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contours = sorted(contours, key=cv2.contourArea, reverse=True)[:max_polygons]
    out: list[list[tuple[float, float]]] = []
    for c in contours:
        if cv2.contourArea(c) < min_area_px:
            continue
        approx = cv2.approxPolyDP(c, epsilon_px, True).reshape(-1, 2)
        if approx.shape[0] < 3:
            continue
        xs = sensor.fov_x[0] + (approx[:, 0] + 0.5) * sensor.pixel_size
        ys = sensor.fov_y[0] + (approx[:, 1] + 0.5) * sensor.pixel_size
        out.append([(round(float(x), 4), round(float(y), 4)) for x, y in zip(xs, ys, strict=True)])
    return out


def heatmap(values: NDArray[np.floating], vmax: float | None = None) -> NDArray[np.uint8]:
    """(H, W) non-negative values -> (H, W, 3) RGB inferno colours (0 black, vmax bright)."""
    v = np.asarray(values, dtype=np.float64)
    top = float(v.max()) if vmax is None else float(vmax)
    scaled = np.clip(v / top, 0.0, 1.0) if top > 0 else np.zeros_like(v)
    bgr = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
    return np.ascontiguousarray(bgr[..., ::-1])


def compose_image(
    raw: NDArray[np.uint8] | None,
    layers: LayerImages | None,
    visible: frozenset[str] | set[str],
    noise: NDArray[np.floating] | None = None,
    exclusion: NDArray[np.bool_] | None = None,
    shape: tuple[int, int] | None = None,
) -> NDArray[np.uint8]:
    """Blend the visible image layers into one (H, W, 3) RGB image in sensor orientation.

    Order: raw grayscale (or black) -> noise map (replaces the base where shown) -> Otsu mask
    (translucent yellow) -> PaTS bands (red persistent, blue transient, as in Fig. 6) -> exclusion
    preview (translucent violet). Row 0 is nearest the sensor; flip with `to_texture` for display.
    """
    if raw is not None and layers is not None and table_path(visible, noise, exclusion):
        # the common case (raw frame + Otsu / PaTS layers): one table look-up per pixel, the
        # table made by the float blend below, so the result is the same to the bit
        code = np.asarray(layers.otsu_mask, bool).view(np.uint8) * np.uint8(CODE_OTSU)
        code |= np.asarray(layers.red_mask, bool).view(np.uint8) * np.uint8(CODE_RED)
        code |= np.asarray(layers.blue_mask, bool).view(np.uint8) * np.uint8(CODE_BLUE)
        return compose_code(raw, code, visible)
    return _compose_float(raw, layers, visible, noise, exclusion, shape)


# bits of a layer code (the same as `app.viz.adapt`'s BIT_OTSU / BIT_RED / BIT_BLUE)
CODE_OTSU, CODE_RED, CODE_BLUE = 1, 2, 4


def table_path(
    visible: frozenset[str] | set[str], noise: NDArray[np.floating] | None = None, exclusion: NDArray[np.bool_] | None = None
) -> bool:
    """Whether `compose_code` gives `compose_image`'s result (raw shown, no noise / exclusion)."""
    return "raw" in visible and (noise is None or "noise_map" not in visible) and (
        exclusion is None or "exclusion" not in visible
    )


def compose_code(raw: NDArray[np.uint8], code: NDArray[np.uint8], visible: frozenset[str] | set[str]) -> NDArray[np.uint8]:
    """`compose_image` for the raw frame with the Otsu / PaTS layers given as one layer code
    (H, W) uint8 (bits `CODE_OTSU`, `CODE_RED`, `CODE_BLUE`; others ignored): (H, W, 3) RGB."""
    lut = _layer_lut("otsu" in visible, "pats" in visible)
    idx = np.bitwise_and(code, 7, dtype=np.uint16)
    idx <<= 8
    idx |= raw
    return np.take(lut, idx, axis=0)


@functools.lru_cache(maxsize=8)
def _layer_lut(otsu: bool, pats: bool) -> NDArray[np.uint8]:
    """(8 * 256, 3) RGB for (code << 8 | gray)."""
    code = np.arange(8, dtype=np.uint8)[:, None]
    raw = np.tile(np.arange(256, dtype=np.uint8), (8, 1))
    grid = LayerImages(
        otsu_mask=np.broadcast_to((code & CODE_OTSU) > 0, raw.shape),
        red_mask=np.broadcast_to((code & CODE_RED) > 0, raw.shape),
        blue_mask=np.broadcast_to((code & CODE_BLUE) > 0, raw.shape),
    )
    vis = {"raw"} | ({"otsu"} if otsu else set()) | ({"pats"} if pats else set())
    lut = _compose_float(raw, grid, vis, None, None, None).reshape(8 * 256, 3)
    lut.setflags(write=False)
    return lut


def _compose_float(
    raw: NDArray[np.uint8] | None,
    layers: LayerImages | None,
    visible: frozenset[str] | set[str],
    noise: NDArray[np.floating] | None,
    exclusion: NDArray[np.bool_] | None,
    shape: tuple[int, int] | None,
) -> NDArray[np.uint8]:
    if raw is not None:
        h, w = raw.shape
    elif layers is not None:
        h, w = layers.red_mask.shape
    elif noise is not None:
        h, w = noise.shape
    elif shape is not None:
        h, w = shape
    else:
        raise ValueError("compose_image needs at least one of raw, layers, noise or shape")
    if "raw" in visible and raw is not None:
        out = np.repeat(raw[:, :, None], 3, axis=2).astype(np.float32)
    else:
        out = np.zeros((h, w, 3), np.float32)
    if "noise_map" in visible and noise is not None:
        hm = heatmap(noise).astype(np.float32)
        active = (np.asarray(noise) > 0)[..., None]
        out = np.where(active, 0.25 * out + 0.75 * hm, out)
    if layers is not None:
        if "otsu" in visible:
            _blend(out, layers.otsu_mask, COLOR_OTSU, 0.45)
        if "pats" in visible:
            _blend(out, layers.blue_mask, COLOR_BLUE_BAND, 0.8)
            _blend(out, layers.red_mask, COLOR_RED_BAND, 0.8)
    if "exclusion" in visible and exclusion is not None:
        _blend(out, exclusion, COLOR_EXCLUSION, 0.55)
    return np.clip(out, 0, 255).astype(np.uint8)


def _blend(out: NDArray[np.float32], mask: NDArray[np.bool_], color: RGB, alpha: float) -> None:
    m = np.asarray(mask, dtype=bool)
    if m.any():
        out[m] = (1 - alpha) * out[m] + alpha * np.asarray(color, np.float32)


def to_texture(rgb: NDArray[np.uint8], max_width: int | None = None) -> NDArray[np.uint8]:
    """Sensor-orientation image -> texture for the scene's image plane.

    viser draws image row 0 at the small-y edge of the plane, which is where the sensor's row 0
    (nearest) belongs, so no flip is needed (checked in a browser screenshot). ``max_width``
    downsamples (area interpolation) for smaller replays.
    """
    if max_width is not None and rgb.shape[1] > max_width:
        scale = max_width / rgb.shape[1]
        small = cv2.resize(rgb, (max_width, max(1, round(rgb.shape[0] * scale))), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(small, dtype=np.uint8)
    return np.ascontiguousarray(rgb)
