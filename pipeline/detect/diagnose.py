"""Detection quality against a simulator's ground truth (``python -m pipeline detect-quality``).

For every frame after warm-up, the visible ground-truth pedestrians inside the image
(``ground_truth.csv``: ``frame,t,id,x,y,vx,vy,visible``) are compared with the frame's final
detections:

- recall at 0.3 m / 0.5 m: share of visible GT with a detection within that distance;
- FP per frame: detections with no visible GT within 0.5 m (GT that is not visible, or
  outside the image, does not make a detection false: don't-care);
- centroid RMSE: root-mean-square distance of each visible GT to its nearest detection, over
  the GT that have one within 0.5 m;
- multi share: share of visible GT with more than one detection within 1.0 m that is nearer to
  it than to any other visible GT (fragments);
- jump RMSE: frame-to-frame change of (detection - GT) offset for a GT matched in two
  consecutive frames (centroid stability, in metres);
- why missed: for each visible GT with no detection within 0.5 m, the stage that removed the
  nearest candidate within 0.5 m (``blue_extent``, ``consolidate``), or, when no candidate
  was near, what its pixels were (within 0.25 m of the GT): ``red`` (absorbed into the red
  band), ``masked_box`` (blue pixels, the GT inside a red or occlusion box), ``masked_rim``
  (blue pixels dropped by the rim around red structure or the exclusion mask), ``dbscan`` (candidate
  pixels that formed no cluster), ``blue_low`` / ``no_foreground`` (no blue pixels / no
  foreground at all).

Detections are produced by the full pipeline (detect + the configured tracker, so the tracker's
protection discs feed back into PaTS as in ``track``); ``--no-track`` runs detection alone.
"""

from __future__ import annotations

import argparse
import csv
import json
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pipeline.argtypes import positive_int
from pipeline.config import Params, SensorConfig
from pipeline.detect.types import DetectionResult

MATCH_M = 0.5
NEAR_M = 0.3
MULTI_M = 1.0
PIXEL_PROBE_M = 0.25


@dataclass(frozen=True)
class GroundTruth:
    """Visible ground truth per frame: frame index -> (ids (K,), xy (K, 2) metres)."""

    frames: dict[int, tuple[NDArray[np.int64], NDArray[np.float64]]]


def load_visible_gt(path: str | Path, sensor: SensorConfig) -> GroundTruth:
    """Visible ground truth inside the sensor's image area, grouped by frame."""
    per: dict[int, tuple[list[int], list[tuple[float, float]]]] = {}
    with Path(path).open(newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            if int(float(row["visible"])) != 1:
                continue
            x, y = float(row["x"]), float(row["y"])
            if not (sensor.fov_x[0] <= x <= sensor.fov_x[1] and sensor.fov_y[0] <= y <= sensor.fov_y[1]):
                continue
            ids, xy = per.setdefault(int(row["frame"]), ([], []))
            ids.append(int(row["id"]))
            xy.append((x, y))
    return GroundTruth(
        frames={
            k: (np.asarray(v[0], dtype=np.int64), np.asarray(v[1], dtype=np.float64).reshape(-1, 2))
            for k, v in per.items()
        }
    )


@dataclass
class QualityAccumulator:
    """Running sums of the detection-quality figures over frames (see the module docstring)."""

    frames: int = 0
    gt: int = 0
    hit_near: int = 0
    hit_match: int = 0
    multi: int = 0
    detections: int = 0
    false_pos: int = 0
    sq_err: float = 0.0
    n_err: int = 0
    sq_jump: float = 0.0
    n_jump: int = 0
    why: Counter[str] = field(default_factory=Counter)
    _last_offset: dict[int, tuple[int, float, float]] = field(default_factory=dict)

    def add(
        self,
        res: DetectionResult,
        gt_ids: NDArray[np.int64],
        gt_xy: NDArray[np.float64],
        sensor: SensorConfig,
    ) -> None:
        """Score one frame's result against its visible ground truth (K ids, (K, 2) metres)."""
        if res.warming_up:
            return
        self.frames += 1
        det = np.asarray([[d.x, d.y] for d in res.detections], dtype=np.float64).reshape(-1, 2)
        self.detections += det.shape[0]
        k = gt_xy.shape[0]
        self.gt += k
        if det.shape[0] and k:
            dist = np.hypot(gt_xy[:, None, 0] - det[None, :, 0], gt_xy[:, None, 1] - det[None, :, 1])
        else:
            dist = np.full((k, det.shape[0]), np.inf)
        if det.shape[0]:
            self.false_pos += int(np.count_nonzero(~(dist <= MATCH_M).any(axis=0))) if k else det.shape[0]
        for i in range(k):
            row = dist[i]
            dmin = float(row.min()) if row.size else np.inf
            # fragments: detections within 1 m whose nearest visible GT is this one
            own = (dist[:, :] >= row[None, :]).all(axis=0) if row.size else row.astype(bool)
            self.multi += int(np.count_nonzero((row <= MULTI_M) & own) > 1)
            gid = int(gt_ids[i])
            if dmin <= NEAR_M:
                self.hit_near += 1
            if dmin <= MATCH_M:
                self.hit_match += 1
                self.sq_err += dmin * dmin
                self.n_err += 1
                j = int(row.argmin())
                off = (det[j, 0] - gt_xy[i, 0], det[j, 1] - gt_xy[i, 1])
                last = self._last_offset.get(gid)
                if last is not None and last[0] == res.frame_index - 1:
                    self.sq_jump += (off[0] - last[1]) ** 2 + (off[1] - last[2]) ** 2
                    self.n_jump += 1
                self._last_offset[gid] = (res.frame_index, off[0], off[1])
            else:
                self.why[why_missed(res, gt_xy[i], sensor)] += 1

    def summary(self) -> dict[str, Any]:
        """The figures as a JSON-able dict."""
        def share(a: int, b: int) -> float:
            return round(a / b, 4) if b else float("nan")

        return {
            "frames": self.frames,
            "visible_gt": self.gt,
            "recall_0.3": share(self.hit_near, self.gt),
            "recall_0.5": share(self.hit_match, self.gt),
            "detections_per_frame": round(self.detections / max(self.frames, 1), 3),
            "fp_per_frame": round(self.false_pos / max(self.frames, 1), 3),
            "centroid_rmse_m": round(float(np.sqrt(self.sq_err / self.n_err)), 4) if self.n_err else None,
            "jump_rmse_m": round(float(np.sqrt(self.sq_jump / self.n_jump)), 4) if self.n_jump else None,
            "multi_share": share(self.multi, self.gt),
            "missed_because": dict(self.why.most_common()),
        }


def why_missed(res: DetectionResult, xy: NDArray[np.float64], sensor: SensorConfig) -> str:
    """Why a visible GT at ``xy`` (metres) has no detection within 0.5 m (see module docstring)."""
    best: tuple[float, str] | None = None
    for rem in res.removed:
        c = rem.cluster
        if c.band != "blue":
            continue
        d = float(np.hypot(c.x - xy[0], c.y - xy[1]))
        if d <= MATCH_M and (best is None or d < best[0]):
            best = (d, rem.stage)
    if best is not None:
        return best[1]
    px = sensor.pixel_size
    r = int(np.ceil(PIXEL_PROBE_M / px))
    col = int(np.floor((xy[0] - sensor.fov_x[0]) / px))
    row = int(np.floor((xy[1] - sensor.fov_y[0]) / px))
    h, w = res.scores.shape
    r0, r1, c0, c1 = max(row - r, 0), min(row + r + 1, h), max(col - r, 0), min(col + r + 1, w)
    if r0 >= r1 or c0 >= c1:
        return "outside"
    yy, xx = np.mgrid[r0:r1, c0:c1]
    disc = (yy - row) ** 2 + (xx - col) ** 2 <= r * r

    def n(mask: NDArray[np.bool_]) -> int:
        return int(np.count_nonzero(mask[r0:r1, c0:c1] & disc))

    if n(res.candidate_mask) >= 15:
        return "dbscan"
    if n(res.blue_mask) >= 15:
        for b in (*res.occlusion_boxes, *(c.box_px for c in res.red_clusters)):
            if b.col0 <= col <= b.col1 and b.row0 <= row <= b.row1:
                return "masked_box"
        return "masked_rim"
    if n(res.red_mask) >= 15:
        return "red"
    if n(res.foreground) >= 15:
        return "blue_low"
    return "no_foreground"


def load_params(path: str | None) -> Params:
    """Root `Params` from a file holding the root model or only `DetectParams` (None = defaults)."""
    if path is None:
        return Params()
    from pipeline.detect.profiles import load_params_arg

    return load_params_arg(path)


def detect_quality(
    session: str | Path,
    params: Params,
    with_tracker: bool = True,
    limit: int | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Detection-quality figures of one session (folder with ``frames/`` and ``ground_truth.csv``)."""
    from pipeline.detect.step import Detector
    from pipeline.frames import open_session
    from pipeline.runner import run_session

    session = Path(session)
    gt_path = session / "ground_truth.csv"
    if not gt_path.is_file():
        raise FileNotFoundError(f"{gt_path}: no ground truth in this session")
    source = open_session(session)
    sensor = source.sensor
    gt = load_visible_gt(gt_path, sensor)
    acc = QualityAccumulator()
    empty = (np.zeros(0, dtype=np.int64), np.zeros((0, 2)))

    def on_det(res: DetectionResult) -> None:
        ids, xy = gt.frames.get(res.frame_index, empty)
        acc.add(res, ids, xy, sensor)

    if with_tracker:
        run_session(session, params, limit=limit, progress=progress, on_result=lambda r: on_det(r.detection))
    else:
        det = Detector(sensor, params.detect)
        for i, frame in enumerate(source):
            if limit is not None and i >= limit:
                break
            on_det(det.step(frame))
    out = acc.summary()
    out["session"] = str(session)
    return out


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("detect-quality", help="score detections against a session's ground truth")
    p.add_argument("sessions", nargs="+", help="session folders holding frames/ and ground_truth.csv")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--params", default=None, help="params JSON/YAML (root Params or DetectParams)")
    which.add_argument(
        "--profile", default=None, help="named profile in pipeline/profiles (e.g. sim_tuned); not with --params"
    )
    p.add_argument("--no-track", action="store_true", help="detection alone (no protection feedback)")
    p.add_argument("--limit", type=positive_int, default=None, help="first N frames only (N >= 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object per session")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.profile is not None:
        from pipeline.detect.profiles import load_profile

        params = load_profile(args.profile)
    else:
        params = load_params(args.params)
    for s in args.sessions:
        q = detect_quality(s, params, not args.no_track, args.limit, progress=not args.json)
        if args.json:
            print(json.dumps(q))
        else:
            print(format_quality(q))
    return 0


def format_quality(q: dict[str, Any]) -> str:
    """Human-readable block of one session's figures."""
    lines = [f"{q['session']}: {q['frames']} frames, {q['visible_gt']} visible GT"]
    for k in ("recall_0.3", "recall_0.5", "detections_per_frame", "fp_per_frame",
              "centroid_rmse_m", "jump_rmse_m", "multi_share"):
        lines.append(f"  {k:22s} {q[k]}")
    lines.append("  missed because         " + ", ".join(f"{k} {v}" for k, v in q["missed_because"].items()))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run only this command (for tests)."""
    parser = argparse.ArgumentParser(prog="detect-quality")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(["detect-quality", *(argv or [])])
    return int(args.func(args))

