"""Exports of a run: all track rows as CSV, and the pedestrian-labelled tracks as a trajectory
dataset for ``python -m pipeline train``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from app import results as R
from app.services.tracks import TracksMixin


class ExportsMixin(TracksMixin):
    """CSV exports of a run's tracks."""

    def tracks_csv(self, rid: int) -> str:
        """All track rows: t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s."""
        self.store.run_row(rid)
        return R.tracks_csv(self._points(rid))

    def _dataset(self, rid: int, track_ids: Iterable[int] | None = None) -> list[dict[str, Any]]:
        row = self.store.run_row(rid)
        sensor = self._sensor(int(row["session_id"]))
        pts = self._points(rid)
        if track_ids is None:
            labels = self._labels_map(rid)
            track_ids = [t for t, lab in labels.items() if lab == "pedestrian" and t in pts]
        return R.dataset_rows(pts, track_ids, sensor.frame_interval)

    def export_csv(self, rid: int) -> str:
        """Pedestrian-labelled tracks as a trajectory dataset
        (t,id,x,y,vx,vy,x_025s,y_025s,x_1s,y_1s), for ``python -m pipeline train --init``."""
        return R.dataset_csv(self._dataset(rid))
