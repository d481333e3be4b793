"""Matching the tracks of a new run to the labelled tracks of earlier runs of the same session
(labels that survive re-tuning; `LabelsMixin.carry_labels` stores the result).

A new track *follows* a labelled track on a frame when both have a row on that frame (any
status: confirmed or coasting) within ``radius_m`` of each other. Its overlap with that track
is the share of its own rows (frames) it follows it on. A new track inherits the label of the
labelled track it follows most (overlap >= ``min_overlap``; ties: more frames followed, then
the newer source run, then the lower source track id).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

MATCH_RADIUS_M = 0.5
MIN_OVERLAP = 0.5


@dataclass(frozen=True)
class Match:
    """A new track's best labelled track. overlap in [0, 1]; frames: rows it follows it on."""

    track_id: int
    label: str
    source_run_id: int
    source_track_id: int
    overlap: float
    frames: int


@dataclass(frozen=True)
class LabelledRun:
    """A labelled run: its track rows (track id -> rows with frame, x, y) and its labels."""

    run_id: int
    points: Mapping[int, Sequence[Mapping[str, Any]]]
    labels: Mapping[int, str]


def match_tracks(
    new_points: Mapping[int, Sequence[Mapping[str, Any]]],
    sources: Sequence[LabelledRun],
    radius_m: float = MATCH_RADIUS_M,
    min_overlap: float = MIN_OVERLAP,
) -> dict[int, Match]:
    """New track id -> its `Match` for the new tracks that follow a labelled track for at least
    ``min_overlap`` of their rows (module doc). Positions in metres; frames by index."""
    if not radius_m > 0 or not math.isfinite(radius_m):
        raise ValueError(f"radius_m must be a positive number of metres, got {radius_m}")
    if not 0.0 < min_overlap <= 1.0:
        raise ValueError(f"min_overlap must be in (0, 1], got {min_overlap}")
    # frame -> [(source run, source track, label, x, y)]
    by_frame: dict[int, list[tuple[int, int, str, float, float]]] = {}
    for src in sources:
        for tid, lab in src.labels.items():
            for p in src.points.get(int(tid), ()):
                by_frame.setdefault(int(p["frame"]), []).append(
                    (src.run_id, int(tid), lab, float(p["x"]), float(p["y"]))
                )
    r2 = radius_m * radius_m
    out: dict[int, Match] = {}
    for tid, rows in new_points.items():
        if not rows:
            continue
        counts: dict[tuple[int, int], int] = {}
        labels: dict[tuple[int, int], str] = {}
        for p in rows:
            x, y = float(p["x"]), float(p["y"])
            seen: set[tuple[int, int]] = set()
            for rid, stid, lab, sx, sy in by_frame.get(int(p["frame"]), ()):
                key = (rid, stid)
                if key not in seen and (sx - x) ** 2 + (sy - y) ** 2 <= r2:
                    seen.add(key)
                    counts[key] = counts.get(key, 0) + 1
                    labels[key] = lab
        if not counts:
            continue
        best = max(counts, key=lambda k: (counts[k], k[0], -k[1]))
        overlap = counts[best] / len(rows)
        if overlap >= min_overlap:
            out[int(tid)] = Match(int(tid), labels[best], best[0], best[1], overlap, counts[best])
    return out
