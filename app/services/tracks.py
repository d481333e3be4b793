"""Tracks of a run: its track rows (cached once the run has finished), with their labels."""

from __future__ import annotations

from typing import Any

from app import results as R
from app.schemas import TracksOut
from app.services.core import ServicesCore


class TracksMixin(ServicesCore):
    """The tracks of a run."""

    def _finished(self, rid: int) -> bool:
        row = self.store.run_row(rid)
        return str(row["status"]) in ("done", "failed", "cancelled")

    def _points(self, rid: int) -> dict[int, list[dict[str, Any]]]:
        """Track rows of a run (cached once the run has finished: its results are final)."""
        with self._memo_lock:
            hit = self._points_memo.get(rid)
            if hit is not None:
                self._points_memo.move_to_end(rid)
                return hit
        finished = self._finished(rid)
        pts = R.track_points(self.store.run_frames(rid))
        if finished:
            with self._memo_lock:
                self._points_memo[rid] = pts
                while len(self._points_memo) > 16:
                    self._points_memo.popitem(last=False)
        return pts

    def _labels_map(self, rid: int) -> dict[int, str]:
        return {int(r["track_id"]): str(r["label"]) for r in self.store.current_labels(rid)}

    def tracks(self, rid: int, points: bool = True) -> TracksOut:
        """Every track of a run with its label, its pending carried label (``suggested``) and
        (optionally) its rows."""
        self.store.run_row(rid)
        summaries = R.track_summaries(self._points(rid), self._labels_map(rid), with_points=points)
        pending = {int(r["track_id"]): dict(r) for r in self.store.suggestions(rid) if r["status"] == "carried"}
        for s in summaries:
            s["suggested"] = pending.get(int(s["id"]))
        return TracksOut.model_validate({"run_id": rid, "tracks": summaries})
