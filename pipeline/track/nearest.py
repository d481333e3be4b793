"""The dissertation's tracker (III.C "Association and ID management"), as a pure step.

Greedy global nearest neighbour: every (track, detection) pair whose distance from the track's
last seen centroid lies inside ``[gate_min_m, gate_m]`` is sorted by distance and matched one to
one. A candidate is confirmed (and only then numbered) after ``confirm_hits`` consecutive hits;
a candidate that misses before that is dropped. A confirmed track coasts at its last seen
position through up to ``max_misses`` consecutive misses and is retired on the next one.
Velocity is the backward difference over the real time elapsed since the last hit.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.detect.types import Detection
from pipeline.frames import check_frame_time
from pipeline.track.associate import greedy_nearest, pairwise_distances
from pipeline.track.params import NearestParams
from pipeline.track.types import Track, TrackOutput


@dataclass(frozen=True)
class NearestTrack:
    """One track of the nearest-neighbour tracker.

    id: 0 while tentative, else the confirmed ID. x, y: last seen centroid (m); t_seen: time of
    that hit (s); vx, vy: last backward-difference velocity (m/s); streak: consecutive hits;
    hits: total hits; misses: consecutive misses.
    """

    id: int
    x: float
    y: float
    t_seen: float
    vx: float
    vy: float
    streak: int
    hits: int
    misses: int


@dataclass(frozen=True)
class NearestState:
    """Whole tracker state: the live tracks, the next ID to hand out and the frame count."""

    tracks: tuple[NearestTrack, ...] = ()
    next_id: int = 1
    frames: int = 0
    t: float | None = None


def init_nearest_state() -> NearestState:
    return NearestState()


def nearest_step(
    state: NearestState, detections: Sequence[Detection], t: float, p: NearestParams
) -> tuple[NearestState, TrackOutput]:
    """Advance the tracker by one frame at time ``t`` (s) with this frame's detections."""
    check_frame_time(t, "tracker", state.t)
    t = float(t)
    tracks = state.tracks
    det_xy = np.array([(d.x, d.y) for d in detections], dtype=np.float64).reshape(-1, 2)
    trk_xy = np.array([(tr.x, tr.y) for tr in tracks], dtype=np.float64).reshape(-1, 2)
    dist = pairwise_distances(trk_xy, det_xy)
    # the dissertation's tracker associates the consolidated blue candidates only; red-band
    # detections (detect.liveness.red_detections) are for the kalman tracker's tentatives
    blue = np.array([d.band == "blue" for d in detections], dtype=bool)
    valid = (dist >= p.gate_min_m) & (dist <= p.gate_m) & blue[None, :]
    # tracks unseen for longer than max_coast_s (a time gap) take nothing: they retire
    fresh = np.array([t - tr.t_seen <= p.max_coast_s for tr in tracks], dtype=bool)
    valid &= fresh[:, None]
    pairs = greedy_nearest(dist, valid)
    match = dict(pairs)
    next_id = state.next_id
    new_tracks: list[NearestTrack] = []
    det_of: list[int] = []
    used = set(match.values())

    for i, tr in enumerate(tracks):
        j = match.get(i)
        if j is None:
            if tr.id == 0:
                continue  # a candidate needs consecutive hits: a miss drops it
            if tr.misses + 1 > p.max_misses or t - tr.t_seen > p.max_coast_s:
                continue  # retired (too many missed frames, or a time gap)
            new_tracks.append(dataclasses.replace(tr, streak=0, misses=tr.misses + 1))
            det_of.append(-1)
            continue
        d = detections[j]
        dt = t - tr.t_seen
        vx, vy = (d.x - tr.x) / dt, (d.y - tr.y) / dt
        streak = tr.streak + 1
        tid = tr.id
        if tid == 0 and streak >= p.confirm_hits:
            tid, next_id = next_id, next_id + 1
        new_tracks.append(
            NearestTrack(tid, d.x, d.y, t, vx, vy, streak, tr.hits + 1, 0)
        )
        det_of.append(j)

    for j, d in enumerate(detections):
        if j in used or not blue[j]:
            continue
        tid = 0
        if p.confirm_hits <= 1:
            tid, next_id = next_id, next_id + 1
        new_tracks.append(NearestTrack(tid, d.x, d.y, t, 0.0, 0.0, 1, 1, 0))
        det_of.append(j)

    out_tracks = tuple(
        Track(  # plain floats, whatever number types the detections carried
            id=tr.id,
            t=t,
            x=float(tr.x),
            y=float(tr.y),
            vx=float(tr.vx),
            vy=float(tr.vy),
            status="confirmed" if tr.misses == 0 else "coasting",
            hits=tr.hits,
            misses=tr.misses,
            detection_index=j,
        )
        for tr, j in zip(new_tracks, det_of, strict=True)
        if tr.id > 0
    )
    tentative = np.array(
        [(tr.x, tr.y) for tr in new_tracks if tr.id == 0], dtype=np.float64
    ).reshape(-1, 2)
    protected = np.array([(tr.x, tr.y) for tr in out_tracks], dtype=np.float64).reshape(-1, 2)
    new_state = NearestState(tuple(new_tracks), next_id, state.frames + 1, t)
    out = TrackOutput(
        tracks=tuple(sorted(out_tracks, key=lambda tr: tr.id)),
        tentative_xy=tentative,
        protected_xy=protected,
        protect_radius_m=p.protect_radius_m,
    )
    return new_state, out
