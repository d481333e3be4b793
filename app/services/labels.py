"""Track labels (pedestrian / noise / unsure): read a run's labels (with history) and store
them (`set_label`, `set_labels`: validated, all or nothing, ``label_changed`` events; the
rows are written by `app.store.Store.set_labels`, history kept). The dashboard's Label tab
calls these through `app.viz.viewer.actions`.
"""

from __future__ import annotations

from collections.abc import Mapping

from app.schemas import LabelOut, LabelsOut
from app.services.errors import BadInput
from app.services.tracks import TracksMixin
from app.store import NotFound

LABELS = ("pedestrian", "noise", "unsure")


class LabelsMixin(TracksMixin):
    """Labels of a run's tracks."""

    def _track_ids(self, rid: int) -> set[int]:
        return set(self._points(rid))

    def labelled_runs(self, sid: int) -> dict[int, int]:
        """Run id -> number of labelled tracks, for the runs of session ``sid`` that have labels
        (one query; raises `NotFound` for an unknown session)."""
        self.store.session_row(sid)
        return self.store.labelled_track_counts(sid)

    def labels(self, rid: int, history: bool = False) -> LabelsOut:
        self.store.run_row(rid)
        cur = [LabelOut(track_id=r["track_id"], label=r["label"], changed_at=r["changed_at"]) for r in self.store.current_labels(rid)]
        hist = (
            [LabelOut(track_id=r["track_id"], label=r["label"], changed_at=r["changed_at"]) for r in self.store.label_history(rid)]
            if history
            else None
        )
        return LabelsOut(run_id=rid, labels=cur, history=hist)

    def set_label(self, rid: int, track_id: int, label: str) -> LabelOut:
        """Label one track of a run (pedestrian / noise / unsure); history is kept."""
        out = self.set_labels(rid, {track_id: label})
        return next(lab for lab in out.labels if lab.track_id == track_id)

    def set_labels(self, rid: int, labels: Mapping[int, str]) -> LabelsOut:
        """Label several tracks at once (all or nothing)."""
        row = self.store.run_row(rid)
        known = self._track_ids(rid)
        for tid, lab in labels.items():
            if lab not in LABELS:
                raise BadInput(f"label {lab!r} for track {tid}: expected one of {', '.join(LABELS)}")
            if int(tid) not in known:
                raise NotFound(f"track {tid} not found in run {rid}")
        now = self.store.set_labels(rid, int(row["session_id"]), {int(k): v for k, v in labels.items()})
        for tid, lab in labels.items():
            self.bus.emit(
                "label_changed", session_id=int(row["session_id"]), run_id=rid,
                track_id=int(tid), label=lab, changed_at=now,
            )
        return self.labels(rid)
