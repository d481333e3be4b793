"""Real recorded pedestrian motion: UCY files, trajectory CSVs, cuts into the sensor's view.

Two formats:

- **UCY split files** (``datasets/ucy/*.txt``): whitespace-separated ``frame id x y`` rows,
  x, y in metres of the recorded scene, one annotation every 10 video frames at 25 fps
  (0.4 s, 2.5 Hz).
- **Trajectory CSVs** (what ``simulate-session --trajectories`` reads and ``cut-trajectories``
  writes): header ``t,id,x,y``, t in seconds, x, y in sensor metres (x right, y ahead), any
  rate, one row per person and sample. A person exists from their first to their last row.

Cutting (`cut_window`): a time window of a recording, rotated about the window's centre,
optionally mirrored, shifted so the chosen scene point lands at the centre of the sensor's field
of view, resampled to a fixed rate; only the samples inside the field of view are kept and a
person who leaves and comes back gets a new id. All ids are renumbered 1.. in order of
appearance.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]

UCY_FPS = 25.0
FOV_X: tuple[float, float] = (-3.0, 3.0)
FOV_Y: tuple[float, float] = (0.1, 3.6)
MAX_PEOPLE = 245  # label code 10 + id must fit in a uint8 label mask


class TrajectoryFileError(ValueError):
    """A trajectory file is missing or malformed; the message names the file, row and column."""


@dataclass(frozen=True)
class Track:
    """One person's samples: times (n,) s increasing, positions (n, 2) m."""

    id: int
    t: F64
    xy: F64


def load_ucy(path: str | Path) -> list[Track]:
    """Tracks of a UCY split file (``frame id x y``); t = frame / 25 s, x, y as recorded."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise TrajectoryFileError(f"{p}: cannot read ({exc.strerror})") from exc
    rows: dict[int, list[tuple[float, float, float]]] = {}
    for ln, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 4:
            raise TrajectoryFileError(f"{p}: line {ln}: expected 4 fields 'frame id x y', got {len(parts)}")
        try:
            fr, pid, x, y = (float(v) for v in parts)
        except ValueError as exc:
            raise TrajectoryFileError(f"{p}: line {ln}: non-numeric field in {line.strip()!r}") from exc
        rows.setdefault(int(pid), []).append((fr / UCY_FPS, x, y))
    if not rows:
        raise TrajectoryFileError(f"{p}: no rows (expected 'frame id x y' lines)")
    out = []
    for pid in sorted(rows):
        a = np.asarray(sorted(rows[pid]), dtype=np.float64)
        out.append(Track(pid, a[:, 0], a[:, 1:3]))
    return out


def resample(tracks: list[Track], rate_hz: float, t0: float | None = None, max_gap_s: float = 1.0) -> list[Track]:
    """Tracks linearly interpolated to the times ``t0 + k / rate_hz`` inside each track's span.

    A gap longer than ``max_gap_s`` between two samples splits the track (same id, the caller
    renumbers). ``t0`` defaults to 0 (a common clock for all tracks).
    """
    base = 0.0 if t0 is None else t0
    dt = 1.0 / rate_hz
    out: list[Track] = []
    for tr in tracks:
        cuts = np.flatnonzero(np.diff(tr.t) > max_gap_s) + 1
        for seg in np.split(np.arange(tr.t.size), cuts):
            ts, xy = tr.t[seg], tr.xy[seg]
            if ts.size < 2:
                continue
            k0 = math.ceil((ts[0] - base) / dt - 1e-9)
            k1 = math.floor((ts[-1] - base) / dt + 1e-9)
            if k1 < k0:
                continue
            tt = base + dt * np.arange(k0, k1 + 1)
            q = np.stack([np.interp(tt, ts, xy[:, 0]), np.interp(tt, ts, xy[:, 1])], axis=1)
            out.append(Track(tr.id, tt, q))
    return out


def in_fov(xy: F64, fov_x: tuple[float, float] = FOV_X, fov_y: tuple[float, float] = FOV_Y) -> NDArray[np.bool_]:
    """Whether each position (n, 2) lies inside the field-of-view rectangle."""
    return np.asarray((xy[:, 0] >= fov_x[0]) & (xy[:, 0] <= fov_x[1]) & (xy[:, 1] >= fov_y[0]) & (xy[:, 1] <= fov_y[1]))


def clip_to_fov(tracks: list[Track], min_samples: int = 2, fov_x: tuple[float, float] = FOV_X, fov_y: tuple[float, float] = FOV_Y) -> list[Track]:
    """Pieces of the tracks inside the field of view (a person leaving and coming back gives two
    pieces), pieces shorter than ``min_samples`` dropped, renumbered 1.. by first appearance."""
    pieces: list[Track] = []
    for tr in tracks:
        ok = in_fov(tr.xy, fov_x, fov_y)
        d = np.diff(np.concatenate(([0], ok.astype(np.int8), [0])))
        for s, e in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True):
            if e - s >= min_samples:
                pieces.append(Track(0, tr.t[s:e], tr.xy[s:e]))
    pieces.sort(key=lambda p: (float(p.t[0]), float(p.xy[0, 0])))
    return [Track(i + 1, p.t, p.xy) for i, p in enumerate(pieces)]


def transform(xy: F64, centre: tuple[float, float], rotate_deg: float, mirror: bool, to: tuple[float, float]) -> F64:
    """Positions (n, 2) moved so ``centre`` (scene m) lands on ``to`` (sensor m): mirrored in x
    about the centre first (when ``mirror``), then rotated by ``rotate_deg`` counter-clockwise."""
    d = xy - np.asarray(centre, dtype=np.float64)
    if mirror:
        d = d * np.array([-1.0, 1.0])
    c, s = math.cos(math.radians(rotate_deg)), math.sin(math.radians(rotate_deg))
    d = d @ np.array([[c, s], [-s, c]])
    return np.asarray(d + np.asarray(to, dtype=np.float64))


FOV_CENTRE: tuple[float, float] = (0.5 * (FOV_X[0] + FOV_X[1]), 0.5 * (FOV_Y[0] + FOV_Y[1]))


def cut_window(
    tracks: list[Track],
    start_s: float,
    seconds: float,
    centre: tuple[float, float],
    rotate_deg: float = 0.0,
    mirror: bool = False,
    rate_hz: float = 4.0,
    to: tuple[float, float] = FOV_CENTRE,
) -> list[Track]:
    """The people of ``tracks`` during [start_s, start_s + seconds) mapped into the sensor's view.

    ``centre`` is the scene point (recording metres) put at ``to`` (default the centre of the
    field of view, (0, 1.85) m) after the mirror and rotation (see `transform`). Output times
    start at 0, samples every 1 / ``rate_hz`` s, inside the field of view only; ids renumbered.
    """
    moved = [Track(tr.id, tr.t - start_s, transform(tr.xy, centre, rotate_deg, mirror, to)) for tr in tracks]
    res = resample(moved, rate_hz, 0.0)
    win = []
    for tr in res:
        sel = (tr.t >= -1e-9) & (tr.t < seconds - 1e-9)
        if sel.any():
            win.append(Track(tr.id, tr.t[sel], tr.xy[sel]))
    return clip_to_fov(win)


def write_trajectories(tracks: list[Track], path: str | Path) -> None:
    """Write a ``t,id,x,y`` CSV (time order, then id)."""
    rows = sorted(((float(t), tr.id, float(x), float(y)) for tr in tracks for t, (x, y) in zip(tr.t, tr.xy, strict=True)))
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh)
        wr.writerow(["t", "id", "x", "y"])
        for t, pid, x, y in rows:
            wr.writerow([f"{t:.3f}", pid, f"{x:.4f}", f"{y:.4f}"])


def read_trajectories(path: str | Path) -> list[Track]:
    """Tracks of a ``t,id,x,y`` CSV (extra columns ignored), ids renumbered 1.. by first
    appearance. Raises `TrajectoryFileError` naming the file, row and column of a bad cell, a
    missing column, a repeated (id, t) or more than 245 people."""
    p = Path(path)
    try:
        fh = p.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise TrajectoryFileError(f"{p}: cannot read ({exc.strerror})") from exc
    with fh:
        rd = csv.reader(fh)
        header = next(rd, None)
        if header is None:
            raise TrajectoryFileError(f"{p}: empty file (expected a header 't,id,x,y')")
        names = [h.strip() for h in header]
        missing = [c for c in ("t", "id", "x", "y") if c not in names]
        if missing:
            raise TrajectoryFileError(f"{p}: row 1: missing column(s) {', '.join(missing)} (expected a header 't,id,x,y')")
        col = {c: names.index(c) for c in ("t", "id", "x", "y")}
        per: dict[str, list[tuple[float, float, float]]] = {}
        order: list[str] = []
        for rn, row in enumerate(rd, start=2):
            if not row or all(not c.strip() for c in row):
                continue
            vals: dict[str, float] = {}
            for c in ("t", "x", "y"):
                cell = row[col[c]].strip() if col[c] < len(row) else ""
                try:
                    v = float(cell)
                except ValueError:
                    raise TrajectoryFileError(f"{p}: row {rn}, column {c!r}: {cell!r} is not a number (expected {'seconds' if c == 't' else 'metres'})") from None
                if not math.isfinite(v):
                    raise TrajectoryFileError(f"{p}: row {rn}, column {c!r}: {cell!r} is not finite")
                vals[c] = v
            pid = row[col["id"]].strip() if col["id"] < len(row) else ""
            if not pid:
                raise TrajectoryFileError(f"{p}: row {rn}, column 'id': empty (expected a person id)")
            if pid not in per:
                per[pid] = []
                order.append(pid)
            per[pid].append((vals["t"], vals["x"], vals["y"]))
    if not per:
        raise TrajectoryFileError(f"{p}: no data rows (expected 't,id,x,y' rows after the header)")
    if len(per) > MAX_PEOPLE:
        raise TrajectoryFileError(f"{p}: {len(per)} people; at most {MAX_PEOPLE} fit in a session")
    tracks = []
    for pid in order:
        a = np.asarray(per[pid], dtype=np.float64)
        a = a[np.argsort(a[:, 0], kind="stable")]
        if np.any(np.diff(a[:, 0]) <= 0):
            t_dup = float(a[np.flatnonzero(np.diff(a[:, 0]) <= 0)[0], 0])
            raise TrajectoryFileError(f"{p}: column 't': id {pid} has two rows at t = {t_dup:g} s (expected one row per person and time)")
        tracks.append(Track(0, a[:, 0], a[:, 1:3]))
    first = sorted(range(len(tracks)), key=lambda i: (float(tracks[i].t[0]), i))
    return [Track(k + 1, tracks[i].t, tracks[i].xy) for k, i in enumerate(first)]
