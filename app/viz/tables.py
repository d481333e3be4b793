"""Pure tables for the GUI panels: track list with suggested labels, per-frame series, markdown.

Inputs are the backend's stored per-frame result dicts (`app.results.frame_result_dict`) and
label maps; outputs are plain rows and markdown strings, so the panels are testable without a
browser.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

LABELS = ("pedestrian", "noise", "unsure")

# Suggestion thresholds: a track that barely moves or lives only briefly is likely noise.
STATIONARY_SPEED_MPS = 0.2
STATIONARY_PATH_M = 0.4
SHORT_LIVED_POINTS = 4


@dataclass(frozen=True)
class TrackRow:
    """One row of the labelling list.

    id; label (None = unlabelled); n_points (frames in the run); duration_s; path_m (length of
    the confirmed path, m); mean_speed (m/s over confirmed frames); suggestion ("pedestrian" or
    "noise") and why; first/last frame.
    """

    id: int
    label: str | None
    n_points: int
    duration_s: float
    path_m: float
    mean_speed: float
    suggestion: str
    reason: str
    first_frame: int
    last_frame: int


def suggest_label(n_points: int, mean_speed: float, path_m: float) -> tuple[str, str]:
    """Suggested label and its reason; never applied without a user's click."""
    if n_points < SHORT_LIVED_POINTS:
        return "noise", f"short-lived ({n_points} frames)"
    if mean_speed < STATIONARY_SPEED_MPS or path_m < STATIONARY_PATH_M:
        return "noise", f"stationary ({mean_speed:.2f} m/s, {path_m:.2f} m)"
    return "pedestrian", f"moving ({mean_speed:.2f} m/s, {path_m:.1f} m)"


def track_rows(frames: Sequence[Mapping[str, Any]], labels: Mapping[int, str]) -> list[TrackRow]:
    """Rows for every track id in the run's frames, sorted by id."""
    pts: dict[int, list[tuple[int, float, float, float, float, str]]] = {}
    for fr in frames:
        for tr in fr.get("tracks", ()):
            v = tr.get("v")
            if v is None:
                v = math.hypot(float(tr.get("vx", 0.0)), float(tr.get("vy", 0.0)))
            pts.setdefault(int(tr["id"]), []).append(
                (int(fr["index"]), float(fr["t"]), float(tr["x"]), float(tr["y"]), float(v), str(tr.get("status", "confirmed")))
            )
    rows = []
    for tid in sorted(pts):
        p = pts[tid]
        conf = [q for q in p if q[5] == "confirmed"]
        path = sum(math.hypot(b[2] - a[2], b[3] - a[3]) for a, b in zip(conf, conf[1:], strict=False))
        speed = float(np.mean([q[4] for q in conf])) if conf else 0.0
        sugg, why = suggest_label(len(p), speed, path)
        rows.append(
            TrackRow(
                id=tid,
                label=labels.get(tid),
                n_points=len(p),
                duration_s=p[-1][1] - p[0][1],
                path_m=path,
                mean_speed=speed,
                suggestion=sugg,
                reason=why,
                first_frame=p[0][0],
                last_frame=p[-1][0],
            )
        )
    return rows


def next_unlabelled(rows: Sequence[TrackRow], after: int | None) -> int | None:
    """The first unlabelled track id after ``after`` (wrapping around), or None."""
    todo = [r.id for r in rows if r.label is None]
    if not todo:
        return None
    if after is None:
        return todo[0]
    later = [i for i in todo if i > after]
    return later[0] if later else todo[0]


def label_counts(rows: Sequence[TrackRow]) -> dict[str, int]:
    """Counts per label plus "unlabelled" and "total"."""
    out = {k: 0 for k in LABELS}
    out["unlabelled"] = 0
    for r in rows:
        out[r.label if r.label in out else "unlabelled"] += 1
    out["total"] = len(rows)
    return out


#: the labelled noise-ID share as the dashboard states it (one definition, the backend's
#: ``labelled_noise_share`` of ``/api/runs/{rid}/metrics``)
NOISE_SHARE_DEFINITION = "noise / (pedestrian + noise) labelled track IDs; unsure and unlabelled not counted"


def noise_share(counts: Mapping[str, int]) -> float | None:
    """The labelled noise-ID share: noise / (pedestrian + noise) labelled tracks (None when no
    track is labelled pedestrian or noise); the backend's ``labelled_noise_share``."""
    labelled = counts.get("pedestrian", 0) + counts.get("noise", 0)
    return counts.get("noise", 0) / labelled if labelled else None


def frame_series(frames: Sequence[Mapping[str, Any]]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """(t, detections per frame, confirmed+coasting tracks per frame), each (N,)."""
    t = np.asarray([float(f["t"]) for f in frames], np.float64)
    d = np.asarray([len(f.get("detections", ())) for f in frames], np.float64)
    k = np.asarray([len(f.get("tracks", ())) for f in frames], np.float64)
    return t, d, k


def prediction_errors(
    frames: Sequence[Mapping[str, Any]],
    horizon_s: float = 1.0,
    only_ids: set[int] | None = None,
    tol_s: float = 0.06,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-frame mean +horizon prediction error (m) against where the same track really was.

    A prediction made at frame time t for track k is compared with track k's confirmed position
    at the frame whose time is within ``tol_s`` of t + horizon_s. Returns (t, error) for every
    frame; error is NaN where nothing could be scored. ``only_ids`` restricts to those tracks.
    """
    pos: dict[int, dict[int, tuple[float, float, float]]] = {}
    times = [float(f["t"]) for f in frames]
    for i, fr in enumerate(frames):
        for tr in fr.get("tracks", ()):
            if tr.get("status", "confirmed") == "confirmed":
                pos.setdefault(int(tr["id"]), {})[i] = (times[i], float(tr["x"]), float(tr["y"]))
    tarr = np.asarray(times, np.float64)
    err = np.full(len(frames), np.nan)
    for i, fr in enumerate(frames):
        target_t = times[i] + horizon_s
        if not len(tarr):
            continue
        j = int(np.searchsorted(tarr, target_t - tol_s))
        if j >= len(tarr) or abs(tarr[j] - target_t) > tol_s:
            continue
        errs = []
        for p in _preds(fr):
            tid = int(p[0])
            if only_ids is not None and tid not in only_ids:
                continue
            q = pos.get(tid, {}).get(j)
            if q is not None:
                errs.append(math.hypot(p[1] - q[1], p[2] - q[2]))
        if errs:
            err[i] = float(np.mean(errs))
    return tarr, err


def _preds(fr: Mapping[str, Any]) -> list[tuple[int, float, float]]:
    raw = fr.get("predictions", ()) or ()
    if isinstance(raw, Mapping):
        return [(int(k), float(v["x"]), float(v["y"])) for k, v in raw.items()]
    return [(int(p["track_id"]), float(p["x"]), float(p["y"])) for p in raw]


def track_table_md(rows: Sequence[TrackRow], selected: int | None = None, limit: int = 40) -> str:
    """Markdown table of the track list (selected row in bold)."""
    if not rows:
        return "_No tracks in this run._"
    lines = ["| ID | label | frames | m/s | suggest |", "|---:|:--|--:|--:|:--|"]
    for r in rows[:limit]:
        idt = f"**{r.id}**" if r.id == selected else str(r.id)
        lines.append(
            f"| {idt} | {r.label or '—'} | {r.n_points} | {r.mean_speed:.2f} | {r.suggestion} |"
        )
    if len(rows) > limit:
        lines.append(f"| … | {len(rows) - limit} more | | | |")
    return "\n".join(lines)


def fmt(v: Any, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        if math.isnan(v):
            return "—"
        return f"{v:.{digits}f}"
    return str(v)


def flatten_metrics(m: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metrics dict -> {"a.b": value} of scalars (lists and None kept as None)."""
    out: dict[str, Any] = {}
    for k, v in m.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten_metrics(v, key + "."))
        elif isinstance(v, int | float | str) or v is None:
            out[key] = v
    return out


def run_summary(frames: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Counts that compare two runs without labels: track IDs, mean detections / tracks per frame."""
    ids = {int(tr["id"]) for f in frames for tr in f.get("tracks", ())}
    n = max(1, len(frames))
    return {
        "track_ids": float(len(ids)),
        "detections_per_frame": sum(len(f.get("detections", ())) for f in frames) / n,
        "tracks_per_frame": sum(len(f.get("tracks", ())) for f in frames) / n,
    }


def _comparable(m: Mapping[str, Any] | None) -> dict[str, Any]:
    flat = flatten_metrics(m or {})
    return {k: v for k, v in flat.items() if k != "run_id" and not k.endswith("_note") and not isinstance(v, str)}


def compare_md(a: Mapping[str, Any] | None, b: Mapping[str, Any] | None, title_a: str, title_b: str) -> str:
    """Side-by-side markdown of two runs' metrics (flattened; rows = keys of either)."""
    fa = _comparable(a)
    fb = _comparable(b)
    keys = [k for k in list(fa) + [k for k in fb if k not in fa]]
    if not keys:
        return "_No metrics yet._"
    lines = [f"| metric | {title_a} | {title_b} |", "|:--|--:|--:|"]
    for k in keys:
        lines.append(f"| {k} | {fmt(fa.get(k))} | {fmt(fb.get(k))} |")
    return "\n".join(lines)


def metrics_md(m: Mapping[str, Any] | None) -> str:
    """Markdown of one run's metrics (`app.schemas.MetricsOut` shape): label counts, prediction
    RMSE / hit rate of the run's predictions next to the cv and kalman baselines, tracking metrics."""
    if not m:
        return "_No metrics yet._"
    if "error" in m and len(m) == 1:
        return f"_Metrics unavailable: {m['error']}_"
    out: list[str] = []
    c = m.get("counts") or {}
    if c:
        share = c.get("labelled_noise_share", c.get("noise_id_share"))
        out.append(
            f"**Labels:** {c.get('tracks', 0)} tracks · {c.get('pedestrian', 0)} pedestrian · "
            f"{c.get('noise', 0)} noise · {c.get('unsure', 0)} unsure · {c.get('unlabelled', 0)} unlabelled · "
            f"labelled noise-ID share {fmt(share * 100 if isinstance(share, float) else None, 1)} % "
            f"({NOISE_SHARE_DEFINITION})"
        )
    pred = m.get("prediction")
    out.append("\n**Prediction (+1 s) on pedestrian-labelled tracks**")
    if pred:
        out.append("\n| predictor | RMSE (m) | hit rate (≤ 0.3 m) | n |\n|:--|--:|--:|--:|")
        for name in ("online", "cv", "kalman"):
            p = pred.get(name)
            if p:
                hr = p.get("hit_rate")
                out.append(
                    f"| {'this run' if name == 'online' else name} | {fmt(p.get('rmse_m'))} | "
                    f"{fmt(hr * 100 if isinstance(hr, float) else None, 1)} % | {p.get('n', 0)} |"
                )
    if m.get("prediction_note"):
        out.append(f"\n_{m['prediction_note']}_")
    out.append("\n**Tracking vs ground truth**")
    tr = m.get("tracking")
    if tr:
        out.append("\n| metric | value |\n|:--|--:|")
        out += [f"| {k} | {fmt(v)} |" for k, v in tr.items()]
    if m.get("tracking_note"):
        out.append(f"\n_{m['tracking_note']}_")
    return "\n".join(out)


#: the "Mark as" button of the selected track's current label carries this mark
CURRENT_MARK = "✓ "


def label_buttons(current: str | None) -> tuple[str, ...]:
    """The "Mark as" buttons, the selected track's current label marked (``✓ noise``)."""
    return tuple(f"{CURRENT_MARK}{lab}" if lab == current else lab for lab in LABELS)


def label_of_button(value: str) -> str:
    """The label a "Mark as" button stands for (its current-label mark dropped)."""
    return value[len(CURRENT_MARK):] if value.startswith(CURRENT_MARK) else value
