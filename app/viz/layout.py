"""Declutter the map (pure): track labels laid out without overlap, overlays clipped to the
field of view.

Labels are drawn in screen pixels (viser labels), so their size in metres depends on the
zoom: `label_box_m` estimates a label's box from its text and the map scale (px per metre),
and `layout_labels` puts each label at the first of a ring of offsets around its track that
overlaps no label placed before it (tracks in ID order, so the layout is stable from frame to
frame), with a leader line from the track when the label is moved off its default spot.
`clip_segments` cuts line segments to a rectangle (Liang-Barsky), so trails, velocity arrows,
prediction links and circles end at the map's edge.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

#: viser's label font at ``font_screen_scale`` 1: px per character and the box height (px)
CHAR_PX = 7.5
LABEL_H_PX = 20.0
LABEL_PAD_PX = 8.0
#: label gap above the track (m) for the default spot
LABEL_LIFT_M = 0.12


@dataclass(frozen=True)
class PlacedLabel:
    """A label's anchor (bottom-centre, m) and box [x0, y0, x1, y1] (m); ``moved`` when it is
    not at its default spot above the track (then a leader line joins it to ``track``)."""

    x: float
    y: float
    box: tuple[float, float, float, float]
    track: tuple[float, float]
    moved: bool


def label_box_m(text: str, px_per_m: float, font_scale: float = 1.0) -> tuple[float, float]:
    """(width, height) in metres of a label showing ``text`` at ``px_per_m`` map scale."""
    s = max(px_per_m, 1e-6)
    w = (len(text) * CHAR_PX + LABEL_PAD_PX) * font_scale / s
    h = LABEL_H_PX * font_scale / s
    return w, h


def _overlaps(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def _offsets(w: float, h: float) -> list[tuple[float, float]]:
    """Anchor offsets from the track to try, nearest first: above (the default), below, right,
    left and the diagonals, then the same ring farther out."""
    out: list[tuple[float, float]] = []
    for ring in (1.0, 2.0, 3.0, 4.5):
        dy = LABEL_LIFT_M + (ring - 1.0) * h * 1.1
        dx = w * 0.5 + LABEL_LIFT_M + (ring - 1.0) * w * 0.6
        out += [
            (0.0, dy),
            (0.0, -dy - h),
            (dx, -h / 2),
            (-dx, -h / 2),
            (dx, dy),
            (-dx, dy),
            (dx, -dy - h),
            (-dx, -dy - h),
        ]
    return out


def layout_labels(
    anchors: Sequence[tuple[float, float]],
    texts: Sequence[str],
    px_per_m: float,
    font_scale: float = 1.0,
) -> list[PlacedLabel]:
    """Non-overlapping spots for labels of tracks at ``anchors`` (m), in the given order (the
    first keeps its default spot above its track). A label that finds no free spot in the rings
    stays at its default spot (it may then overlap)."""
    placed: list[PlacedLabel] = []
    boxes: list[tuple[float, float, float, float]] = []
    for (tx, ty), text in zip(anchors, texts, strict=True):
        w, h = label_box_m(text, px_per_m, font_scale)
        choice: PlacedLabel | None = None
        for k, (dx, dy) in enumerate(_offsets(w, h)):
            ax, ay = tx + dx, ty + dy
            box = (ax - w / 2, ay, ax + w / 2, ay + h)
            if not any(_overlaps(box, b) for b in boxes):
                choice = PlacedLabel(ax, ay, box, (tx, ty), moved=k > 0)
                break
        if choice is None:
            ay = ty + LABEL_LIFT_M
            choice = PlacedLabel(tx, ay, (tx - w / 2, ay, tx + w / 2, ay + h), (tx, ty), moved=False)
        placed.append(choice)
        boxes.append(choice.box)
    return placed


def leader_end(p: PlacedLabel) -> tuple[float, float]:
    """Where a moved label's leader line meets its box: the box point nearest to the track."""
    x0, y0, x1, y1 = p.box
    tx, ty = p.track
    return (min(max(tx, x0), x1), min(max(ty, y0), y1))


def clip_segments(
    points: NDArray[np.float32], colors: NDArray[np.uint8], bounds: tuple[float, float, float, float]
) -> tuple[NDArray[np.float32], NDArray[np.uint8]]:
    """Cut (N, 2, 3) segments to the rectangle ``bounds`` = (x0, y0, x1, y1) m in x / y
    (Liang-Barsky); segments wholly outside are dropped. Colours (N, 2, 3) follow."""
    p = np.asarray(points, np.float64).reshape(-1, 2, 3)
    if p.shape[0] == 0:
        return np.asarray(points, np.float32).reshape(-1, 2, 3), np.asarray(colors, np.uint8).reshape(-1, 2, 3)
    x0, y0, x1, y1 = bounds
    a, b = p[:, 0, :], p[:, 1, :]
    d = b - a
    t0 = np.zeros(len(p))
    t1 = np.ones(len(p))
    keep = np.ones(len(p), bool)
    for pk, qk in (
        (-d[:, 0], a[:, 0] - x0),
        (d[:, 0], x1 - a[:, 0]),
        (-d[:, 1], a[:, 1] - y0),
        (d[:, 1], y1 - a[:, 1]),
    ):
        parallel = np.abs(pk) < 1e-12
        keep &= ~(parallel & (qk < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.where(parallel, 0.0, qk / np.where(parallel, 1.0, pk))
        enter = ~parallel & (pk < 0)
        leave = ~parallel & (pk > 0)
        t0 = np.where(enter, np.maximum(t0, r), t0)
        t1 = np.where(leave, np.minimum(t1, r), t1)
    keep &= t0 <= t1
    new_a = a + d * t0[:, None]
    new_b = a + d * t1[:, None]
    out = np.stack([new_a, new_b], axis=1)[keep].astype(np.float32)
    return out, np.asarray(colors, np.uint8).reshape(-1, 2, 3)[keep]


def px_per_m_for(width_px: int, height_px: int, panel_px: int, span_x_m: float, span_y_m: float) -> float:
    """The map scale (px per metre) of a canvas fitted as `app.viz.scene.fit_camera` fits it."""
    usable = max(1.0, float(width_px - panel_px))
    return max(1.0, min(usable / span_x_m, float(height_px) / span_y_m) / 1.02)

