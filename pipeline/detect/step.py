"""The detection front-end as one pure per-frame step, and a thin stateful wrapper.

Order of operations in one frame (dissertation section III.C, notes.md "Detection details"):

1. blur (Gaussian, sigma 7 px) and Otsu -> ``otsu_mask`` (with ``preprocess.faint_ratio`` > 0,
   off in the dissertation, plus the isolated faint echoes of `preprocess.faint_echoes`);
   near-field pixels zeroed -> ``foreground``; the noise-map counters add ``foreground``;
2. cluster-aware hold: a red cluster of the previous frame with >= 60 % of its pixels in
   ``foreground`` now has none of its pixels decremented;
3. occlusion masking of the score update: the foreground used for scoring is zeroed inside the
   previous frame's occlusion boxes, except inside the red clusters' own bounding boxes (the
   reflector itself keeps being scored); ``occlusion.mask_scores=False`` skips this (the
   candidate-only variant);
4. PaTS update (+1 / -1 in [0, score_max]), then the ID-protection cap (s <= 4 in discs of
   ``protect_radius_m`` around ``protected_xy``); red band s >= 5, blue band 1..4;
5. DBSCAN of red pixels in metres (eps 0.15 m, min_samples 15) and the oriented-extent test
   (>= 0.3 m) -> red clusters; their occlusion boxes (nested suppression);
6. candidate pixels: blue band minus the red rim (20 px), red and occlusion boxes and the
   static exclusion mask; DBSCAN of candidates; with ``split.enabled`` (off in the
   dissertation) each candidate is split at the density peaks of the blurred image
   (`pipeline.detect.split`: merged pedestrians); the extent test (>= 0.2 m);
7. consolidation of candidates within 1.0 m (transitive), keeping the most points, then the
   largest extent; during warm-up (the first 4 frames) every surviving candidate is removed
   with reason "warmup" and no detection is emitted;
8. with ``liveness.enabled`` (off in the dissertation) every detection gets its echo liveness
   (`pipeline.detect.liveness`), and with ``liveness.red_detections`` red clusters of a
   walker's size whose echo is live become detections too (band "red"): a pedestrian who has
   stood still since before a track could protect them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import SensorConfig
from pipeline.detect import boundary, calibration, occlusion, pats, preprocess
from pipeline.detect.clusters import clusters_from_dbscan, extent_filter
from pipeline.detect.consolidate import consolidate, consolidation_groups
from pipeline.detect.dbscan import dbscan_flat
from pipeline.detect.liveness import clusters_liveness
from pipeline.detect.params import ClusterParams, DetectParams
from pipeline.detect.split import split_clusters
from pipeline.detect.types import (
    Band,
    Cluster,
    Detection,
    DetectionResult,
    LazyLayers,
    MetreBox,
    PixelBox,
    Removal,
)
from pipeline.frames import Frame, check_gray_image, frame_label
from pipeline.geometry import bearing_span, px_to_m


@dataclass(frozen=True)
class DetectGeometry:
    """Per-sensor / per-params constants cached in the state.

    key: what they were computed from; near_field: bool (H, W); exclusion: bool (H, W) or None;
    col_x: (W,) and row_y: (H,) pixel-centre coordinates in metres; keep_u8: uint8 (H, W),
    1 outside the near field.
    """

    key: tuple[object, ...]
    near_field: NDArray[np.bool_] = field(repr=False)
    exclusion: NDArray[np.bool_] | None = field(repr=False)
    col_x: NDArray[np.float64] = field(repr=False)
    row_y: NDArray[np.float64] = field(repr=False)
    keep_u8: NDArray[np.uint8] = field(repr=False)
    range_m: NDArray[np.float64] = field(repr=False)


@dataclass(frozen=True)
class ClusterCache:
    """One band's clusters, reused by the next frame when its pixel set and the settings are the
    same (grid algorithm only; DBSCAN is a function of the pixel set).

    key: the settings; flat: int64 (N,) ascending flat pixel indices; clusters: the clusters
    (before the extent test).
    """

    key: tuple[object, ...]
    flat: NDArray[np.int64] = field(repr=False)
    clusters: tuple[Cluster, ...]


# the noise-map counters are kept as int32 totals plus uint8 counts of the frames since the
# last fold (cheap to add to); they are folded into the totals before the uint8 counts can wrap
_FOLD_FRAMES = 255


@dataclass(frozen=True)
class DetectState:
    """State carried between frames (never mutated by `detect_step`).

    scores: uint8 (H, W) PaTS scores; prev_red: red clusters of the previous frame;
    prev_boxes: their occlusion boxes; frame_count: frames processed; fg_base: int32 (H, W) and
    fg_recent: uint8 (H, W) foreground counts (folded / of the last ``fg_recent_frames`` frames,
    < 256); ``fg_counts`` (property): int32 (H, W) frames in which each pixel was foreground;
    geometry: cached constants; red_cache / blue_cache: the last clusters of each band;
    prev_blurred: uint8 (H, W) blurred image of the previous frame, kept only while
    ``liveness.enabled`` (None otherwise and on the first frame).
    """

    scores: NDArray[np.uint8] = field(repr=False)
    prev_red: tuple[Cluster, ...]
    prev_boxes: tuple[PixelBox, ...]
    frame_count: int
    fg_base: NDArray[np.int32] = field(repr=False)
    fg_recent: NDArray[np.uint8] = field(repr=False)
    fg_recent_frames: int
    geometry: DetectGeometry = field(repr=False)
    red_cache: ClusterCache | None = field(default=None, repr=False)
    blue_cache: ClusterCache | None = field(default=None, repr=False)
    prev_blurred: NDArray[np.uint8] | None = field(default=None, repr=False)

    @property
    def fg_counts(self) -> NDArray[np.int32]:
        """Frames in which each pixel was foreground, int32 (H, W) (a new array)."""
        return np.add(self.fg_base, self.fg_recent, dtype=np.int32)


def _add_foreground(
    state: DetectState, foreground: NDArray[np.bool_]
) -> tuple[NDArray[np.int32], NDArray[np.uint8], int]:
    """The noise counters after adding one frame's foreground (new arrays, state untouched)."""
    base, recent, n = state.fg_base, state.fg_recent, state.fg_recent_frames
    if n >= _FOLD_FRAMES:
        base = np.add(base, recent, dtype=np.int32)
        recent = np.zeros_like(recent)
        n = 0
    return base, np.asarray(cv2.add(recent, foreground.view(np.uint8)), dtype=np.uint8), n + 1


def _geometry_key(sensor: SensorConfig, params: DetectParams) -> tuple[object, ...]:
    pre = params.preprocess
    ex = params.exclusion
    polys = tuple(tuple((float(x), float(y)) for x, y in poly) for poly in ex.polygons_m)
    return (sensor, pre.near_field_m, pre.near_field_mode, ex.mask_path, polys)


def make_geometry(sensor: SensorConfig, params: DetectParams) -> DetectGeometry:
    """Compute the cached per-sensor constants (near-field mask, exclusion mask, coordinates)."""
    pre = params.preprocess
    near = preprocess.near_field_mask(sensor, pre.near_field_m, pre.near_field_mode)
    col_x, _ = px_to_m(0, np.arange(sensor.width), sensor)  # (W,) pixel-centre x (m)
    _, row_y = px_to_m(np.arange(sensor.height), 0, sensor)  # (H,) pixel-centre y (m)
    return DetectGeometry(
        key=_geometry_key(sensor, params),
        near_field=near,
        exclusion=calibration.exclusion_mask(
            params.exclusion.mask_path, params.exclusion.polygons_m, sensor
        ),
        col_x=col_x,
        row_y=row_y,
        keep_u8=np.ascontiguousarray((~near).view(np.uint8)),
        range_m=np.hypot(col_x[None, :], row_y[:, None]),
    )


def init_detect_state(sensor: SensorConfig, params: DetectParams) -> DetectState:
    """Fresh state: zero scores, no previous clusters, empty noise counters."""
    shape = (sensor.height, sensor.width)
    return DetectState(
        scores=np.zeros(shape, dtype=np.uint8),
        prev_red=(),
        prev_boxes=(),
        frame_count=0,
        fg_base=np.zeros(shape, dtype=np.int32),
        fg_recent=np.zeros(shape, dtype=np.uint8),
        fg_recent_frames=0,
        geometry=make_geometry(sensor, params),
    )


def noise_map(state: DetectState) -> NDArray[np.float64]:
    """Per-pixel share of processed frames in which the pixel was foreground, float (H, W)."""
    return calibration.noise_share(state.fg_counts, state.frame_count)


def cluster_position(
    cl: Cluster,
    blurred: NDArray[np.uint8],
    foreground: NDArray[np.bool_],
    method: str,
    sensor: SensorConfig,
) -> tuple[float, float]:
    """Position (m) of a candidate cluster: ``mean`` = its centroid; ``intensity`` = the mean
    pixel centre weighted by the blurred image (uint8 (H, W)); ``foreground`` = the mean of its
    pixels that are foreground (bool (H, W)) now. Falls back to the centroid when the weights
    are all zero."""
    if method == "mean":
        return cl.x, cl.y
    if method == "intensity":
        wts = blurred[cl.rows, cl.cols].astype(np.float64)
    elif method == "foreground":
        wts = foreground[cl.rows, cl.cols].astype(np.float64)
    else:
        raise ValueError(f"position.centroid: unknown method {method!r}")
    tot = float(wts.sum())
    if tot <= 0.0:
        return cl.x, cl.y
    x, y = px_to_m(float(np.dot(wts, cl.rows)) / tot, float(np.dot(wts, cl.cols)) / tot, sensor)
    return float(x), float(y)


def range_offset(x: float, y: float, offset_m: float) -> tuple[float, float]:
    """(x, y) moved ``offset_m`` metres away from the sensor (at the origin) along the range."""
    r = float(np.hypot(x, y))
    if offset_m == 0.0 or r <= 0.0:
        return x, y
    f = max(r + offset_m, 0.0) / r
    return x * f, y * f


def band_clusters(
    flat: NDArray[np.int64],
    shape: tuple[int, int],
    bp: ClusterParams,
    band: Band,
    sensor: SensorConfig,
    cache: ClusterCache | None,
) -> tuple[list[Cluster], ClusterCache]:
    """DBSCAN clusters (before the extent test) of the pixels ``flat`` (ascending flat indices
    of an (H, W) image), reusing ``cache`` when it holds the same pixels and settings."""
    origin = (sensor.fov_x[0], sensor.fov_y[0])
    key = (bp.eps_m, bp.min_samples, bp.algorithm, sensor.pixel_size, origin, shape)
    if (
        bp.algorithm == "grid"
        and cache is not None
        and cache.key == key
        and np.array_equal(cache.flat, flat)
    ):
        return list(cache.clusters), cache
    res = dbscan_flat(flat, shape, bp.eps_m, bp.min_samples, sensor.pixel_size, origin, bp.algorithm)
    clusters = clusters_from_dbscan(res, band, sensor)
    return clusters, ClusterCache(key, flat, tuple(clusters))


def _foreground(otsu_mask: NDArray[np.bool_], keep_u8: NDArray[np.uint8]) -> NDArray[np.bool_]:
    """Otsu mask with the near field zeroed (``keep_u8``: 1 outside it), bool (H, W)."""
    return np.bitwise_and(otsu_mask.view(np.uint8), keep_u8).view(bool)


def _flat_mask(flat: NDArray[np.int64], shape: tuple[int, int]) -> NDArray[np.bool_]:
    """Bool (H, W) mask of the pixels with flat indices ``flat``."""
    out = np.zeros(shape, dtype=bool)
    out.ravel()[flat] = True
    return out


def blur_image(image: NDArray[np.uint8], params: DetectParams) -> NDArray[np.uint8]:
    """The first stage alone: the blurred uint8 (H, W) image `detect_step` starts from.

    Pure and stateless (no GIL-holding Python work: OpenCV releases the GIL), so it may run on
    another thread ahead of the frame's `detect_step`, which then takes it as ``blurred``.
    """
    pre = params.preprocess
    return preprocess.blur(np.asarray(image), pre.blur_sigma_px, pre.exact_cv2_blur)


def _shadowed(cl: Cluster, blue: Sequence[Detection], margin_m: float, geo: DetectGeometry) -> bool:
    """Whether a blue detection nearer to the sensor than the red cluster ``cl`` lies inside the
    cluster's azimuth span widened by ``margin_m`` (m, at the detection's range): a walker
    passing in front shadows part of a static echo, which then fluctuates like a live one."""
    if not blue:
        return False
    a0, a1, r_min = bearing_span(cl.rows, cl.cols, geo.col_x, geo.row_y)
    for d in blue:
        r = float(np.hypot(d.x, d.y))
        if r >= r_min or r <= 0.0:
            continue
        a = float(np.arctan2(d.x, d.y))
        w = float(np.arctan2(margin_m, r))
        if a0 - w <= a <= a1 + w:
            return True
    return False


def _red_detections(
    red_clusters: Sequence[Cluster],
    blue: Sequence[Detection],
    blurred: NDArray[np.uint8],
    foreground: NDArray[np.bool_],
    previous: NDArray[np.uint8],
    params: DetectParams,
    sensor: SensorConfig,
    geo: DetectGeometry,
) -> list[Detection]:
    """Detections (band "red") from the red clusters (walker-sized: extent <=
    ``liveness.red_max_extent_m``) whose liveness is >= ``liveness.red_min_level``, skipping
    those with half or more of their pixels in the site exclusion mask (``geo.exclusion``),
    those within ``consolidate.radius_m`` of a blue detection (the same walker) and
    those shadowed by a nearer one (`_shadowed`)."""
    lp = params.liveness
    out: list[Detection] = []
    for i, cl in enumerate(red_clusters):
        if cl.extent_m > lp.red_max_extent_m:
            continue
        live = clusters_liveness([cl], blurred, previous)
        if live is None or live < lp.red_min_level:
            continue
        if geo.exclusion is not None and np.mean(geo.exclusion[cl.rows, cl.cols]) >= 0.5:
            continue  # mostly inside the static site exclusion, like the blue candidates
        x, y = cluster_position(cl, blurred, foreground, params.position.centroid, sensor)
        x, y = range_offset(x, y, params.position.range_offset_m)
        if any(np.hypot(d.x - x, d.y - y) <= params.consolidate.radius_m for d in blue):
            continue
        if lp.shadow_margin_m > 0.0 and _shadowed(cl, blue, lp.shadow_margin_m, geo):
            continue
        out.append(Detection(x, y, cl.n_points, cl.extent_m, cl.box_m, "red", i, live))
    return out


def detect_step(
    state: DetectState,
    frame: Frame,
    params: DetectParams,
    sensor: SensorConfig,
    protected_xy: NDArray[np.float64] | None = None,
    protect_radius_m: float = 0.0,
    *,
    blurred: NDArray[np.uint8] | None = None,
) -> tuple[DetectState, DetectionResult]:
    """Process one frame: returns the new state and every layer of the frame's detection.

    Parameters
    ----------
    state : state from `init_detect_state` or the previous call (not modified)
    frame : `Frame` with a uint8 (H, W) image of the sensor's size
    params : detection parameters
    sensor : sensor configuration (pixel size, field of view)
    protected_xy : (P, 2) metres, positions of confirmed tracks (ID protection); None = none
    protect_radius_m : protection disc radius (m), the tracker's (`TrackerParams.protect_radius_m`,
        what `pipeline.runner.Pipeline` passes); at least ``params.pats.protect_min_radius_m``
    blurred : uint8 (H, W), optional: this frame's `blur_image` computed beforehand (the blur
        is the only stage that depends on nothing but the frame, so a batch run can compute it
        on another thread, ahead of the stateful stages); None = blur here
    """
    timings: dict[str, float] = {}
    t_prev = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t_prev
        now = time.perf_counter()
        timings[name] = (now - t_prev) * 1e3
        t_prev = now

    shape = (sensor.height, sensor.width)
    image = check_gray_image(frame.image, frame_label(frame.name, frame.index), sensor)
    if state.scores.shape != shape:
        raise ValueError(
            f"detection state is for {state.scores.shape[1]} x {state.scores.shape[0]} px frames, "
            f"sensor is {sensor.width} x {sensor.height} px"
        )
    geo = state.geometry
    if geo.key != _geometry_key(sensor, params):
        geo = make_geometry(sensor, params)
    pp = params.pats
    h, w = shape

    # 1. blur, Otsu, near field, noise counters
    if blurred is None:
        blurred = blur_image(image, params)
    elif blurred.shape != shape or blurred.dtype != np.uint8:
        raise ValueError(
            f"{frame.name or f'frame {frame.index}'}: precomputed blur is {blurred.dtype} "
            f"{blurred.shape}, expected uint8 {shape}"
        )
    lap("blur")
    otsu_thr, otsu_mask = preprocess.otsu(blurred)
    with_faint: NDArray[np.bool_] | None = None  # the Otsu mask plus the faint echoes
    pre = params.preprocess
    if pre.faint_ratio > 0.0:
        faint = preprocess.faint_echoes(
            blurred, otsu_thr, otsu_mask, geo.col_x, geo.row_y, geo.range_m,
            pre.faint_ratio, pre.faint_min_range_m, pre.faint_min_pixels, pre.faint_ghost_m,
        )
        otsu_mask = with_faint = otsu_mask | faint
    foreground = _foreground(otsu_mask, geo.keep_u8)
    fg_base, fg_recent, fg_recent_frames = _add_foreground(state, foreground)
    lap("otsu")

    def otsu_layer() -> NDArray[np.bool_]:
        # with faint echoes the mask cannot be remade from the threshold, so it is kept
        return preprocess.above(blurred, otsu_thr) if with_faint is None else with_faint

    # 2-4. hold, occlusion masking of the update, PaTS, protection cap, bands
    held = pats.hold_indices(state.prev_red, foreground, pp.hold_fraction)
    score_fg = foreground
    if params.occlusion.enabled and params.occlusion.mask_scores and state.prev_boxes:
        # foreground and not occluded: zero the occlusion boxes, then restore the red
        # clusters' own bounding boxes (never occluded)
        score_fg = foreground.copy()
        for b in state.prev_boxes:
            score_fg[b.row0 : b.row1 + 1, b.col0 : b.col1 + 1] = False
        for c in state.prev_red:
            b = c.box_px
            sl = (slice(b.row0, b.row1 + 1), slice(b.col0, b.col1 + 1))
            score_fg[sl] = foreground[sl]
    scores = pats.update_scores_idx(state.scores, score_fg, held, pp.score_max)
    radius = max(float(protect_radius_m), pp.protect_min_radius_m)
    if protected_xy is not None:
        prot = pats.protection_mask(shape, geo.col_x, geo.row_y, protected_xy, radius)
        pats.apply_cap(scores, prot, pp.protect_cap)
    red_mask, blue_mask = pats.bands(scores, pp.red_min, pp.blue_min)
    lap("pats")

    # 5. red clusters and occlusion boxes
    rp = params.red
    red_flat = np.flatnonzero(red_mask)
    red_all, red_cache = band_clusters(red_flat, shape, rp, "red", sensor, state.red_cache)
    red_clusters, removed = extent_filter(red_all, rp.min_extent_m, "red_extent")
    lap("red_dbscan")
    red_boxes = [c.box_px for c in red_clusters]
    occ_boxes: list[PixelBox] = []
    if params.occlusion.enabled:
        occ_boxes = occlusion.occlusion_boxes(
            red_boxes, w, h, params.occlusion.area_factor, params.occlusion.straddle
        )
    lap("occlusion")

    # 6. candidates
    _, cand_flat = boundary.candidate_pixels(
        blue_mask,
        red_mask,
        params.boundary.rim_px,
        red_boxes + occ_boxes,
        geo.exclusion,
        foreground if params.boundary.require_foreground else None,
    )
    lap("boundary")
    bp = params.blue
    candidates, blue_cache = band_clusters(cand_flat, shape, bp, "blue", sensor, state.blue_cache)
    lap("blue_dbscan")
    if params.split.enabled:
        candidates = split_clusters(candidates, blurred, sensor, params.split)
        lap("split")

    # 7. extent, consolidation, warm-up
    ok_pos = []
    for i, cl in enumerate(candidates):
        if cl.extent_m >= bp.min_extent_m - 1e-9:
            ok_pos.append(i)
        else:
            removed.append(Removal(cl, "blue_extent", f"extent<{bp.min_extent_m:g}m"))
    ok = [candidates[i] for i in ok_pos]
    cp = params.consolidate
    kept_local, cons_removed = consolidate(ok, cp.radius_m, ok_pos)
    removed.extend(cons_removed)
    warming = state.frame_count < pp.warmup_frames
    members: dict[int, list[int]] = {j: [j] for j in kept_local}
    if cp.representative == "weighted_mean" and len(ok) > len(kept_local):
        kept_set = set(kept_local)
        for group in consolidation_groups(ok, cp.radius_m):
            rep = next(j for j in group if j in kept_set)
            members[rep] = group
    lp = params.liveness
    prev_b = state.prev_blurred if lp.enabled else None  # same shape as scores (checked above)
    detections: list[Detection] = []
    for j in kept_local:
        i = ok_pos[j]
        cl = candidates[i]
        if warming:
            removed.append(Removal(cl, "warmup", "warmup"))
            continue
        grp = [ok[g] for g in members[j]]
        pos = [cluster_position(c, blurred, foreground, params.position.centroid, sensor) for c in grp]
        n_pts = np.array([c.n_points for c in grp], dtype=np.float64)
        if len(grp) == 1:
            x, y = pos[0]
        else:
            x = float(np.dot(n_pts, [p[0] for p in pos]) / n_pts.sum())
            y = float(np.dot(n_pts, [p[1] for p in pos]) / n_pts.sum())
        x, y = range_offset(x, y, params.position.range_offset_m)
        box = cl.box_m
        if len(grp) > 1:
            box = MetreBox(
                min(c.box_m.x0 for c in grp),
                min(c.box_m.y0 for c in grp),
                max(c.box_m.x1 for c in grp),
                max(c.box_m.y1 for c in grp),
            )
        detections.append(
            Detection(
                x=x,
                y=y,
                n_points=int(n_pts.sum()),
                extent_m=cl.extent_m,
                box_m=box,
                band="blue",
                cluster_index=i,
                liveness=clusters_liveness(grp, blurred, prev_b),
            )
        )
    if lp.red_detections and prev_b is not None and not warming:
        detections.extend(
            _red_detections(red_clusters, detections, blurred, foreground, prev_b, params, sensor, geo)
        )
    lap("consolidate")

    # the result and the next state share these arrays: read-only, so neither can change the other
    scores.setflags(write=False)
    blurred.setflags(write=False)
    new_state = DetectState(
        scores=scores,
        prev_red=tuple(red_clusters),
        prev_boxes=tuple(occ_boxes),
        frame_count=state.frame_count + 1,
        fg_base=fg_base,
        fg_recent=fg_recent,
        fg_recent_frames=fg_recent_frames,
        geometry=geo,
        red_cache=red_cache,
        blue_cache=blue_cache,
        prev_blurred=blurred if lp.enabled else None,
    )
    keep_u8 = geo.keep_u8
    red_min, blue_min = pp.red_min, pp.blue_min
    result = DetectionResult(
        frame_index=frame.index,
        t=frame.t,
        blurred=blurred,
        otsu_threshold=otsu_thr,
        scores=scores,
        red_clusters=tuple(red_clusters),
        occlusion_boxes=tuple(occ_boxes),
        candidates=tuple(candidates),
        removed=tuple(removed),
        detections=tuple(detections),
        warming_up=warming,
        timings_ms=timings,
        # the masks are remade on access from what the result keeps anyway (same arrays)
        layers=LazyLayers(
            otsu_mask=otsu_layer,
            foreground=lambda: _foreground(otsu_layer(), keep_u8),
            red_mask=lambda: pats.bands(scores, red_min, blue_min)[0],
            blue_mask=lambda: pats.bands(scores, red_min, blue_min)[1],
            candidate_mask=lambda: _flat_mask(cand_flat, shape),
        ),
    )
    return new_state, result


class Detector:
    """Stateful wrapper over `detect_step`: ``detector.step(frame, protected_xy) -> result``."""

    def __init__(self, sensor: SensorConfig, params: DetectParams | None = None) -> None:
        self.sensor = sensor
        self.params = params if params is not None else DetectParams()
        self.state = init_detect_state(sensor, self.params)

    def step(
        self,
        frame: Frame,
        protected_xy: NDArray[np.float64] | None = None,
        protect_radius_m: float = 0.0,
    ) -> DetectionResult:
        """Process one frame and keep the new state."""
        self.state, result = detect_step(
            self.state, frame, self.params, self.sensor, protected_xy, protect_radius_m
        )
        return result

    def noise_map(self) -> NDArray[np.float64]:
        """Per-pixel foreground share so far, float (H, W)."""
        return noise_map(self.state)

    def reset(self) -> None:
        """Start again from a fresh state (scores, clusters and noise map cleared)."""
        self.state = init_detect_state(self.sensor, self.params)
