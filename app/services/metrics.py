"""Metrics of a run: label counts, tracking metrics against ground truth (`app.metrics`) and
prediction scores of pedestrian-labelled tracks (online and cv / kalman baselines).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app import results as R
from app.schemas import LabelCounts, MetricsOut, PredictionScore, SuggestionOut
from app.services.labels import LABELS, _counts
from app.services.tracks import TracksMixin
from pipeline.config import SensorConfig

HIT_RADIUS_M = 0.30


class MetricsMixin(TracksMixin):
    """Scores of a run."""

    def metrics(self, rid: int) -> MetricsOut:
        """Label counts (``labelled_noise_share`` = noise / (pedestrian + noise) of the labelled
        track IDs, unsure excluded; carried suggestions counted apart), tracking metrics vs
        ground truth (if any; ``gt_noise_id_share`` there), prediction scores on
        pedestrian-labelled tracks (the run's online predictions and cv / kalman baselines)."""
        row = self.store.run_row(rid)
        sid = int(row["session_id"])
        sensor = self._sensor(sid)
        pts = self._points(rid)
        labels = {t: lab for t, lab in self._labels_map(rid).items() if t in pts}
        n = {k: sum(1 for v in labels.values() if v == k) for k in LABELS}
        pn = n["pedestrian"] + n["noise"]
        counts = LabelCounts(
            tracks=len(pts), labelled=len(labels), pedestrian=n["pedestrian"], noise=n["noise"],
            unsure=n["unsure"], unlabelled=len(pts) - len(labels),
            labelled_noise_share=(n["noise"] / pn) if pn else None,
            carried=_counts([SuggestionOut.model_validate(dict(r)) for r in self.store.suggestions(rid)]),
        )
        tracking, tracking_note = self._tracking_metrics(sid, rid, sensor)
        prediction, prediction_note = self._prediction_metrics(rid, pts, labels, sensor)
        return MetricsOut(
            run_id=rid, counts=counts, tracking=tracking, tracking_note=tracking_note,
            prediction=prediction, prediction_note=prediction_note,
        )

    def _tracking_metrics(self, sid: int, rid: int, sensor: SensorConfig) -> tuple[dict[str, Any] | None, str | None]:
        gt = self.store.ground_truth(sid)
        if not gt:
            return None, "no ground truth for this session"
        try:
            from app.metrics import tracking_metrics
        except ImportError as exc:  # pragma: no cover - depends on pipeline.metrics landing
            return None, f"tracking metrics unavailable: {exc}"
        with self._memo_lock:
            if rid in self._tracking_memo:
                return self._tracking_memo[rid], None
        finished = self._finished(rid)
        try:
            scores = tracking_metrics([dict(r) for r in gt], self.store.run_frames(rid), sensor)
        except ImportError as exc:
            return None, f"tracking metrics unavailable: {exc}"
        if finished:
            with self._memo_lock:
                self._tracking_memo[rid] = scores
                if len(self._tracking_memo) > 64:
                    self._tracking_memo.pop(next(iter(self._tracking_memo)))
        return scores, None

    def _prediction_metrics(
        self,
        rid: int,
        pts: Mapping[int, list[dict[str, Any]]],
        labels: Mapping[int, str],
        sensor: SensorConfig,
    ) -> tuple[dict[str, PredictionScore] | None, str | None]:
        peds = [t for t, lab in labels.items() if lab == "pedestrian"]
        if not peds:
            return None, "label tracks as pedestrian to score predictions"
        rows = R.dataset_rows(pts, peds, sensor.frame_interval)
        target = [r for r in rows if r["x_1s"] is not None]
        if not target:
            return None, "no pedestrian rows with a +1 s position in the same gap-free track"
        out: dict[str, PredictionScore] = {}
        online = [
            math.hypot(r["x_pred_1s"] - r["x_1s"], r["y_pred_1s"] - r["y_1s"])
            for r in target
            if r["x_pred_1s"] is not None
        ]
        out["online"] = _score(online)
        try:
            from app.metrics import baseline_errors
        except ImportError:  # pragma: no cover
            return out, "baselines unavailable"
        note = None
        for kind in ("cv", "kalman"):
            try:
                out[kind] = _score(baseline_errors(kind, pts, peds, sensor.frame_interval))
            except ImportError as exc:
                note = f"baselines unavailable: {exc}"
        return out, note


def _score(errors: Sequence[float]) -> PredictionScore:
    if not errors:
        return PredictionScore(rmse_m=None, hit_rate=None, n=0)
    e = np.asarray(errors, dtype=np.float64)
    return PredictionScore(
        rmse_m=float(np.sqrt(np.mean(e**2))), hit_rate=float(np.mean(e <= HIT_RADIUS_M)), n=int(e.size)
    )
