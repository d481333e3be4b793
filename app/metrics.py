"""Metrics over stored runs: tracking vs ground truth, prediction baselines on labelled tracks.

Thin adapters from the app's stored dicts to `pipeline.metrics` / `pipeline.predict`; they
raise ImportError while those stages are missing (the services report it as a note).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app import results as R
from pipeline.config import SensorConfig

GT_COLUMNS = ("frame", "t", "id", "x", "y", "vx", "vy", "visible")
#: keys of `pipeline.metrics.tracking.TrackingScores` renamed in the app's tracking metrics:
#: gt_noise_id_share = track IDs matched to ground truth in under half of their rows / all
#: track IDs (not `app.schemas.LabelCounts.labelled_noise_share`, which counts labels)
GT_RENAMES = {"noise_id_share": "gt_noise_id_share", "noise_ids": "gt_noise_ids"}


def tracking_metrics(
    gt_rows: Sequence[Mapping[str, Any]],
    frames: Sequence[Mapping[str, Any]],
    sensor: SensorConfig,
    radius_m: float = 0.5,
) -> dict[str, Any]:
    """CLEAR MOT / identity / HOTA scores (`pipeline.metrics.tracking.evaluate`) of a run's
    track rows against the session's ground truth, by the rules of ``evaluate-tracking``:
    every reported row (coasting ones too, as in ``tracks.csv``), ground truth that is
    invisible or outside the sensor's image area is don't-care. Keys as ``TrackingScores``
    except `GT_RENAMES` (``gt_noise_id_share``, ``gt_noise_ids``)."""
    import pandas as pd

    from pipeline.metrics.tracking import evaluate, sensor_fov

    rows = [
        {"frame": fr["index"], "t": tr["t"], "id": tr["id"], "x": tr["x"], "y": tr["y"]}
        for fr in frames
        for tr in fr["tracks"]
    ]
    tracks = pd.DataFrame(rows, columns=["frame", "t", "id", "x", "y"])
    gt = pd.DataFrame([dict(r) for r in gt_rows], columns=list(GT_COLUMNS))
    if frames:
        done = {int(fr["index"]) for fr in frames}
        gt = gt[gt["frame"].isin(done)]
    scores = evaluate(tracks, gt, radius=radius_m, fov=sensor_fov(sensor)).as_dict()
    # one name per figure in the app: the ground-truth noise-ID share is not the labelled one
    renamed = {GT_RENAMES.get(k, k): v for k, v in scores.items()}
    return {k: (float(v) if isinstance(v, float) else v) for k, v in renamed.items()}


def baseline_errors(
    kind: str,
    points: Mapping[int, Sequence[Mapping[str, Any]]],
    track_ids: Sequence[int],
    frame_interval: float,
) -> list[float]:
    """+1 s errors (m) of a baseline predictor ('cv' or 'kalman') on the given tracks.

    For each row with a +1 s target in its gap-free segment, the predictor sees the segment's
    rows up to and including that row.
    """
    from pipeline.predict.api import make_predictor
    from pipeline.predict.params import PredictorParams
    from pipeline.predict.types import History

    predictor = make_predictor(PredictorParams.model_validate({"kind": kind}))
    if predictor is None:
        return []
    k1 = max(1, round(1.0 / frame_interval))
    histories: list[History] = []
    targets: list[tuple[float, float]] = []
    for tid in track_ids:
        for si, seg in enumerate(R.segments(points.get(tid, ()), frame_interval)):
            arr = {k: np.asarray([p[k] for p in seg], dtype=np.float64) for k in ("t", "x", "y", "vx", "vy")}
            for i in range(len(seg) - k1):
                histories.append(
                    History(
                        t=arr["t"][: i + 1], x=arr["x"][: i + 1], y=arr["y"][: i + 1],
                        vx=arr["vx"][: i + 1], vy=arr["vy"][: i + 1],
                        key=(tid, si),  # one track segment: its prefixes share filter states
                    )
                )
                targets.append((float(seg[i + k1]["x"]), float(seg[i + k1]["y"])))
    if not histories:
        return []
    xy = np.asarray(predictor.predict(histories), dtype=np.float64)
    tg = np.asarray(targets, dtype=np.float64)
    return [float(e) for e in np.hypot(xy[:, 0] - tg[:, 0], xy[:, 1] - tg[:, 1])]
