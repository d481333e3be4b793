"""Track labels (pedestrian / noise / unsure): read a run's labels (with history) and store
them (`set_label`, `set_labels`: validated, all or nothing, ``label_changed`` events; the
rows are written by `app.store.Store.set_labels`, history kept). The dashboard's Label tab
calls these through `app.viz.viewer.actions`.

Labels survive re-tuning: when a batch run finishes, `carry_labels` matches its tracks to the
labelled tracks of the session's other runs in space and time (`app.services.carry`) and
stores a *carried* suggestion for each new track that follows a labelled one for most of its
life. A suggestion is not a label until the user accepts it (`accept_suggestions`: it becomes a
normal label) or labels the track otherwise (status ``changed``).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

from app.schemas import CarryCounts, CarryOut, LabelOut, LabelsOut, SuggestionOut
from app.services.carry import MATCH_RADIUS_M, MIN_OVERLAP, LabelledRun, match_tracks
from app.services.errors import BadInput
from app.services.tracks import TracksMixin
from app.store import NotFound

LABELS = ("pedestrian", "noise", "unsure")

log = logging.getLogger("app.services")


class LabelsMixin(TracksMixin):
    """Labels of a run's tracks, and labels carried to new runs."""

    def _track_ids(self, rid: int) -> set[int]:
        return set(self._points(rid))

    def labelled_runs(self, sid: int) -> dict[int, int]:
        """Run id -> number of labelled tracks, for the runs of session ``sid`` that have labels
        (one query; raises `NotFound` for an unknown session)."""
        self.store.session_row(sid)
        return self.store.labelled_track_counts(sid)

    def labels(self, rid: int, history: bool = False) -> LabelsOut:
        """The current label of each labelled track of run ``rid`` (and every change, oldest
        first, with ``history``), its carried suggestions (all statuses) and their counts."""
        self.store.run_row(rid)
        cur = [LabelOut(track_id=r["track_id"], label=r["label"], changed_at=r["changed_at"]) for r in self.store.current_labels(rid)]
        hist = (
            [LabelOut(track_id=r["track_id"], label=r["label"], changed_at=r["changed_at"]) for r in self.store.label_history(rid)]
            if history
            else None
        )
        sugg = self.suggestions(rid)
        return LabelsOut(run_id=rid, labels=cur, history=hist, suggestions=sugg, carried=_counts(sugg))

    def set_label(self, rid: int, track_id: int, label: str) -> LabelOut:
        """Label one track of a run (pedestrian / noise / unsure); history is kept."""
        out = self.set_labels(rid, {track_id: label})
        return next(lab for lab in out.labels if lab.track_id == track_id)

    def set_labels(self, rid: int, labels: Mapping[int, str]) -> LabelsOut:
        """Label several tracks at once (all or nothing). A track with a pending carried
        suggestion gets it marked ``accepted`` (same label) or ``changed`` (another one)."""
        row = self.store.run_row(rid)
        known = self._track_ids(rid)
        for tid, lab in labels.items():
            if lab not in LABELS:
                raise BadInput(f"label {lab!r} for track {tid}: expected one of {', '.join(LABELS)}")
            if int(tid) not in known:
                raise NotFound(f"track {tid} not found in run {rid}")
        now = self.store.set_labels(rid, int(row["session_id"]), {int(k): v for k, v in labels.items()})
        pending = {int(s["track_id"]): str(s["label"]) for s in self.store.suggestions(rid) if s["status"] == "carried"}
        statuses = {
            int(t): ("accepted" if pending[int(t)] == lab else "changed") for t, lab in labels.items() if int(t) in pending
        }
        if statuses:
            self.store.set_suggestion_status(rid, statuses)
        for tid, lab in labels.items():
            self.bus.emit(
                "label_changed", session_id=int(row["session_id"]), run_id=rid,
                track_id=int(tid), label=lab, changed_at=now,
            )
        return self.labels(rid)

    # ---- carried labels -----------------------------------------------------------------------
    def suggestions(self, rid: int) -> list[SuggestionOut]:
        """The labels carried to run ``rid`` (every status: carried = pending, accepted,
        changed), by track id."""
        self.store.run_row(rid)
        return [SuggestionOut.model_validate(dict(r)) for r in self.store.suggestions(rid)]

    def carry_counts(self, rid: int) -> CarryCounts:
        """How many labels were carried to run ``rid`` and what became of them."""
        return _counts(self.suggestions(rid))

    def carry_labels(
        self,
        rid: int,
        source_run_ids: Sequence[int] | None = None,
        radius_m: float = MATCH_RADIUS_M,
        min_overlap: float = MIN_OVERLAP,
    ) -> CarryOut:
        """Carry labels to run ``rid`` from labelled runs of its session (default: every other
        run with labels): each track of ``rid`` that follows a labelled track for at least
        ``min_overlap`` of its rows within ``radius_m`` metres (`app.services.carry`) gets
        that label as a pending suggestion, with the source run / track. Tracks the user has
        labelled in ``rid`` get none; pending suggestions are recomputed, accepted / changed
        ones kept. Emits ``labels_carried`` (payload: counts). Runs on its own when a batch
        run finishes. Raises `NotFound` (unknown run), `BadInput` (a source run of another
        session, or ``rid`` itself)."""
        row = self.store.run_row(rid)
        sid = int(row["session_id"])
        if not radius_m > 0:
            raise BadInput(f"radius_m: must be > 0 m, got {radius_m}")
        if not 0 < min_overlap <= 1:
            raise BadInput(f"min_overlap: must be in (0, 1], got {min_overlap}")
        labelled = self.store.labelled_track_counts(sid)
        if source_run_ids is None:
            sources = sorted(r for r in labelled if r != rid)
        else:
            sources = []
            for s in source_run_ids:
                srow = self.store.run_row(int(s))
                if int(srow["session_id"]) != sid:
                    raise BadInput(f"source_run_ids: run {s} belongs to session {srow['session_id']}, not {sid}")
                if int(s) == rid:
                    raise BadInput(f"source_run_ids: run {s} is the run labels are carried to")
                sources.append(int(s))
        runs = [LabelledRun(s, self._points(s), self._labels_map(s)) for s in sources]
        runs = [r for r in runs if r.labels]
        own = self._labels_map(rid)
        matches = match_tracks(self._points(rid), runs, radius_m, min_overlap) if runs else {}
        rows = [
            (m.track_id, m.label, m.source_run_id, m.source_track_id, m.overlap)
            for m in matches.values()
            if m.track_id not in own
        ]
        self.store.replace_suggestions(rid, rows)
        sugg = self.suggestions(rid)
        counts = _counts(sugg)
        self.bus.emit("labels_carried", session_id=sid, run_id=rid, counts=counts.model_dump())
        return CarryOut(
            run_id=rid, source_run_ids=[r.run_id for r in runs], match_radius_m=radius_m,
            min_overlap=min_overlap, suggestions=sugg, counts=counts,
        )

    def accept_suggestions(self, rid: int, track_ids: Sequence[int] | None = None) -> LabelsOut:
        """Accept carried labels of run ``rid``: those of ``track_ids`` (each must have a
        pending suggestion) or every pending one (None). They become normal labels (history
        kept, ``label_changed`` events)."""
        self.store.run_row(rid)
        pending = {s.track_id: s.label for s in self.suggestions(rid) if s.status == "carried"}
        if track_ids is None:
            chosen = pending
        else:
            missing = [int(t) for t in track_ids if int(t) not in pending]
            if missing:
                raise BadInput(f"track_ids: no pending carried label for track(s) {missing} of run {rid}")
            chosen = {int(t): pending[int(t)] for t in track_ids}
        if not chosen:
            return self.labels(rid)
        return self.set_labels(rid, chosen)

    def _on_run_done(self, sid: int, rid: int) -> None:
        """A batch run finished: carry the session's labels to it (errors are logged: the run
        itself is fine)."""
        super()._on_run_done(sid, rid)
        try:
            if any(r != rid for r in self.store.labelled_track_counts(sid)):
                self.carry_labels(rid)
        except Exception:  # noqa: BLE001 - e.g. the session deleted meanwhile
            log.warning("carrying labels to run %d failed", rid, exc_info=True)


def _counts(sugg: Sequence[SuggestionOut]) -> CarryCounts:
    st = [s.status for s in sugg]
    return CarryCounts(
        carried=len(st), pending=st.count("carried"), accepted=st.count("accepted"), changed=st.count("changed")
    )
