"""Two runs overlaid on one map (pure): run A (the run shown) and run B at the same frame, each
in its own colour (`COLOR_A`, `COLOR_B`) instead of per-track colours, B's tracks as points
with their trails, velocity arrows and ``B <id>`` labels; all labels laid out together.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from app.viz import draw, layout

COLOR_A: draw.RGB = (255, 165, 40)  # amber
COLOR_B: draw.RGB = (80, 200, 255)  # sky blue


def _recolour(seg: draw.Segments, rgb: draw.RGB) -> draw.Segments:
    """Same segments, brightness kept (trails fade), in colour ``rgb``."""
    if seg.n == 0:
        return seg
    w = seg.colors.astype(np.float64).max(axis=2, keepdims=True) / 255.0
    return draw.Segments(seg.points, (np.asarray(rgb, np.float64) * w).astype(np.uint8))


def overlay(
    sd: draw.SceneDraw,
    frame_a: draw.FrameView,
    frame_b: draw.FrameView | None,
    history_b: Sequence[draw.FrameView],
    upto_b: int,
    trail_seconds: float,
    px_per_m: float,
    font_scale: float = 1.0,
    bounds: tuple[float, float, float, float] | None = None,
) -> draw.SceneDraw:
    """``sd`` (run A's frame) with A in `COLOR_A` and run B's ``frame_b`` added in `COLOR_B`
    (segments ``compare_trails``, ``compare_arrows``; points ``compare``; labels ``b<id>``)."""
    segments = dict(sd.segments)
    points = dict(sd.points)
    segments["trails"] = _recolour(sd.segments["trails"], COLOR_A)
    arrows = _recolour(sd.arrows, COLOR_A)
    arrow_colors = arrows.colors[:, 0, :] if arrows.n else np.zeros((0, 3), np.uint8)
    tracks_b = frame_b.tracks if frame_b is not None else ()
    if frame_b is not None and tracks_b:
        hist = draw.track_histories(history_b, upto_b, trail_seconds)
        trails_b = draw.trail_segments(hist, {}, trail_seconds, color=COLOR_B)
        xy = np.asarray([[t.x, t.y] for t in tracks_b], np.float64)
        vel = np.asarray([[t.vx, t.vy] for t in tracks_b], np.float64)
        z = np.full((len(tracks_b), 1), draw.Z_TRACKS)
        moving = np.hypot(vel[:, 0], vel[:, 1]) > 0.02
        seg = np.stack([np.concatenate([xy, z], 1), np.concatenate([xy + vel, z], 1)], 1)[moving].astype(np.float32)
        arrows_b = draw.Segments(seg, np.broadcast_to(np.asarray(COLOR_B, np.uint8), seg.shape).copy())
        if bounds is not None:
            trails_b, arrows_b = draw.clip(trails_b, bounds), draw.clip(arrows_b, bounds)
        segments["compare_trails"] = draw.concat_segments([trails_b, arrows_b])
        points["compare"] = draw.Points(
            np.concatenate([xy, z], 1).astype(np.float32),
            np.broadcast_to(np.asarray(COLOR_B, np.uint8), (len(tracks_b), 3)).copy(),
        )
        pts_a = [[t.x, t.y] for t in frame_a.tracks]
        if pts_a:
            za = np.full((len(pts_a), 1), draw.Z_TRACKS)
            points["compare_a"] = draw.Points(
                np.concatenate([np.asarray(pts_a, np.float64), za], 1).astype(np.float32),
                np.broadcast_to(np.asarray(COLOR_A, np.uint8), (len(pts_a), 3)).copy(),
            )
        else:
            points["compare_a"] = draw.empty_points()
    else:
        segments["compare_trails"] = draw.empty_segments()
        points["compare"] = draw.empty_points()
        points["compare_a"] = draw.empty_points()

    # every label (A's "A <id> ...", B's "B <id>") laid out together, A first
    a_sorted = sorted(frame_a.tracks, key=lambda t: t.id)
    a_text = {lab.key: lab.text for lab in sd.labels}
    anchors = [(t.x, t.y) for t in a_sorted] + [(t.x, t.y) for t in sorted(tracks_b, key=lambda t: t.id)]
    texts = [f"A {a_text.get(f't{t.id}', f'ID {t.id}')}" for t in a_sorted] + [
        f"B ID {t.id}" for t in sorted(tracks_b, key=lambda t: t.id)
    ]
    keys = [f"t{t.id}" for t in a_sorted] + [f"b{t.id}" for t in sorted(tracks_b, key=lambda t: t.id)]
    spots = layout.layout_labels(anchors, texts, px_per_m, font_scale)
    labels = tuple(draw.Label(key=k, text=txt, x=s.x, y=s.y) for k, txt, s in zip(keys, texts, spots, strict=True))
    leaders = [(s.track, layout.leader_end(s)) for s in spots if s.moved]
    segments["label_leaders"] = (
        draw.concat_segments([draw._seg_list(leaders, draw.COLOR_LEADER, draw.Z_TRACKS)]) if leaders else draw.empty_segments()
    )
    return draw.SceneDraw(segments, points, arrows, arrow_colors, labels)


def without_compare(sd: draw.SceneDraw) -> draw.SceneDraw:
    """``sd`` with run B's layers empty (so a comparison that ended leaves nothing drawn)."""
    segments = {**sd.segments, "compare_trails": draw.empty_segments()}
    points = {**sd.points, "compare": draw.empty_points(), "compare_a": draw.empty_points()}
    return draw.SceneDraw(segments, points, sd.arrows, sd.arrow_colors, sd.labels)
