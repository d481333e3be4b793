"""Pure draw-data functions: a frame's results -> arrays the viser scene draws.

Nothing here touches viser or the network: every function turns results (a `FrameView`, the
dashboard's light copy of a `pipeline.types.FrameResult` or of a stored per-frame result) into
numpy arrays of line segments, points, arrows and colours, and RGB images. `app.viz.scene` only
copies these arrays into scene handles, so everything drawn is testable without a browser.

Coordinates are the sensor's top-down metric frame: x to the right, y away from the sensor,
metres, the sensor at the origin. Scene z is "up" out of the map; image layers lie at z = 0 and
vector layers slightly above them (see `Z_*`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from app.viz import images, layout
from pipeline.config import SensorConfig

# Heights (m) above the image plane, so that later layers draw over earlier ones.
Z_IMAGE = 0.0
Z_BOXES = 0.002
Z_TRACKS = 0.004
Z_LABELS = 0.01

# the image layers live in app/viz/images.py; their names stay importable from here
RGB = images.RGB
LayerImages = images.LayerImages
COLOR_RED_BAND = images.COLOR_RED_BAND
COLOR_BLUE_BAND = images.COLOR_BLUE_BAND
COLOR_OTSU = images.COLOR_OTSU
COLOR_EXCLUSION = images.COLOR_EXCLUSION
noise_map = images.noise_map
exclusion_mask = images.exclusion_mask
mask_polygons = images.mask_polygons
heatmap = images.heatmap
compose_image = images.compose_image
table_path = images.table_path
compose_code = images.compose_code
_layer_lut = images._layer_lut
_compose_float = images._compose_float
_blend = images._blend
to_texture = images.to_texture

COLOR_RED_BOX: RGB = (255, 80, 80)
COLOR_OCCLUSION: RGB = (255, 160, 0)
COLOR_CANDIDATE: RGB = (0, 220, 220)
COLOR_DETECTION: RGB = (255, 255, 255)
COLOR_LIVE_RED_DETECTION: RGB = (255, 120, 200)  # a live red cluster (standing walker)
COLOR_PREDICTION: RGB = (255, 0, 255)
COLOR_GT: RGB = (60, 255, 90)
COLOR_SELECTED: RGB = (255, 255, 0)
COLOR_LEADER: RGB = (200, 200, 200)
LABEL_COLORS: dict[str, RGB] = {
    "pedestrian": (120, 160, 255),  # green is ground truth's only
    "noise": (150, 150, 150),
    "unsure": (255, 170, 0),
}
PALETTE: tuple[RGB, ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (197, 176, 213),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (188, 189, 34),
    (23, 190, 207),
    (255, 187, 120),
)

IMAGE_LAYERS = ("raw", "pats", "otsu", "noise_map", "exclusion")
VECTOR_LAYERS = (
    "red_boxes",
    "occlusion",
    "candidates",
    "detections",
    "ids",
    "trails",
    "velocity",
    "predictions",
    "ground_truth",
)
ALL_LAYERS = IMAGE_LAYERS + VECTOR_LAYERS
LAYER_TITLES: dict[str, str] = {
    "raw": "Raw frame (grayscale)",
    "pats": "PaTS bands (red/blue)",
    "otsu": "Otsu mask",
    "noise_map": "Noise map",
    "exclusion": "Exclusion mask preview",
    "red_boxes": "Red-cluster boxes",
    "occlusion": "Occlusion boxes",
    "candidates": "Candidate clusters",
    "detections": "Detections",
    "ids": "Track IDs",
    "trails": "Trails",
    "velocity": "Velocity arrows",
    "predictions": "Predicted +1 s (95 % circle)",
    "ground_truth": "Ground truth",
}
DEFAULT_ON = frozenset(
    {
        "raw",
        "pats",
        "red_boxes",
        "occlusion",
        "candidates",
        "detections",
        "ids",
        "trails",
        "velocity",
        "predictions",
        "ground_truth",
    }
)
PRESENTER_ON = frozenset({"raw", "pats", "ids", "trails", "predictions"})


@dataclass(frozen=True)
class TrackView:
    """One track at one frame: id, position (m), velocity (m/s), status ("confirmed"/"coasting")."""

    id: int
    x: float
    y: float
    vx: float
    vy: float
    status: str = "confirmed"

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)


@dataclass(frozen=True)
class FrameView:
    """The vector content of one frame's result, as the dashboard draws it.

    Boxes are (K, 4) float arrays of [x0, y0, x1, y1] in metres (pixel edges); ``detections`` is
    (N, 2) [x, y] m, ``red_detection`` (N,) bool marks the ones from live red clusters
    (detect.liveness.red_detections); ``predictions`` maps track id -> (x, y) m at t + horizon; ``gt`` is (G, 3)
    [id, x, y] of visible ground-truth pedestrians (empty when the session has none).
    """

    index: int
    t: float
    detections: NDArray[np.float64] = field(repr=False)
    tracks: tuple[TrackView, ...] = ()
    predictions: Mapping[int, tuple[float, float]] = field(default_factory=dict)
    red_boxes: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)), repr=False)
    occlusion_boxes: NDArray[np.float64] = field(
        default_factory=lambda: np.zeros((0, 4)), repr=False
    )
    candidate_boxes: NDArray[np.float64] = field(
        default_factory=lambda: np.zeros((0, 4)), repr=False
    )
    gt: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    red_detection: NDArray[np.bool_] | None = field(default=None, repr=False)
    #: track id -> the +1 s forecast's spread (m, 1-sigma per axis) when the predictor gives one
    prediction_sigma: Mapping[int, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Segments:
    """Line segments: points (N, 2, 3) float32 m, colors (N, 2, 3) uint8."""

    points: NDArray[np.float32] = field(repr=False)
    colors: NDArray[np.uint8] = field(repr=False)

    @property
    def n(self) -> int:
        return int(self.points.shape[0])


@dataclass(frozen=True)
class Points:
    """Points: points (N, 3) float32 m, colors (N, 3) uint8."""

    points: NDArray[np.float32] = field(repr=False)
    colors: NDArray[np.uint8] = field(repr=False)

    @property
    def n(self) -> int:
        return int(self.points.shape[0])


@dataclass(frozen=True)
class Label:
    """A text label at (x, y) m; ``key`` is stable across frames (e.g. "t12")."""

    key: str
    text: str
    x: float
    y: float


@dataclass(frozen=True)
class SceneDraw:
    """Everything one frame draws besides the image: one entry per vector layer.

    ``segments`` keys: red_boxes, occlusion, candidates, trails, predictions, ground_truth,
    selected; ``points`` keys: detections, predictions, ground_truth; ``arrows``: velocity
    arrows (N, 2, 3) with colours (N, 3); ``labels``: track IDs.
    """

    segments: dict[str, Segments]
    points: dict[str, Points]
    arrows: Segments
    arrow_colors: NDArray[np.uint8] = field(repr=False)
    labels: tuple[Label, ...] = ()


def empty_segments() -> Segments:
    return Segments(np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8))


def empty_points() -> Points:
    return Points(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8))


def track_color(track_id: int, label: str | None = None) -> RGB:
    """Colour of a track: its label's colour when labelled, else a stable palette colour."""
    if label is not None and label in LABEL_COLORS:
        return LABEL_COLORS[label]
    return PALETTE[(track_id - 1) % len(PALETTE)]


def pixel_box_to_m(col0: int, row0: int, col1: int, row1: int, sensor: SensorConfig) -> tuple[float, float, float, float]:
    """Inclusive pixel box -> [x0, y0, x1, y1] metres at the pixel edges."""
    px = sensor.pixel_size
    return (
        sensor.fov_x[0] + col0 * px,
        sensor.fov_y[0] + row0 * px,
        sensor.fov_x[0] + (col1 + 1) * px,
        sensor.fov_y[0] + (row1 + 1) * px,
    )


def box_segments(boxes: NDArray[np.float64], color: RGB, z: float = Z_BOXES) -> Segments:
    """(K, 4) [x0, y0, x1, y1] boxes -> 4K outline segments at height z."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if b.shape[0] == 0:
        return empty_segments()
    x0, y0, x1, y1 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    corners = np.stack(
        [np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1), np.stack([x0, y1], 1)],
        axis=1,
    )  # (K, 4, 2)
    start = corners
    end = np.roll(corners, -1, axis=1)
    seg = np.stack([start, end], axis=2).reshape(-1, 2, 2)
    pts = np.concatenate([seg, np.full((seg.shape[0], 2, 1), z)], axis=2).astype(np.float32)
    cols = np.broadcast_to(np.asarray(color, np.uint8), pts.shape).copy()
    return Segments(pts, cols)


def circle_segments(
    centers: NDArray[np.float64], radius: float, colors: NDArray[np.uint8], n: int = 24, z: float = Z_TRACKS
) -> Segments:
    """Circles of ``radius`` m around (K, 2) centres as n-gon outlines; colors (K, 3)."""
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 2)
    if c.shape[0] == 0:
        return empty_segments()
    a = np.linspace(0.0, 2 * math.pi, n + 1)
    ring = np.stack([np.cos(a), np.sin(a)], 1) * radius  # (n+1, 2)
    loops = c[:, None, :] + ring[None, :, :]  # (K, n+1, 2)
    seg = np.stack([loops[:, :-1], loops[:, 1:]], axis=2).reshape(-1, 2, 2)
    pts = np.concatenate([seg, np.full((seg.shape[0], 2, 1), z)], axis=2).astype(np.float32)
    col = np.repeat(np.asarray(colors, np.uint8).reshape(-1, 3), n, axis=0)
    return Segments(pts, np.repeat(col[:, None, :], 2, axis=1))


def concat_segments(parts: Sequence[Segments]) -> Segments:
    parts = [p for p in parts if p.n]
    if not parts:
        return empty_segments()
    return Segments(
        np.concatenate([p.points for p in parts]), np.concatenate([p.colors for p in parts])
    )


def track_histories(
    frames: Sequence[FrameView], upto: int, seconds: float
) -> dict[int, NDArray[np.float64]]:
    """Positions of every track over the last ``seconds`` up to frame position ``upto``.

    Returns track id -> (N, 3) [t, x, y] oldest first, only for tracks present at ``upto``;
    a track's history stops at its earliest frame within the window.
    """
    if not frames or upto < 0:
        return {}
    upto = min(upto, len(frames) - 1)
    now = frames[upto]
    live = {tr.id for tr in now.tracks}
    out: dict[int, list[tuple[float, float, float]]] = {tid: [] for tid in live}
    i = upto
    while i >= 0 and now.t - frames[i].t <= seconds + 1e-9:
        for tr in frames[i].tracks:
            if tr.id in out:
                out[tr.id].append((frames[i].t, tr.x, tr.y))
        i -= 1
    return {tid: np.asarray(rows[::-1], dtype=np.float64).reshape(-1, 3) for tid, rows in out.items()}


def trail_segments(
    histories: Mapping[int, NDArray[np.float64]],
    labels: Mapping[int, str],
    seconds: float,
    z: float = Z_TRACKS,
    max_gap_s: float = 0.6,
    color: RGB | None = None,
) -> Segments:
    """Polyline segments of each history, fading from the track colour (now) to dark (oldest).

    Consecutive points more than ``max_gap_s`` apart are not joined (a gap is never drawn as
    motion). ``color`` overrides the track colours (ground truth's green).
    """
    parts: list[Segments] = []
    for tid, h in histories.items():
        if h.shape[0] < 2:
            continue
        t_now = h[-1, 0]
        keep = np.diff(h[:, 0]) <= max_gap_s
        if not keep.any():
            continue
        xy = h[:, 1:3]
        seg = np.stack([xy[:-1], xy[1:]], axis=1)[keep]
        pts = np.concatenate([seg, np.full((seg.shape[0], 2, 1), z)], axis=2).astype(np.float32)
        age = np.stack([t_now - h[:-1, 0], t_now - h[1:, 0]], axis=1)[keep]
        w = np.clip(1.0 - age / max(seconds, 1e-6), 0.15, 1.0)[..., None]
        base = color if color is not None else track_color(tid, labels.get(tid))
        col = (np.asarray(base, np.float64) * w).astype(np.uint8)
        parts.append(Segments(pts, col))
    return concat_segments(parts)


def scene_draw(
    frame: FrameView,
    history: Sequence[FrameView],
    upto: int,
    labels: Mapping[int, str],
    trail_seconds: float = 3.0,
    tolerance_m: float = 0.3,
    velocity_horizon_s: float = 1.0,
    selected: int | None = None,
    gt_history: Mapping[int, NDArray[np.float64]] | None = None,
    show_label_names: bool = True,
    px_per_m: float = 90.0,
    font_scale: float = 1.0,
    bounds: tuple[float, float, float, float] | None = None,
) -> SceneDraw:
    """All vector layers of one frame.

    Parameters
    ----------
    frame: the frame to draw. history / upto: the run's frames and this frame's position in
    them (for trails). labels: track id -> "pedestrian" | "noise" | "unsure". trail_seconds:
    trail length (s). tolerance_m: radius of the circle around predicted positions (m).
    velocity_horizon_s: arrows end where the track would be after this many seconds (m/s * s).
    selected: highlighted track id. gt_history: ground-truth id -> (N, 3) [t, x, y] for GT trails.
    px_per_m / font_scale: the map scale on screen and the labels' font scale, for laying the
    track labels out without overlap (`app.viz.layout`). bounds: (x0, y0, x1, y1) m, the field
    of view: trails, arrows and prediction marks are clipped to it. A prediction with a
    ``sigma_m`` spread (``frame.prediction_sigma``) gets a circle of 2.45 sigma (about 95 % of
    true positions inside), else the fixed ``tolerance_m``.
    """
    segments: dict[str, Segments] = {
        "red_boxes": box_segments(frame.red_boxes, COLOR_RED_BOX),
        "occlusion": box_segments(frame.occlusion_boxes, COLOR_OCCLUSION),
        "candidates": box_segments(frame.candidate_boxes, COLOR_CANDIDATE, z=Z_BOXES * 1.5),
    }
    points: dict[str, Points] = {}
    det = np.asarray(frame.detections, np.float64).reshape(-1, 2)
    det_rgb = np.broadcast_to(np.asarray(COLOR_DETECTION, np.uint8), (det.shape[0], 3)).copy()
    if frame.red_detection is not None and frame.red_detection.shape == (det.shape[0],):
        det_rgb[frame.red_detection] = COLOR_LIVE_RED_DETECTION
    points["detections"] = Points(
        np.concatenate([det, np.full((det.shape[0], 1), Z_TRACKS)], 1).astype(np.float32),
        det_rgb,
    )

    segments["trails"] = trail_segments(track_histories(history, upto, trail_seconds), labels, trail_seconds)

    tracks = frame.tracks
    if tracks:
        xy = np.asarray([[tr.x, tr.y] for tr in tracks], np.float64)
        vel = np.asarray([[tr.vx, tr.vy] for tr in tracks], np.float64)
        cols = np.asarray([track_color(tr.id, labels.get(tr.id)) for tr in tracks], np.uint8)
        start = np.concatenate([xy, np.full((len(tracks), 1), Z_TRACKS)], 1)
        end = np.concatenate([xy + vel * velocity_horizon_s, np.full((len(tracks), 1), Z_TRACKS)], 1)
        moving = np.hypot(vel[:, 0], vel[:, 1]) * velocity_horizon_s > 0.02
        arrows = Segments(
            np.stack([start, end], 1)[moving].astype(np.float32),
            np.repeat(cols[moving][:, None, :], 2, axis=1),
        )
        arrow_colors = cols[moving]
    else:
        arrows, arrow_colors = empty_segments(), np.zeros((0, 3), np.uint8)

    pred_ids = [tr.id for tr in tracks if tr.id in frame.predictions]
    if pred_ids:
        pxy = np.asarray([frame.predictions[i] for i in pred_ids], np.float64)
        txy = np.asarray([[tr.x, tr.y] for tr in tracks if tr.id in frame.predictions], np.float64)
        pcol = np.broadcast_to(np.asarray(COLOR_PREDICTION, np.uint8), (len(pred_ids), 3)).copy()
        link = np.stack(
            [
                np.concatenate([txy, np.full((len(pred_ids), 1), Z_TRACKS)], 1),
                np.concatenate([pxy, np.full((len(pred_ids), 1), Z_TRACKS)], 1),
            ],
            1,
        ).astype(np.float32)
        link_seg = Segments(link, (np.repeat(pcol[:, None, :], 2, axis=1) * 0.6).astype(np.uint8))
        radii = [prediction_radius(frame.prediction_sigma.get(i), tolerance_m) for i in pred_ids]
        circles = [circle_segments(pxy[k : k + 1], r, pcol[k : k + 1]) for k, r in enumerate(radii)]
        segments["predictions"] = concat_segments([link_seg, *circles])
        points["predictions"] = Points(
            np.concatenate([pxy, np.full((len(pred_ids), 1), Z_TRACKS)], 1).astype(np.float32), pcol
        )
    else:
        segments["predictions"] = empty_segments()
        points["predictions"] = empty_points()

    gt = np.asarray(frame.gt, np.float64).reshape(-1, 3)
    gcol = np.broadcast_to(np.asarray(COLOR_GT, np.uint8), (gt.shape[0], 3)).copy()
    gt_parts = [circle_segments(gt[:, 1:3], 0.15, gcol, n=12)]
    if gt_history:
        gt_parts.append(
            trail_segments(gt_history, {}, trail_seconds, color=COLOR_GT)
        )
    segments["ground_truth"] = concat_segments(gt_parts)
    points["ground_truth"] = Points(
        np.concatenate([gt[:, 1:3], np.full((gt.shape[0], 1), Z_TRACKS)], 1).astype(np.float32), gcol
    )

    sel = [tr for tr in tracks if tr.id == selected]
    segments["selected"] = (
        circle_segments(
            np.asarray([[sel[0].x, sel[0].y]]), 0.45, np.asarray([COLOR_SELECTED], np.uint8), n=32
        )
        if sel
        else empty_segments()
    )

    ordered = sorted(tracks, key=lambda tr: tr.id)
    texts = [_label_text(tr, labels.get(tr.id), show_label_names) for tr in ordered]
    spots = layout.layout_labels([(tr.x, tr.y) for tr in ordered], texts, px_per_m, font_scale)
    labels_out = tuple(
        Label(key=f"t{tr.id}", text=text, x=spot.x, y=spot.y) for tr, text, spot in zip(ordered, texts, spots, strict=True)
    )
    leaders = [(spot.track, layout.leader_end(spot)) for spot in spots if spot.moved]
    segments["label_leaders"] = _seg_list(leaders, COLOR_LEADER, Z_TRACKS) if leaders else empty_segments()
    if bounds is not None:
        for key in ("trails", "predictions", "ground_truth"):
            segments[key] = clip(segments[key], bounds)
        arrows = clip(arrows, bounds)
        arrow_colors = arrows.colors[:, 0, :] if arrows.n else np.zeros((0, 3), np.uint8)
        pts = points["predictions"]
        inside = _inside(pts.points, bounds)
        points["predictions"] = Points(pts.points[inside], pts.colors[inside])
    return SceneDraw(segments, points, arrows, arrow_colors, labels_out)


def prediction_radius(sigma_m: float | None, tolerance_m: float = 0.3) -> float:
    """Radius (m) of a +1 s prediction's circle: 2.45 sigma_m (a 2-D Gaussian holds the true
    position inside with ~95 % probability), kept within 0.05-2.5 m; ``tolerance_m`` without a
    spread."""
    if sigma_m is None or not math.isfinite(sigma_m) or sigma_m <= 0:
        return tolerance_m
    return float(min(max(2.45 * sigma_m, 0.05), 2.5))


def clip(seg: Segments, bounds: tuple[float, float, float, float]) -> Segments:
    """``seg`` cut to the rectangle ``bounds`` (x0, y0, x1, y1) m."""
    if seg.n == 0:
        return seg
    pts, cols = layout.clip_segments(seg.points, seg.colors, bounds)
    return Segments(pts, cols)


def _inside(p: NDArray[np.float32], bounds: tuple[float, float, float, float]) -> NDArray[np.bool_]:
    x0, y0, x1, y1 = bounds
    return (p[:, 0] >= x0) & (p[:, 0] <= x1) & (p[:, 1] >= y0) & (p[:, 1] <= y1)


def fov_bounds(sensor: SensorConfig) -> tuple[float, float, float, float]:
    """The map's rectangle (x0, y0, x1, y1) m: the image's extent."""
    w, h, centre = image_placement(sensor)
    return (centre[0] - w / 2, centre[1] - h / 2, centre[0] + w / 2, centre[1] + h / 2)


def _label_text(tr: TrackView, label: str | None, show_label_names: bool) -> str:
    text = f"ID {tr.id}"
    if show_label_names and label:
        text += f" · {label}"
    if tr.status == "coasting":
        text += " (coast)"
    return text


def pick_track(
    ray_origin: Sequence[float],
    ray_direction: Sequence[float],
    tracks: Sequence[TrackView],
    max_distance_m: float = 0.5,
) -> int | None:
    """The track nearest to where a click ray meets the map plane z = 0, or None.

    ``ray_origin``/``ray_direction``: 3-vectors in scene coordinates (metres). Returns the id of
    the nearest track within ``max_distance_m`` of the hit point.
    """
    hit = ray_plane_hit(ray_origin, ray_direction)
    if hit is None or not tracks:
        return None
    d = [math.hypot(tr.x - hit[0], tr.y - hit[1]) for tr in tracks]
    k = int(np.argmin(d))
    return tracks[k].id if d[k] <= max_distance_m else None


def ray_plane_hit(ray_origin: Sequence[float], ray_direction: Sequence[float]) -> tuple[float, float] | None:
    """(x, y) where a ray meets z = 0, or None when it is parallel or points away."""
    oz, dz = float(ray_origin[2]), float(ray_direction[2])
    if abs(dz) < 1e-9:
        return None
    s = -oz / dz
    if s < 0:
        return None
    return float(ray_origin[0]) + s * float(ray_direction[0]), float(ray_origin[1]) + s * float(
        ray_direction[1]
    )


def image_placement(sensor: SensorConfig) -> tuple[float, float, tuple[float, float, float]]:
    """(render_width, render_height, centre position) of the image plane in metres."""
    w = sensor.fov_x[1] - sensor.fov_x[0]
    h = sensor.fov_y[1] - sensor.fov_y[0]
    c = ((sensor.fov_x[0] + sensor.fov_x[1]) / 2, (sensor.fov_y[0] + sensor.fov_y[1]) / 2, Z_IMAGE)
    return w, h, c


def grid_segments(sensor: SensorConfig, step_m: float = 0.5, color: RGB = (90, 90, 90)) -> Segments:
    """A metre grid over the field of view (every ``step_m``; whole metres brighter), z just above 0."""
    x0, x1 = sensor.fov_x
    y0, y1 = 0.0, sensor.fov_y[1]
    parts: list[Segments] = []
    for xs in np.arange(math.ceil(x0 / step_m) * step_m, x1 + 1e-9, step_m):
        bright = abs(xs - round(xs)) < 1e-9
        parts.append(_seg_list([((xs, y0), (xs, y1))], (140, 140, 140) if bright else color, 0.001))
    for ys in np.arange(0.0, y1 + 1e-9, step_m):
        bright = abs(ys - round(ys)) < 1e-9
        parts.append(_seg_list([((x0, ys), (x1, ys))], (140, 140, 140) if bright else color, 0.001))
    return concat_segments(parts)


def sensor_marker(size_m: float = 0.15) -> Segments:
    """A small triangle at the origin pointing along +y (the sensor's boresight), plus its FOV edge."""
    s = size_m
    tri = [((-s, -s * 0.6), (s, -s * 0.6)), ((s, -s * 0.6), (0.0, s)), ((0.0, s), (-s, -s * 0.6))]
    return _seg_list(tri, (255, 255, 255), Z_LABELS)


def axis_ticks(sensor: SensorConfig) -> tuple[Label, ...]:
    """Metre labels along the near edge (x) and the left edge (y), plus the axis names."""
    out: list[Label] = []
    for xm in range(math.ceil(sensor.fov_x[0]), math.floor(sensor.fov_x[1]) + 1):
        out.append(Label(key=f"x{xm}", text=f"{xm} m", x=float(xm), y=-0.12))
    for ym in range(1, math.floor(sensor.fov_y[1]) + 1):
        out.append(Label(key=f"y{ym}", text=f"{ym} m", x=sensor.fov_x[0] - 0.3, y=float(ym)))
    # the axis name and the sensor's label sit one row below the metre labels, so they stay
    # apart when presenter mode doubles the font
    out.append(Label(key="xname", text="x (m) →", x=sensor.fov_x[1] - 0.4, y=-0.42))
    out.append(Label(key="yname", text="y (m) ↑", x=sensor.fov_x[0] - 0.35, y=sensor.fov_y[1] + 0.2))
    out.append(Label(key="sensor", text="sensor", x=0.0, y=-0.42))
    return tuple(out)


def _seg_list(pairs: Sequence[tuple[tuple[float, float], tuple[float, float]]], color: RGB, z: float) -> Segments:
    arr = np.asarray(pairs, dtype=np.float64).reshape(-1, 2, 2)
    pts = np.concatenate([arr, np.full((arr.shape[0], 2, 1), z)], axis=2).astype(np.float32)
    return Segments(pts, np.broadcast_to(np.asarray(color, np.uint8), pts.shape).copy())
