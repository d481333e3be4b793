"""Scoring point tracks against simulator ground truth (CLEAR MOT, Identity, HOTA).

``evaluate(tracks, gt, radius)`` wraps maintained libraries: motmetrics for MOTA, MOTP, IDF1,
ID switches, fragmentations and mostly tracked / lost, and trackeval's HOTA metric, both fed
with Euclidean distances between point tracks and ground-truth positions (a match needs
distance <= radius; HOTA similarity is ``max(0, 1 - d / radius)``).

Ground truth rows with ``visible == 0`` are don't-care regions: per frame, hypotheses are first
matched (Hungarian, within the radius) against all ground truth; hypotheses matched to an
invisible pedestrian, or unmatched but within the radius of one, are removed, and invisible
pedestrians are removed too. So they are neither misses, false positives nor matches. With a
``fov`` (the image area ``(x_min, x_max, y_min, y_max)`` in metres), ground truth outside it is
don't-care as well: a pedestrian outside the image cannot be seen in it.

Frames are matched by the ``frame`` column when both files have one, else each track row is
mapped to the ground-truth frame with the nearest ``t`` (within half the median frame step).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

if TYPE_CHECKING:
    from pipeline.config import SensorConfig

F64 = NDArray[np.float64]

MM_METRICS: tuple[str, ...] = (
    "mota",
    "motp",
    "idf1",
    "idp",
    "idr",
    "precision",
    "recall",
    "num_switches",
    "num_fragmentations",
    "mostly_tracked",
    "partially_tracked",
    "mostly_lost",
    "num_unique_objects",
    "num_objects",
    "num_matches",
    "num_false_positives",
    "num_misses",
    "num_frames",
)


@dataclass(frozen=True)
class TrackingScores:
    """Scores of one tracks file against one ground truth.

    mota, idf1, hota, deta, assa, precision, recall: fractions (mota may be negative);
    motp_m: mean distance (m) of matches; id_switches, fragmentations: counts; mostly_tracked /
    partially_tracked / mostly_lost: ground-truth pedestrians covered >= 80 %, 20-80 %, < 20 %;
    n_gt_ids, n_track_ids: distinct IDs scored; false_tracks: track IDs matched to no
    pedestrian in any frame; noise_ids: track IDs matched in under half of their rows;
    noise_id_share = noise_ids / n_track_ids.
    """

    radius_m: float
    mota: float
    motp_m: float
    idf1: float
    idp: float
    idr: float
    hota: float
    deta: float
    assa: float
    precision: float
    recall: float
    id_switches: int
    fragmentations: int
    mostly_tracked: int
    partially_tracked: int
    mostly_lost: int
    n_gt_ids: int
    n_track_ids: int
    false_tracks: int
    noise_ids: int
    noise_id_share: float
    num_frames: int
    num_objects: int
    num_matches: int
    num_false_positives: int
    num_misses: int
    removed_dont_care: int

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def load_tracks(path: str | Path) -> pd.DataFrame:
    """Read a pipeline tracks CSV (needs t, id, x, y; frame is optional: without it, or with
    an empty frame cell anywhere, rows are matched to ground-truth frames by time)."""
    df = _read(path)
    _require(df, ("t", "id", "x", "y"), path)
    if "frame" in df.columns and (df["frame"].str.strip() == "").any():
        df = df.drop(columns="frame")
    return _numeric(df, path, ("t", "x", "y"), ("frame",) if "frame" in df.columns else ())


def load_ground_truth(path: str | Path) -> pd.DataFrame:
    """Read a simulator ground-truth CSV (needs frame, t, id, x, y; visible defaults to 1)."""
    df = _read(path)
    _require(df, ("frame", "t", "id", "x", "y"), path)
    ints = ("frame", "visible") if "visible" in df.columns else ("frame",)
    df = _numeric(df, path, ("t", "x", "y"), ints)
    if "visible" not in df.columns:
        df["visible"] = 1
    elif not df["visible"].isin((0, 1)).all():
        r = int(np.flatnonzero(~df["visible"].isin((0, 1)).to_numpy())[0])
        raise ValueError(f"{path}: line {r + 2}: column 'visible' must be 0 or 1, got {df['visible'].iat[r]}")
    return df


def _read(path: str | Path) -> pd.DataFrame:
    """The CSV as text cells (nothing converted yet, so errors can quote the cell)."""
    try:
        return pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    except FileNotFoundError:
        raise ValueError(f"{path}: cannot read (No such file or directory)") from None
    except pd.errors.EmptyDataError:
        raise ValueError(f"{path}: empty file (expected a CSV header)") from None
    except (pd.errors.ParserError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV file ({exc})") from exc


def _numeric(
    df: pd.DataFrame, path: str | Path, floats: tuple[str, ...], ints: tuple[str, ...]
) -> pd.DataFrame:
    """Convert the named columns: finite floats / integers; the first bad cell is named by its
    file line (header = line 1) and column. ``id`` must be non-empty; it becomes int64 when
    every id is a whole number, else it stays the text as read."""
    out = df.copy()
    ids = out["id"].str.strip()
    if (ids == "").any():
        r = int(np.flatnonzero((ids == "").to_numpy())[0])
        raise ValueError(f"{path}: line {r + 2}: column 'id' is empty")
    num_ids = pd.to_numeric(ids, errors="coerce")
    out["id"] = num_ids.astype(np.int64) if num_ids.notna().all() and (num_ids % 1 == 0).all() else ids
    for col in floats + ints:
        v = pd.to_numeric(out[col], errors="coerce").to_numpy(dtype=np.float64)
        bad = ~np.isfinite(v)
        what = "a finite number"
        if col in ints:
            bad |= np.isfinite(v) & (v % 1 != 0)
            what = "an integer"
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"{path}: line {r + 2}: column '{col}': {df[col].iat[r]!r} is not {what}"
            )
        out[col] = v.astype(np.int64) if col in ints else v
    return out


def _require(df: pd.DataFrame, cols: tuple[str, ...], path: str | Path) -> None:
    missing = [c for c in cols if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")


def _frames_for_tracks(tracks: pd.DataFrame, gt: pd.DataFrame) -> NDArray[np.int64]:
    if "frame" in tracks.columns and tracks["frame"].notna().all():
        return tracks["frame"].to_numpy(dtype=np.int64)
    gt_frames = gt.drop_duplicates("frame").sort_values("t")
    gt_t = gt_frames["t"].to_numpy(dtype=np.float64)
    gt_f = gt_frames["frame"].to_numpy(dtype=np.int64)
    if gt_t.size == 0:
        return np.full(len(tracks), -1, dtype=np.int64)
    tt = tracks["t"].to_numpy(dtype=np.float64)
    k = np.clip(np.searchsorted(gt_t, tt), 1, max(1, gt_t.size - 1))
    if gt_t.size == 1:
        k = np.zeros_like(k)
        nearest = k
    else:
        left, right = gt_t[k - 1], gt_t[k]
        nearest = np.where(np.abs(tt - left) <= np.abs(tt - right), k - 1, k)
    step = float(np.median(np.diff(gt_t))) if gt_t.size > 1 else np.inf
    ok = np.abs(gt_t[nearest] - tt) <= step / 2.0 + 1e-9
    return np.where(ok, gt_f[nearest], -1)


def _dist(a: F64, b: F64) -> F64:
    if a.shape[0] == 0 or b.shape[0] == 0:
        return np.zeros((a.shape[0], b.shape[0]))
    d = a[:, None, :] - b[None, :, :]
    return np.asarray(np.sqrt((d**2).sum(-1)), dtype=np.float64)


@dataclass(frozen=True)
class _Frame:
    gt_ids: NDArray[np.int64]
    gt_xy: F64
    hyp_ids: NDArray[np.int64]
    hyp_xy: F64


def prepare_frames(
    tracks: pd.DataFrame, gt: pd.DataFrame, radius: float
) -> tuple[list[tuple[int, _Frame]], int]:
    """Per-frame visible ground truth and hypotheses after don't-care removal.

    Returns ``([(frame, _Frame), ...] sorted by frame, number of hypotheses removed)``.
    """
    tr = tracks.copy()
    tr["_frame"] = _frames_for_tracks(tracks, gt)
    tr = tr[tr["_frame"] >= 0]
    frames = sorted(set(gt["frame"].astype(int)) | set(tr["_frame"].astype(int)))
    gt_by = {int(k): g for k, g in gt.groupby("frame")}
    tr_by = {int(k): g for k, g in tr.groupby("_frame")}
    out: list[tuple[int, _Frame]] = []
    removed = 0
    empty_xy = np.zeros((0, 2))
    empty_id = np.zeros(0, dtype=np.int64)
    for f in frames:
        g = gt_by.get(f)
        h = tr_by.get(f)
        g_ids = g["id"].to_numpy(np.int64) if g is not None else empty_id
        g_xy = g[["x", "y"]].to_numpy(np.float64) if g is not None else empty_xy
        g_vis = g["visible"].to_numpy().astype(bool) if g is not None else np.zeros(0, bool)
        h_ids = h["id"].to_numpy(np.int64) if h is not None else empty_id
        h_xy = h[["x", "y"]].to_numpy(np.float64) if h is not None else empty_xy
        keep_h = np.ones(h_ids.shape[0], dtype=bool)
        if (~g_vis).any() and h_ids.size:
            d = _dist(g_xy, h_xy)
            c = np.where(d <= radius, d, 1e6)
            rows, cols = linear_sum_assignment(c)
            for r, k in zip(rows, cols, strict=True):
                if d[r, k] <= radius and not g_vis[r]:
                    keep_h[k] = False
            matched = {int(k) for r, k in zip(rows, cols, strict=True) if d[r, k] <= radius}
            near_dc = (d[~g_vis] <= radius).any(axis=0)
            for k in range(h_ids.size):
                if k not in matched and near_dc[k]:
                    keep_h[k] = False
        removed += int((~keep_h).sum())
        out.append((f, _Frame(g_ids[g_vis], g_xy[g_vis], h_ids[keep_h], h_xy[keep_h])))
    return out, removed


def _hota(frames: list[tuple[int, _Frame]], radius: float) -> dict[str, float]:
    from trackeval.metrics import HOTA

    gt_map: dict[int, int] = {}
    tr_map: dict[int, int] = {}
    data: dict[str, Any] = {"gt_ids": [], "tracker_ids": [], "similarity_scores": []}
    n_gt = n_tr = 0
    for _, fr in frames:
        g = np.array([gt_map.setdefault(int(i), len(gt_map)) for i in fr.gt_ids], dtype=int)
        h = np.array([tr_map.setdefault(int(i), len(tr_map)) for i in fr.hyp_ids], dtype=int)
        sim = np.clip(1.0 - _dist(fr.gt_xy, fr.hyp_xy) / radius, 0.0, 1.0)
        data["gt_ids"].append(g)
        data["tracker_ids"].append(h)
        data["similarity_scores"].append(sim)
        n_gt += g.size
        n_tr += h.size
    data.update(
        num_gt_ids=len(gt_map),
        num_tracker_ids=len(tr_map),
        num_gt_dets=n_gt,
        num_tracker_dets=n_tr,
        num_timesteps=len(frames),
    )
    res = HOTA().eval_sequence(data)
    return {
        "hota": float(np.mean(res["HOTA"])),
        "deta": float(np.mean(res["DetA"])),
        "assa": float(np.mean(res["AssA"])),
    }


Fov = tuple[float, float, float, float]


def evaluate(
    tracks: pd.DataFrame, gt: pd.DataFrame, radius: float = 0.5, fov: Fov | None = None
) -> TrackingScores:
    """Score point tracks against ground truth; see the module docstring for the rules.

    Parameters
    ----------
    tracks : rows with t, id, x, y (m) and optionally frame (one row per track per frame).
    gt : rows with frame, t, id, x, y (m) and visible (0/1).
    radius : match distance (m); a hypothesis farther than this from a pedestrian cannot match.
    fov : image area (x_min, x_max, y_min, y_max) in metres; ground truth outside it is
        don't-care. None: no such clipping.
    """
    import motmetrics as mm

    if radius <= 0:
        raise ValueError(f"radius must be positive, got {radius}")
    if fov is not None:
        x0, x1, y0, y1 = fov
        inside = gt["x"].between(x0, x1) & gt["y"].between(y0, y1)
        gt = gt.assign(visible=np.where(inside, gt["visible"], 0))
    frames, removed = prepare_frames(tracks, gt, radius)
    acc = mm.MOTAccumulator(auto_id=False)
    life: dict[int, int] = {}
    for f, fr in frames:
        d = _dist(fr.gt_xy, fr.hyp_xy)
        d = np.where(d <= radius, d, np.nan)
        acc.update(fr.gt_ids.tolist(), fr.hyp_ids.tolist(), d, frameid=f)
        for h in fr.hyp_ids.tolist():
            life[h] = life.get(h, 0) + 1
    summary = mm.metrics.create().compute(acc, metrics=list(MM_METRICS), name="s")
    m = {k: summary.loc["s", k] for k in MM_METRICS}
    ev = acc.mot_events
    matched = ev[ev["Type"].isin(["MATCH", "SWITCH"])]
    match_count = matched.groupby("HId").size().to_dict() if len(matched) else {}
    false_tracks = sum(1 for h in life if match_count.get(h, 0) == 0)
    noise = sum(1 for h, n in life.items() if match_count.get(h, 0) * 2 < n)
    hota = _hota(frames, radius)

    def num(v: Any) -> float:
        x = float(v)
        return 0.0 if np.isnan(x) else x

    n_tr = len(life)
    return TrackingScores(
        radius_m=radius,
        mota=num(m["mota"]),
        motp_m=num(m["motp"]),
        idf1=num(m["idf1"]),
        idp=num(m["idp"]),
        idr=num(m["idr"]),
        hota=hota["hota"],
        deta=hota["deta"],
        assa=hota["assa"],
        precision=num(m["precision"]),
        recall=num(m["recall"]),
        id_switches=int(m["num_switches"]),
        fragmentations=int(m["num_fragmentations"]),
        mostly_tracked=int(m["mostly_tracked"]),
        partially_tracked=int(m["partially_tracked"]),
        mostly_lost=int(m["mostly_lost"]),
        n_gt_ids=int(m["num_unique_objects"]),
        n_track_ids=n_tr,
        false_tracks=false_tracks,
        noise_ids=noise,
        noise_id_share=noise / n_tr if n_tr else 0.0,
        num_frames=int(m["num_frames"]),
        num_objects=int(m["num_objects"]),
        num_matches=int(m["num_matches"]),
        num_false_positives=int(m["num_false_positives"]),
        num_misses=int(m["num_misses"]),
        removed_dont_care=removed,
    )


def sensor_fov(sensor: SensorConfig) -> Fov:
    """A sensor's image area, (x_min, x_max, y_min, y_max) in metres: the ``fov`` of `evaluate`."""
    return (sensor.fov_x[0], sensor.fov_x[1], sensor.fov_y[0], sensor.fov_y[1])


def session_fov(gt_csv: str | Path) -> Fov:
    """Image area of the session a ground-truth file belongs to (its ``session.json`` sensor,
    else the default sensor): (x_min, x_max, y_min, y_max) in metres."""
    from pipeline.config import SensorConfig
    from pipeline.frames import session_sensor

    return sensor_fov(session_sensor(Path(gt_csv).parent) or SensorConfig())


def evaluate_files(
    tracks_csv: str | Path, gt_csv: str | Path, radius: float = 0.5, clip_fov: bool = True
) -> TrackingScores:
    """`evaluate` on a tracks CSV and a ground-truth CSV (ground truth outside the session's
    image area is don't-care unless ``clip_fov`` is False)."""
    fov = session_fov(gt_csv) if clip_fov else None
    return evaluate(load_tracks(tracks_csv), load_ground_truth(gt_csv), radius, fov)


def format_scores(s: TrackingScores) -> str:
    """A short human-readable block."""
    return "\n".join(
        [
            f"radius        {s.radius_m:.2f} m",
            f"MOTA          {s.mota:.3f}",
            f"MOTP          {s.motp_m:.3f} m",
            f"IDF1          {s.idf1:.3f}",
            f"HOTA          {s.hota:.3f}  (DetA {s.deta:.3f}, AssA {s.assa:.3f})",
            f"ID switches   {s.id_switches}",
            f"fragmentations {s.fragmentations}",
            f"MT / PT / ML  {s.mostly_tracked} / {s.partially_tracked} / {s.mostly_lost}"
            f"  of {s.n_gt_ids} pedestrians",
            f"track IDs     {s.n_track_ids}  (false tracks {s.false_tracks}, "
            f"noise IDs {s.noise_ids} = {100 * s.noise_id_share:.1f} %)",
            f"matches / FP / misses  {s.num_matches} / {s.num_false_positives} / {s.num_misses}",
        ]
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "evaluate-tracking", help="score a tracks CSV against a ground-truth CSV (MOTA, IDF1, HOTA)"
    )
    p.add_argument("--tracks", required=True, type=Path, help="tracks.csv from `track`")
    p.add_argument("--gt", required=True, type=Path, help="ground_truth.csv of the session")
    p.add_argument("--radius", type=float, default=0.5, help="match distance in metres")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--no-fov",
        action="store_true",
        help="score ground truth outside the image area too (default: don't-care)",
    )
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    scores = evaluate_files(args.tracks, args.gt, args.radius, clip_fov=not args.no_fov)
    if args.json:
        print(json.dumps(scores.as_dict(), sort_keys=True))
    else:
        print(format_scores(scores), file=sys.stdout)
    return 0
