"""Trajectory data for the +1 s predictor: read, validate, segment, label.

Any tracks CSV works as a source: the simulator's trajectory dataset
(``t,id,x,y,vx,vy,x_025s,y_025s,x_1s,y_1s``), tracks the pipeline extracted from rendered
sessions and labelled from ground truth (:func:`label_tracks_from_ground_truth`, same columns),
or labelled real tracks. Only ``t,id,x,y`` are required; ``vx,vy`` and the target columns are
optional.

Time gaps: a step longer than ``max_gap_s`` (1.5 frames at 4 Hz = 0.375 s) between two rows of
the same id is a gap (missed frames). Sequences are split there; no feature, velocity or
target is ever computed across a gap. A +1 s target derived from the track itself exists only
when the same track has a row 1 s later (within ``tol_s``) in the same gap-free sequence.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

REQUIRED = ("t", "id", "x", "y")
DATASET_COLUMNS = ("t", "id", "x", "y", "vx", "vy", "x_025s", "y_025s", "x_1s", "y_1s")
DEFAULT_MAX_GAP_S = 0.375
DEFAULT_TOL_S = 0.1

FloatArray = NDArray[np.float64]


class TrackDataError(ValueError):
    """A tracks CSV is malformed; the message names the file, line and column."""


@dataclass(frozen=True)
class TrackTable:
    """Rows of a tracks CSV, sorted by id (first appearance) then time.

    row: (N,) index of the row in the file (0 = first data row, file line row + 2).
    ids: (N,) id as written in the file; code: (N,) int id code. t: (N,) s; x, y: (N,) m;
    vx, vy: (N,) m/s or None when the file has no velocity columns. targets: optional columns
    ``x_1s, y_1s, x_025s, y_025s`` as (N,) arrays with NaN where empty. header: the file's
    column names; raw: (N,) lists of the original cell strings in sorted order (for writing).
    """

    path: str
    row: NDArray[np.int64] = field(repr=False)
    ids: tuple[str, ...] = field(repr=False)
    code: NDArray[np.int64] = field(repr=False)
    t: FloatArray = field(repr=False)
    x: FloatArray = field(repr=False)
    y: FloatArray = field(repr=False)
    vx: FloatArray | None = field(default=None, repr=False)
    vy: FloatArray | None = field(default=None, repr=False)
    targets: dict[str, FloatArray] = field(default_factory=dict, repr=False)
    header: tuple[str, ...] = ()
    raw: tuple[tuple[str, ...], ...] = field(default=(), repr=False)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def where(self, keep: NDArray[np.bool_]) -> TrackTable:
        """The rows where ``keep`` ((N,) bool over this table's rows) is True, in the same order."""
        k = np.flatnonzero(keep)
        return replace(
            self,
            row=self.row[k],
            ids=tuple(self.ids[i] for i in k),
            code=self.code[k],
            t=self.t[k],
            x=self.x[k],
            y=self.y[k],
            vx=None if self.vx is None else self.vx[k],
            vy=None if self.vy is None else self.vy[k],
            targets={c: v[k] for c, v in self.targets.items()},
            raw=tuple(self.raw[i] for i in k),
        )

    def confirmed(self) -> TrackTable:
        """The rows with status "confirmed" when the file has a ``status`` column (what
        ``read_tracks_csv(..., confirmed_only=True)`` reads), else this table."""
        if "status" not in self.header:
            return self
        col = self.header.index("status")
        return self.where(np.array([r[col].strip() == "confirmed" for r in self.raw], dtype=bool))


@dataclass(frozen=True)
class TrackSequence:
    """One gap-free, time-ordered run of one track id.

    t: (L,) s. features: (L, 4) raw (x, y, vx, vy) in m and m/s (vx, vy from the source, or the
    backward difference inside the sequence when the source has none; 0 on the first row).
    target_1s, target_025s: (L, 2) absolute positions (m) at +1 s / +0.25 s, NaN where unknown;
    mask_1s, mask_025s: (L,) True where the target exists. rows: (L,) indices into the table.
    """

    track_id: str
    t: FloatArray = field(repr=False)
    features: FloatArray = field(repr=False)
    target_1s: FloatArray = field(repr=False)
    target_025s: FloatArray = field(repr=False)
    rows: NDArray[np.int64] = field(repr=False)

    @property
    def mask_1s(self) -> NDArray[np.bool_]:
        return ~np.isnan(self.target_1s[:, 0])

    @property
    def mask_025s(self) -> NDArray[np.bool_]:
        return ~np.isnan(self.target_025s[:, 0])

    def __len__(self) -> int:
        return int(self.t.shape[0])


def _parse_float(path: str, line: int, col: str, text: str, optional: bool) -> float:
    s = text.strip()
    if s == "":
        if optional:
            return math.nan
        raise TrackDataError(f"{path}: line {line}: column '{col}' is empty")
    try:
        v = float(s)
    except ValueError:
        raise TrackDataError(f"{path}: line {line}: column '{col}': {s!r} is not a number") from None
    if not math.isfinite(v):
        if optional and math.isnan(v):
            return math.nan
        raise TrackDataError(f"{path}: line {line}: column '{col}': {s!r} is not a finite number")
    return v


def read_tracks_csv(path: str | Path, *, confirmed_only: bool = False) -> TrackTable:
    """Read and validate a tracks CSV.

    Required columns t (s), id, x, y (m); optional vx, vy (m/s; both or neither) and target
    columns x_1s, y_1s, x_025s, y_025s (empty = no label). Time must strictly increase within
    each id in file order. confirmed_only: when the file has a ``status`` column, keep only
    rows with status "confirmed" (the rows the online predictor sees; coasting rows are the
    tracker's own extrapolations).

    Raises
    ------
    TrackDataError
        Missing columns, empty / non-numeric / NaN cells, or non-increasing time within an id;
        the message names the file, line and column.
    """
    p = str(path)
    try:
        fh = open(path, newline="", encoding="utf-8")
    except OSError as exc:
        raise TrackDataError(f"{p}: cannot read ({exc.strerror})") from exc
    with fh:
        reader = csv.reader(fh)
        try:
            header = [h.strip() for h in next(reader)]
        except StopIteration:
            raise TrackDataError(f"{p}: empty file (expected a header with {', '.join(REQUIRED)})") from None
        rows = list(reader)
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise TrackDataError(
            f"{p}: missing column(s) {', '.join(missing)} (header: {','.join(header)})"
        )
    has_v = "vx" in header or "vy" in header
    if has_v and not ("vx" in header and "vy" in header):
        raise TrackDataError(f"{p}: has only one of the columns vx, vy; give both or neither")
    idx = {c: header.index(c) for c in header}
    tcols = [c for c in ("x_1s", "y_1s", "x_025s", "y_025s") if c in idx]
    status_i = idx.get("status") if confirmed_only else None

    n = len(rows)
    t = np.empty(n)
    x = np.empty(n)
    y = np.empty(n)
    vx = np.empty(n) if has_v else None
    vy = np.empty(n) if has_v else None
    tg: dict[str, FloatArray] = {c: np.empty(n) for c in tcols}
    ids: list[str] = []
    keep = np.ones(n, dtype=bool)
    last_t: dict[str, tuple[float, int]] = {}
    for r, cells in enumerate(rows):
        line = r + 2
        if len(cells) != len(header):
            raise TrackDataError(
                f"{p}: line {line}: has {len(cells)} cells, header has {len(header)} columns"
            )
        tid = cells[idx["id"]].strip()
        if tid == "":
            raise TrackDataError(f"{p}: line {line}: column 'id' is empty")
        ids.append(tid)
        t[r] = _parse_float(p, line, "t", cells[idx["t"]], False)
        x[r] = _parse_float(p, line, "x", cells[idx["x"]], False)
        y[r] = _parse_float(p, line, "y", cells[idx["y"]], False)
        if vx is not None and vy is not None:
            vx[r] = _parse_float(p, line, "vx", cells[idx["vx"]], False)
            vy[r] = _parse_float(p, line, "vy", cells[idx["vy"]], False)
        for c in tcols:
            tg[c][r] = _parse_float(p, line, c, cells[idx[c]], True)
        if status_i is not None and cells[status_i].strip() != "confirmed":
            keep[r] = False
            continue
        prev = last_t.get(tid)
        if prev is not None and not t[r] > prev[0]:
            raise TrackDataError(
                f"{p}: line {line}: column 't': time {t[r]:g} s of id {tid} is not after its "
                f"previous row (line {prev[1]}, t = {prev[0]:g} s); rows of one id must be in "
                "increasing time order"
            )
        last_t[tid] = (float(t[r]), line)
    for a, b in (("x_1s", "y_1s"), ("x_025s", "y_025s")):
        if (a in tg) != (b in tg):
            raise TrackDataError(f"{p}: has only one of the columns {a}, {b}")
        if a in tg and not np.array_equal(np.isnan(tg[a]), np.isnan(tg[b])):
            r = int(np.flatnonzero(np.isnan(tg[a]) != np.isnan(tg[b]))[0])
            raise TrackDataError(f"{p}: line {r + 2}: only one of {a}, {b} is empty")

    codes_of: dict[str, int] = {}
    code = np.array([codes_of.setdefault(s, len(codes_of)) for s in ids], dtype=np.int64)
    sel = np.flatnonzero(keep)
    order = sel[np.lexsort((t[sel], code[sel]))]
    return TrackTable(
        path=p,
        row=order.astype(np.int64),
        ids=tuple(ids[i] for i in order),
        code=code[order],
        t=t[order],
        x=x[order],
        y=y[order],
        vx=None if vx is None else vx[order],
        vy=None if vy is None else vy[order],
        targets={c: v[order] for c, v in tg.items()},
        header=tuple(header),
        raw=tuple(tuple(rows[i]) for i in order),
    )


def split_unreported(table: TrackTable, full: TrackTable) -> TrackTable:
    """``table`` with each id split into one pseudo-id per run of consecutive ``frame`` numbers
    in ``full``, so that a history restarts where the tracker stopped reporting the track.

    ``full``: every row of a tracks CSV from ``track`` (with its ``frame`` column, coasting rows
    included); ``table``: rows of the same file (e.g. the confirmed ones, with
    ``read_tracks_csv(..., confirmed_only=True)``). Online, the pipeline drops a track's
    prediction history when the tracker hides it (coasting beyond
    ``tracker.report_max_misses``, no rows then) and starts afresh when it is re-acquired under
    the same ID; an offline forecast from the CSV does the same with this split. ``ids`` keep
    the file's id; ``code`` is renumbered per run. Raises `TrackDataError` for a bad frame cell.
    """
    if "frame" not in full.header:
        return table
    col = full.header.index("frame")
    run_of_row: dict[int, int] = {}
    run = -1
    prev: tuple[int, int] | None = None  # (code, frame) of the previous row of full
    for j in range(len(full)):
        text = full.raw[j][col].strip()
        try:
            frame = int(text)
        except ValueError:
            raise TrackDataError(
                f"{full.path}: line {int(full.row[j]) + 2}: column 'frame': {text!r} is not an integer"
            ) from None
        id_code = int(full.code[j])
        if prev is None or prev[0] != id_code or frame != prev[1] + 1:
            run += 1
        run_of_row[int(full.row[j])] = run
        prev = (id_code, frame)
    runs = np.array([run_of_row[int(r)] for r in table.row], dtype=np.int64)
    codes_of: dict[int, int] = {}
    run_code = np.array([codes_of.setdefault(int(r), len(codes_of)) for r in runs], dtype=np.int64)
    return replace(table, code=run_code)


def table_from_arrays(
    t: Sequence[float] | FloatArray,
    ids: Sequence[int | str] | NDArray[np.int64],
    x: Sequence[float] | FloatArray,
    y: Sequence[float] | FloatArray,
    vx: Sequence[float] | FloatArray | None = None,
    vy: Sequence[float] | FloatArray | None = None,
    targets: dict[str, FloatArray] | None = None,
) -> TrackTable:
    """Build a :class:`TrackTable` from arrays (rows of one id in increasing time)."""
    sid = [str(i) for i in ids]
    codes_of: dict[str, int] = {}
    code = np.array([codes_of.setdefault(s, len(codes_of)) for s in sid], dtype=np.int64)
    ta = np.asarray(t, dtype=np.float64)
    order = np.lexsort((ta, code))
    f = lambda a: None if a is None else np.asarray(a, dtype=np.float64)[order]  # noqa: E731
    return TrackTable(
        path="<arrays>",
        row=order.astype(np.int64),
        ids=tuple(sid[i] for i in order),
        code=code[order],
        t=ta[order],
        x=np.asarray(x, dtype=np.float64)[order],
        y=np.asarray(y, dtype=np.float64)[order],
        vx=f(vx),
        vy=f(vy),
        targets={k: np.asarray(v, dtype=np.float64)[order] for k, v in (targets or {}).items()},
    )


def segment_starts(
    code: NDArray[np.int64], t: FloatArray, max_gap_s: float = DEFAULT_MAX_GAP_S
) -> NDArray[np.bool_]:
    """(N,) True where a new gap-free sequence starts (new id, or a step > max_gap_s).

    Rows must be sorted by id code then time.
    """
    n = t.shape[0]
    start = np.ones(n, dtype=bool)
    if n > 1:
        start[1:] = (code[1:] != code[:-1]) | (np.diff(t) > max_gap_s)
    return start


def backward_velocity(
    t: FloatArray, x: FloatArray, y: FloatArray, start: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray]:
    """Backward-difference velocity (m/s) per row, 0 on the first row of each sequence."""
    vx = np.zeros_like(x)
    vy = np.zeros_like(y)
    if t.shape[0] > 1:
        dt = np.diff(t)
        ok = ~start[1:]
        safe = np.where(ok, dt, 1.0)
        vx[1:] = np.where(ok, np.diff(x) / safe, 0.0)
        vy[1:] = np.where(ok, np.diff(y) / safe, 0.0)
    return vx, vy


def self_targets(
    table: TrackTable,
    horizon_s: float,
    *,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    tol_s: float = DEFAULT_TOL_S,
) -> FloatArray:
    """(N, 2) position of the same track ``horizon_s`` later, NaN where there is none.

    The target row must be in the same gap-free sequence and within ``tol_s`` of t + horizon
    (the nearest such row is used).
    """
    n = len(table)
    out = np.full((n, 2), np.nan)
    start = segment_starts(table.code, table.t, max_gap_s)
    bounds = np.append(np.flatnonzero(start), n)
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        ts = table.t[a:b]
        want = ts + horizon_s
        j = np.searchsorted(ts, want)
        best = np.full(b - a, -1)
        best_err = np.full(b - a, np.inf)
        for cand in (j - 1, j):
            okc = (cand >= 0) & (cand < b - a)
            cc = np.clip(cand, 0, b - a - 1)
            err = np.where(okc, np.abs(ts[cc] - want), np.inf)
            better = err < best_err
            best = np.where(better, cc, best)
            best_err = np.where(better, err, best_err)
        hit = best_err <= tol_s
        rows = np.flatnonzero(hit)
        out[a + rows, 0] = table.x[a + best[rows]]
        out[a + rows, 1] = table.y[a + best[rows]]
    return out


def targets_of(
    table: TrackTable,
    *,
    label: str = "auto",
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    tol_s: float = DEFAULT_TOL_S,
) -> tuple[FloatArray, FloatArray]:
    """(N, 2) +1 s and (N, 2) +0.25 s targets (m), NaN where unlabelled.

    label: "columns" uses the file's x_1s/y_1s (x_025s/y_025s) columns, "self" derives them from
    the track itself, "auto" uses the columns when present.
    """
    use_cols = label == "columns" or (label == "auto" and "x_1s" in table.targets)
    if label not in ("auto", "columns", "self"):
        raise ValueError(f"label must be auto, columns or self, got {label!r}")
    if use_cols:
        if "x_1s" not in table.targets:
            raise TrackDataError(f"{table.path}: no target columns x_1s, y_1s")
        t1 = np.stack([table.targets["x_1s"], table.targets["y_1s"]], axis=1)
        if "x_025s" in table.targets:
            t025 = np.stack([table.targets["x_025s"], table.targets["y_025s"]], axis=1)
        else:
            t025 = self_targets(table, 0.25, max_gap_s=max_gap_s, tol_s=tol_s)
        return t1, t025
    return (
        self_targets(table, 1.0, max_gap_s=max_gap_s, tol_s=tol_s),
        self_targets(table, 0.25, max_gap_s=max_gap_s, tol_s=tol_s),
    )


def velocities_of(table: TrackTable, max_gap_s: float = DEFAULT_MAX_GAP_S) -> tuple[FloatArray, FloatArray]:
    """The source's (vx, vy), or backward differences inside each sequence when absent."""
    if table.vx is not None and table.vy is not None:
        return table.vx, table.vy
    start = segment_starts(table.code, table.t, max_gap_s)
    return backward_velocity(table.t, table.x, table.y, start)


def build_sequences(
    table: TrackTable,
    *,
    label: str = "auto",
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    tol_s: float = DEFAULT_TOL_S,
) -> list[TrackSequence]:
    """Split a table into gap-free per-id sequences with features, targets and masks."""
    t1, t025 = targets_of(table, label=label, max_gap_s=max_gap_s, tol_s=tol_s)
    vx, vy = velocities_of(table, max_gap_s)
    feats = np.stack([table.x, table.y, vx, vy], axis=1)
    start = segment_starts(table.code, table.t, max_gap_s)
    bounds = np.append(np.flatnonzero(start), len(table))
    out = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        out.append(
            TrackSequence(
                track_id=table.ids[a],
                t=table.t[a:b].copy(),
                features=feats[a:b].copy(),
                target_1s=t1[a:b].copy(),
                target_025s=t025[a:b].copy(),
                rows=np.arange(a, b, dtype=np.int64),
            )
        )
    return out


def load_sequences(
    path: str | Path, *, label: str = "auto", max_gap_s: float = DEFAULT_MAX_GAP_S
) -> list[TrackSequence]:
    """Read a tracks CSV and split it into labelled sequences (see :func:`build_sequences`)."""
    return build_sequences(read_tracks_csv(path, confirmed_only=True), label=label, max_gap_s=max_gap_s)


def describe(path: str | Path, seqs: Sequence[TrackSequence]) -> dict[str, object]:
    """Short description of a data file for checkpoint metadata."""
    n = sum(len(s) for s in seqs)
    lab = sum(int(s.mask_1s.sum()) for s in seqs)
    dur = sum(float(s.t[-1] - s.t[0]) for s in seqs if len(s) > 1)
    return {
        "path": str(path),
        "sequences": len(seqs),
        "rows": n,
        "labelled_rows_1s": lab,
        "track_ids": len({s.track_id for s in seqs}),
        "sequence_seconds": round(dur, 2),
    }


# ---------------------------------------------------------------------------------------------
# Sim-to-real labelling: pipeline-extracted tracks + simulator ground truth -> labelled rows.


@dataclass(frozen=True)
class _GT:
    frame_ids: dict[int, tuple[FloatArray, FloatArray, NDArray[np.int64]]]  # visible at frame
    by_id: dict[int, tuple[FloatArray, FloatArray, FloatArray]]  # id -> (t, x, y) sorted


def _read_ground_truth(path: str | Path) -> _GT:
    p = str(path)
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        need = ("frame", "t", "id", "x", "y", "visible")
        miss = [c for c in need if c not in (reader.fieldnames or [])]
        if miss:
            raise TrackDataError(f"{p}: ground truth is missing column(s) {', '.join(miss)}")
        fr, tt, ii, xx, yy, vv = [], [], [], [], [], []
        for r, row in enumerate(reader):
            line = r + 2
            fr.append(int(_parse_float(p, line, "frame", row["frame"], False)))
            tt.append(_parse_float(p, line, "t", row["t"], False))
            ii.append(int(_parse_float(p, line, "id", row["id"], False)))
            xx.append(_parse_float(p, line, "x", row["x"], False))
            yy.append(_parse_float(p, line, "y", row["y"], False))
            vv.append(row["visible"].strip() in ("1", "true", "True", "1.0"))
    f = np.array(fr, dtype=np.int64)
    t = np.array(tt)
    i = np.array(ii, dtype=np.int64)
    x = np.array(xx)
    y = np.array(yy)
    v = np.array(vv, dtype=bool)
    frame_ids: dict[int, tuple[FloatArray, FloatArray, NDArray[np.int64]]] = {}
    for fv in np.unique(f[v]):
        m = v & (f == fv)
        frame_ids[int(fv)] = (x[m], y[m], i[m])
    by_id = {}
    for iv in np.unique(i):
        m = i == iv
        o = np.argsort(t[m])
        by_id[int(iv)] = (t[m][o], x[m][o], y[m][o])
    return _GT(frame_ids=frame_ids, by_id=by_id)


def _gt_at(gt: _GT, gid: int, when: float, tol_s: float) -> tuple[float, float] | None:
    ts, xs, ys = gt.by_id[gid]
    j = int(np.searchsorted(ts, when))
    best = None
    for c in (j - 1, j):
        if 0 <= c < ts.shape[0] and abs(ts[c] - when) <= tol_s:
            if best is None or abs(ts[c] - when) < abs(ts[best] - when):
                best = c
    return None if best is None else (float(xs[best]), float(ys[best]))


def label_tracks_from_ground_truth(
    tracks_csv: str | Path,
    ground_truth_csv: str | Path,
    out_csv: str | Path | None = None,
    *,
    match_radius_m: float = 0.5,
    tol_s: float = DEFAULT_TOL_S,
    id_prefix: str = "",
    same_id_only: bool = False,
) -> list[list[str]]:
    """Label pipeline-extracted tracks with ground-truth futures (the sim-to-real fix).

    Each confirmed track row (status "confirmed" when the column exists; coasting rows are the
    tracker's extrapolations and are dropped, as the online predictor never sees them) at frame
    f is matched to the nearest ground-truth pedestrian visible at frame f within
    ``match_radius_m``; its targets are that pedestrian's true positions at t + 1 s and
    t + 0.25 s (empty when unmatched or when the pedestrian has no ground-truth row then).
    Features stay the tracker's own noisy x, y, vx, vy, so a model learns to map what the
    pipeline sees to where the pedestrian really goes.

    Returns the rows (header first) of a trajectory-dataset CSV
    ``t,id,x,y,vx,vy,x_025s,y_025s,x_1s,y_1s``, written to ``out_csv`` when given. ``id_prefix``
    keeps ids unique when several sessions are concatenated. ``match_radius_m`` must be a
    positive number (ValueError otherwise, as for ``evaluate-tracking --radius``).

    ``same_id_only`` (an evaluation rule, applied to every predictor alike): a row keeps its
    labels only when the same track has a confirmed row 1 s later (within ``tol_s``) that is
    matched to the *same* ground-truth pedestrian, i.e. rows whose track switches to another
    pedestrian, or ends, within the horizon are left unlabelled.
    """
    if not (match_radius_m > 0 and math.isfinite(match_radius_m)):
        raise ValueError(f"radius must be positive, got {match_radius_m} (match radius in metres)")
    p = str(tracks_csv)
    with open(tracks_csv, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        need = ("t", "frame", "id", "x", "y", "vx", "vy")
        miss = [c for c in need if c not in (reader.fieldnames or [])]
        if miss:
            raise TrackDataError(f"{p}: tracks are missing column(s) {', '.join(miss)}")
        has_status = "status" in (reader.fieldnames or [])
        trows = [r for r in reader if not has_status or r["status"].strip() == "confirmed"]
    gt = _read_ground_truth(ground_truth_csv)
    out: list[list[str]] = [list(DATASET_COLUMNS)]
    matches = match_rows_to_ground_truth(trows, gt, match_radius_m)
    later: dict[int, int | None] = {}
    if same_id_only:
        by_track: dict[str, list[int]] = {}
        for i, r in enumerate(trows):
            by_track.setdefault(r["id"], []).append(i)
        for idx in by_track.values():
            ts = np.array([float(trows[i]["t"]) for i in idx])
            for a, i in enumerate(idx):
                j = int(np.searchsorted(ts, ts[a] + 1.0))
                best = [c for c in (j - 1, j) if 0 <= c < len(idx) and abs(ts[c] - ts[a] - 1.0) <= tol_s]
                later[i] = matches[idx[best[0]]] if best else None
    for i, r in enumerate(trows):
        t = float(r["t"])
        x = float(r["x"])
        y = float(r["y"])
        lab025: tuple[float, float] | None = None
        lab1: tuple[float, float] | None = None
        gid = matches[i]
        if gid is not None and (not same_id_only or later.get(i) == gid):
            lab1 = _gt_at(gt, gid, t + 1.0, tol_s)
            lab025 = _gt_at(gt, gid, t + 0.25, tol_s)

        def fmt(v: tuple[float, float] | None) -> list[str]:
            return ["", ""] if v is None else [f"{v[0]:.4f}", f"{v[1]:.4f}"]

        out.append(
            [
                f"{t:.4f}",
                f"{id_prefix}{r['id']}",
                f"{x:.4f}",
                f"{y:.4f}",
                f"{float(r['vx']):.4f}",
                f"{float(r['vy']):.4f}",
                *fmt(lab025),
                *fmt(lab1),
            ]
        )
    if out_csv is not None:
        write_rows(out_csv, out)
    return out


def match_rows_to_ground_truth(
    rows: Sequence[dict[str, str]], gt: _GT, match_radius_m: float = 0.5
) -> list[int | None]:
    """Per track row (dicts with frame, x, y) the id of the nearest ground-truth pedestrian
    visible in that frame within ``match_radius_m`` (m), else None."""
    out: list[int | None] = []
    r2 = match_radius_m**2
    for r in rows:
        vis = gt.frame_ids.get(int(float(r["frame"])))
        gid: int | None = None
        if vis is not None and vis[0].shape[0]:
            d2 = (vis[0] - float(r["x"])) ** 2 + (vis[1] - float(r["y"])) ** 2
            k = int(np.argmin(d2))
            if d2[k] <= r2:
                gid = int(vis[2][k])
        out.append(gid)
    return out


def write_rows(path: str | Path, rows: Sequence[Sequence[str]]) -> None:
    """Write rows (header first) as CSV."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        csv.writer(fh, lineterminator="\n").writerows(rows)


def concat_csvs(paths: Sequence[str | Path], out: str | Path) -> None:
    """Concatenate dataset CSVs with identical headers (ids must already be unique)."""
    rows: list[list[str]] = []
    header: list[str] | None = None
    for p in paths:
        with open(p, newline="", encoding="utf-8") as fh:
            rd = csv.reader(fh)
            h = next(rd)
            if header is None:
                header = h
                rows.append(h)
            elif h != header:
                raise TrackDataError(f"{p}: header {h} differs from {header}")
            rows.extend(rd)
    write_rows(out, rows)
