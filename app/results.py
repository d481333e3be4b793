"""FrameResult -> JSON-ready dicts, and tables derived from stored results.

Stored per frame (``run_frames.result``) is the dict of `frame_result_dict`; it matches
`app.schemas.FrameResultOut`. Track tables (JSON, CSV in the shared pipeline-tracks format,
the labelled trajectory dataset) are computed from these dicts.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from pipeline.detect.types import Cluster, MetreBox, PixelBox
from pipeline.types import FrameResult

TRACKS_CSV_COLUMNS = ("t", "frame", "id", "x", "y", "vx", "vy", "v", "status", "x_pred_1s", "y_pred_1s")
DATASET_CSV_COLUMNS = ("t", "id", "x", "y", "vx", "vy", "x_025s", "y_025s", "x_1s", "y_1s")


def _box_m(b: MetreBox) -> dict[str, float]:
    return {"x0": float(b.x0), "y0": float(b.y0), "x1": float(b.x1), "y1": float(b.y1)}


def _box_px(b: PixelBox) -> dict[str, int]:
    return {"col0": int(b.col0), "row0": int(b.row0), "col1": int(b.col1), "row1": int(b.row1)}


def _cluster(c: Cluster) -> dict[str, Any]:
    return {
        "band": c.band,
        "x": float(c.x),
        "y": float(c.y),
        "n_points": int(c.n_points),
        "extent_m": float(c.extent_m),
        "box_m": _box_m(c.box_m),
        "box_px": _box_px(c.box_px),
    }


def frame_result_dict(r: FrameResult) -> dict[str, Any]:
    """The stored / served form of one `FrameResult` (vector layers only, no pixel arrays)."""
    det = r.detection
    return {
        "index": int(r.index),
        "t": float(r.t),
        "name": r.name,
        "otsu_threshold": float(det.otsu_threshold),
        "warming_up": bool(det.warming_up),
        "detections": [
            {
                "x": float(d.x),
                "y": float(d.y),
                "n_points": int(d.n_points),
                "extent_m": float(d.extent_m),
                "box_m": _box_m(d.box_m),
                "band": d.band,
                "cluster_index": int(d.cluster_index),
                "liveness": None if d.liveness is None else round(float(d.liveness), 3),
            }
            for d in det.detections
        ],
        "candidates": [_cluster(c) for c in det.candidates],
        "red_clusters": [_cluster(c) for c in det.red_clusters],
        "removed": [
            {"stage": rm.stage, "reason": rm.reason, "cluster": _cluster(rm.cluster)}
            for rm in det.removed
        ],
        "occlusion_boxes": [_box_px(b) for b in det.occlusion_boxes],
        "tracks": [
            {
                "id": int(tr.id),
                "t": float(tr.t),
                "x": float(tr.x),
                "y": float(tr.y),
                "vx": float(tr.vx),
                "vy": float(tr.vy),
                "v": float(math.hypot(tr.vx, tr.vy)),
                "status": tr.status,
                "hits": int(tr.hits),
                "misses": int(tr.misses),
                "detection_index": int(tr.detection_index),
            }
            for tr in r.tracks
        ],
        "predictions": [
            {
                "track_id": int(p.track_id), "x": float(p.x), "y": float(p.y), "horizon_s": float(p.horizon_s),
                # per-axis 1-sigma spread of the forecast (m), None when the predictor gives none
                "sigma_m": None if p.sigma_m is None else float(p.sigma_m),
            }
            for p in sorted(r.predictions.values(), key=lambda p: p.track_id)
        ],
        "timings_ms": {k: float(v) for k, v in r.timings_ms.items()},
    }


def track_points(frames: Iterable[Mapping[str, Any]]) -> dict[int, list[dict[str, Any]]]:
    """Per track id, its rows in frame order: frame, t, x, y, vx, vy, v, status, x/y_pred_1s."""
    out: dict[int, list[dict[str, Any]]] = {}
    for fr in frames:
        preds = {p["track_id"]: p for p in fr["predictions"]}
        for tr in fr["tracks"]:
            p = preds.get(tr["id"])
            out.setdefault(int(tr["id"]), []).append(
                {
                    "frame": int(fr["index"]),
                    "t": float(tr["t"]),
                    "x": tr["x"],
                    "y": tr["y"],
                    "vx": tr["vx"],
                    "vy": tr["vy"],
                    "v": tr["v"],
                    "status": tr["status"],
                    "x_pred_1s": p["x"] if p is not None else None,
                    "y_pred_1s": p["y"] if p is not None else None,
                }
            )
    return out


def track_summaries(
    points: Mapping[int, Sequence[Mapping[str, Any]]],
    labels: Mapping[int, str],
    with_points: bool = True,
) -> list[dict[str, Any]]:
    """`app.schemas.TrackOut` dicts, sorted by id."""
    out = []
    for tid in sorted(points):
        pts = points[tid]
        conf = [p for p in pts if p["status"] == "confirmed"]
        length = 0.0
        for a, b in zip(conf, conf[1:], strict=False):
            length += math.hypot(b["x"] - a["x"], b["y"] - a["y"])
        out.append(
            {
                "id": tid,
                "label": labels.get(tid),
                "first_frame": pts[0]["frame"],
                "last_frame": pts[-1]["frame"],
                "t_start": pts[0]["t"],
                "t_end": pts[-1]["t"],
                "n_points": len(pts),
                "n_confirmed": len(conf),
                "mean_speed": (sum(p["v"] for p in conf) / len(conf)) if conf else 0.0,
                "path_length_m": length,
                "points": [dict(p) for p in pts] if with_points else [],
            }
        )
    return out


def _fmt(v: float | None) -> str:
    if v is None:
        return ""
    return repr(float(v))


def tracks_csv(points: Mapping[int, Sequence[Mapping[str, Any]]]) -> str:
    """All track rows in the shared pipeline-tracks format, ordered by frame then id."""
    rows = [(p["frame"], tid, p) for tid, pts in points.items() for p in pts]
    rows.sort(key=lambda r: (r[0], r[1]))
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(TRACKS_CSV_COLUMNS)
    for frame, tid, p in rows:
        w.writerow(
            [
                _fmt(p["t"]), frame, tid, _fmt(p["x"]), _fmt(p["y"]), _fmt(p["vx"]), _fmt(p["vy"]),
                _fmt(p["v"]), p["status"], _fmt(p["x_pred_1s"]), _fmt(p["y_pred_1s"]),
            ]
        )
    return buf.getvalue()


def segments(
    pts: Sequence[Mapping[str, Any]], frame_interval: float
) -> list[list[Mapping[str, Any]]]:
    """Split a track's confirmed rows into runs of consecutive frames without time gaps.

    A new segment starts when a row is not the next frame of the previous one or when the time
    step exceeds 1.5 frame intervals (so a gap is never treated as continuous motion).
    """
    segs: list[list[Mapping[str, Any]]] = []
    prev: Mapping[str, Any] | None = None
    for p in pts:
        if p["status"] != "confirmed":
            prev = None
            continue
        if (
            prev is None
            or p["frame"] != prev["frame"] + 1
            or p["t"] - prev["t"] > 1.5 * frame_interval
        ):
            segs.append([])
        segs[-1].append(p)
        prev = p
    return segs


def dataset_rows(
    points: Mapping[int, Sequence[Mapping[str, Any]]],
    track_ids: Iterable[int],
    frame_interval: float,
) -> list[dict[str, Any]]:
    """Trajectory-dataset rows (Table VI) for the given tracks: targets +1 and +4 frames later
    within the same gap-free segment, None where there is none."""
    k025 = max(1, round(0.25 / frame_interval))
    k1 = max(1, round(1.0 / frame_interval))
    rows: list[dict[str, Any]] = []
    for tid in sorted(track_ids):
        for seg in segments(points.get(tid, ()), frame_interval):
            for i, p in enumerate(seg):
                a = seg[i + k025] if i + k025 < len(seg) else None
                b = seg[i + k1] if i + k1 < len(seg) else None
                rows.append(
                    {
                        "t": p["t"], "id": tid, "x": p["x"], "y": p["y"], "vx": p["vx"], "vy": p["vy"],
                        "x_025s": a["x"] if a else None, "y_025s": a["y"] if a else None,
                        "x_1s": b["x"] if b else None, "y_1s": b["y"] if b else None,
                        "frame": p["frame"],
                        "x_pred_1s": p["x_pred_1s"], "y_pred_1s": p["y_pred_1s"],
                    }
                )
    return rows


def dataset_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(DATASET_CSV_COLUMNS)
    for r in rows:
        w.writerow([r["id"] if c == "id" else _fmt(r[c]) for c in DATASET_CSV_COLUMNS])
    return buf.getvalue()
