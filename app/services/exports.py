"""Exports of a run: all track rows as CSV (with labels), the labelled dataset (every track row
with its label, for ``python -m pipeline train`` and ``python -m pipeline tune --objective
labels``) and the MOTChallenge text format (for other scoring tools).

Label columns: ``label`` is the user's label (``pedestrian``, ``noise``, ``unsure``; an
accepted carried label is a user label) or, for a track with a pending carried suggestion, the
suggested label; empty when neither. ``label_source`` says which: ``user``, ``carried`` or
empty.

MOTChallenge mapping (`mot_txt`): one line per track row,
``frame,id,bb_left,bb_top,w,h,conf,x,y,z`` with frame = the frame index + 1 (MOT frames start
at 1), id = the track id, the box a fixed ``MOT_BOX_M`` (0.5 m) square centred on the track's
position in world metres (bb_left = x - 0.25, bb_top = y - 0.25, w = h = 0.5), conf = 1 for a
confirmed row and 0.5 for a coasting one, and x, y the world position (m), z = 0 (the sensor's
ground plane). Scoring tools that match by box IoU then compare positions in metres.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from app import results as R
from app.services.errors import BadInput
from app.services.tracks import TracksMixin

LABELLED_CSV_COLUMNS = (
    "t", "frame", "id", "x", "y", "vx", "vy", "status",
    "x_025s", "y_025s", "x_1s", "y_1s", "label", "label_source",
)
MOT_BOX_M = 0.5
MOT_COLUMNS = ("frame", "id", "bb_left", "bb_top", "w", "h", "conf", "x", "y", "z")
LABEL_FILTERS = ("pedestrian", "noise", "unsure", "unlabelled")


def _fmt(v: float | None) -> str:
    return "" if v is None else repr(float(v))


class ExportsMixin(TracksMixin):
    """CSV / text exports of a run's tracks."""

    def _label_columns(self, rid: int) -> dict[int, tuple[str, str]]:
        """Track id -> (label, label_source) (module doc)."""
        out = {
            int(r["track_id"]): (str(r["label"]), "carried")
            for r in self.store.suggestions(rid)
            if r["status"] == "carried"
        }
        out.update({t: (lab, "user") for t, lab in self._labels_map(rid).items()})
        return out

    def _filtered_ids(self, rid: int, label: str | None) -> list[int]:
        pts = self._points(rid)
        if label is None:
            return sorted(pts)
        if label not in LABEL_FILTERS:
            raise BadInput(f"label {label!r}: expected one of {', '.join(LABEL_FILTERS)}")
        user = self._labels_map(rid)
        if label == "unlabelled":
            return sorted(t for t in pts if t not in user)
        return sorted(t for t in pts if user.get(t) == label)

    def tracks_csv(self, rid: int) -> str:
        """All track rows: t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s,label,label_source
        (the shared pipeline-tracks columns, then the label columns of the module doc)."""
        self.store.run_row(rid)
        base = R.tracks_csv(self._points(rid)).splitlines()
        labels = self._label_columns(rid)
        out = [f"{base[0]},label,label_source"]
        id_col = R.TRACKS_CSV_COLUMNS.index("id")
        for line in base[1:]:
            tid = int(line.split(",")[id_col])
            lab, src = labels.get(tid, ("", ""))
            out.append(f"{line},{lab},{src}")
        return "\n".join(out) + "\n"

    def _dataset(self, rid: int, track_ids: Iterable[int] | None = None) -> list[dict[str, Any]]:
        row = self.store.run_row(rid)
        sensor = self._sensor(int(row["session_id"]))
        pts = self._points(rid)
        if track_ids is None:
            labels = self._labels_map(rid)
            track_ids = [t for t, lab in labels.items() if lab == "pedestrian" and t in pts]
        return R.dataset_rows(pts, track_ids, sensor.frame_interval)

    def export_csv(self, rid: int, label: str | None = None) -> str:
        """The labelled dataset: EVERY track row of the run (confirmed and coasting), columns
        t,frame,id,x,y,vx,vy,status,x_025s,y_025s,x_1s,y_1s,label,label_source. The targets
        (+0.25 s / +1 s positions of the same track in the same gap-free run of confirmed rows)
        are filled on confirmed rows only. ``label``: only the tracks the user labelled so
        (``pedestrian`` gives the training set of ``python -m pipeline train --init``;
        ``unlabelled``: tracks with no user label). Raises `BadInput` for another ``label``."""
        row = self.store.run_row(rid)
        sensor = self._sensor(int(row["session_id"]))
        pts = self._points(rid)
        ids = self._filtered_ids(rid, label)
        targets = {(r["id"], r["frame"]): r for r in R.dataset_rows(pts, ids, sensor.frame_interval)}
        labels = self._label_columns(rid)
        rows: list[tuple[int, int, Mapping[str, Any]]] = [(p["frame"], t, p) for t in ids for p in pts[t]]
        rows.sort(key=lambda r: (r[1], r[0]))  # by track, then frame: time increases within an id
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(LABELLED_CSV_COLUMNS)
        for frame, tid, p in rows:
            tg = targets.get((tid, frame))
            lab, src = labels.get(tid, ("", ""))
            w.writerow([
                _fmt(p["t"]), frame, tid, _fmt(p["x"]), _fmt(p["y"]), _fmt(p["vx"]), _fmt(p["vy"]), p["status"],
                *(_fmt(tg[k] if tg else None) for k in ("x_025s", "y_025s", "x_1s", "y_1s")), lab, src,
            ])
        return buf.getvalue()

    def mot_txt(self, rid: int, label: str | None = None) -> str:
        """The run's track rows in MOTChallenge text (module doc for the mapping), ordered by
        frame then id; ``label`` keeps only the tracks the user labelled so (``pedestrian``:
        a pseudo ground truth for other tools; ``unlabelled``: tracks without a user label)."""
        self.store.run_row(rid)
        pts = self._points(rid)
        return mot_lines({t: pts[t] for t in self._filtered_ids(rid, label)})


def mot_lines(points: Mapping[int, Sequence[Mapping[str, Any]]]) -> str:
    """MOTChallenge lines (no header) of track rows (track id -> rows with frame, x, y, status)."""
    h = MOT_BOX_M / 2
    rows = sorted((int(p["frame"]), int(tid), p) for tid, pts in points.items() for p in pts)
    out = []
    for frame, tid, p in rows:
        x, y = float(p["x"]), float(p["y"])
        conf = 1.0 if p["status"] == "confirmed" else 0.5
        out.append(f"{frame + 1},{tid},{x - h:.4f},{y - h:.4f},{MOT_BOX_M:.4f},{MOT_BOX_M:.4f},{conf:g},{x:.4f},{y:.4f},0")
    return "".join(line + "\n" for line in out)
