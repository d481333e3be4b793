"""Persistence: sessions, frames (files), ground truth, runs and results, labels, presets.

Frame files live at ``<data_dir>/sessions/<session id>/frames/<index>.png``; the path is built
from integers only, never from a name that came with a request. A frame is written to a temp
file, fsync'd, renamed into place and its directory fsync'd before its database row commits,
so a frame row always has its file.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import threading
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.db import Database


class NotFound(LookupError):
    """An id that does not exist; the message names it (the API answers 404)."""


class Conflict(ValueError):
    """A request that clashes with what is stored (the API answers 409)."""


@dataclass(frozen=True)
class FrameRow:
    index: int
    t: float
    name: str
    timestamp: str | None
    nbytes: int


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(str(path), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class Store:
    """Typed access to the database and the frame files (thread-safe)."""

    def __init__(self, db: Database, data_dir: Path):
        self.db = db
        self.data_dir = Path(data_dir)
        self.sessions_dir = self.data_dir / "sessions"
        self.sessions_dir.mkdir(parents=True, exist_ok=True)
        self._frame_locks: dict[int, threading.Lock] = {}
        self._locks_guard = threading.Lock()

    # ---- meta -------------------------------------------------------------------------------
    def get_meta(self, key: str) -> str | None:
        row = self.db.query_one("SELECT value FROM meta WHERE key = ?", (key,))
        return None if row is None else str(row["value"])

    def set_meta(self, key: str, value: str) -> None:
        self.db.execute(
            "INSERT INTO meta(key, value) VALUES(?, ?) "
            "ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            (key, value),
        )

    # ---- sessions ---------------------------------------------------------------------------
    def create_session(self, name: str, sensor_json: str, source: str) -> int:
        try:
            cur = self.db.execute(
                "INSERT INTO sessions(name, sensor, source, created_at) VALUES(?, ?, ?, ?)",
                (name, sensor_json, source, time.time()),
            )
        except sqlite3.IntegrityError as exc:
            raise Conflict(f"a session named {name!r} already exists") from exc
        sid = int(cur.lastrowid or 0)
        try:
            self.frames_dir(sid).mkdir(parents=True, exist_ok=True)
        except OSError:  # read-only / full data dir: leave no half-made session behind
            self.db.execute("DELETE FROM sessions WHERE id = ?", (sid,))
            raise
        return sid

    def session_row(self, sid: int) -> sqlite3.Row:
        row = self.db.query_one("SELECT * FROM sessions WHERE id = ?", (sid,))
        if row is None:
            raise NotFound(f"session {sid} not found")
        return row

    def session_id_by_name(self, name: str) -> int | None:
        row = self.db.query_one("SELECT id FROM sessions WHERE name = ?", (name,))
        return None if row is None else int(row["id"])

    def session_rows(self) -> list[sqlite3.Row]:
        return self.db.query("SELECT * FROM sessions ORDER BY id")

    def session_stats(self, sid: int) -> dict[str, Any]:
        """frame_count, duration_s, has_ground_truth, run_count, latest_run_id (newest batch
        run), live_run_id (the live run still receiving the stream: status running) and
        last_run_id (newest run of any kind)."""
        with self.db.lock:
            f = self.db.query_one(
                "SELECT COUNT(*) AS n, MAX(t) AS tmax FROM frames WHERE session_id = ?", (sid,)
            )
            g = self.db.query_one("SELECT 1 FROM ground_truth WHERE session_id = ? LIMIT 1", (sid,))
            r = self.db.query_one("SELECT COUNT(*) AS n FROM runs WHERE session_id = ?", (sid,))
            lb = self.db.query_one(
                "SELECT MAX(id) AS id FROM runs WHERE session_id = ? AND kind = 'batch'", (sid,)
            )
            ll = self.db.query_one(
                "SELECT MAX(id) AS id FROM runs WHERE session_id = ? AND kind = 'live' AND status = 'running'",
                (sid,),
            )
            la = self.db.query_one("SELECT MAX(id) AS id FROM runs WHERE session_id = ?", (sid,))
        assert f is not None and r is not None and lb is not None and ll is not None and la is not None
        return {
            "frame_count": int(f["n"]),
            "duration_s": float(f["tmax"] or 0.0),
            "has_ground_truth": g is not None,
            "run_count": int(r["n"]),
            "latest_run_id": lb["id"],
            "live_run_id": ll["id"],
            "last_run_id": la["id"],
        }

    def set_session_field(self, sid: int, field: str, value: str | None) -> None:
        if field not in ("t0", "live_params"):
            raise ValueError(f"not a settable session field: {field}")
        self.db.execute(f"UPDATE sessions SET {field} = ? WHERE id = ?", (value, sid))

    def delete_session(self, sid: int) -> None:
        self.session_row(sid)
        self.db.execute("DELETE FROM sessions WHERE id = ?", (sid,))
        shutil.rmtree(self.session_dir(sid), ignore_errors=True)
        with self._locks_guard:
            self._frame_locks.pop(sid, None)

    # ---- frames -----------------------------------------------------------------------------
    def session_dir(self, sid: int) -> Path:
        return self.sessions_dir / str(int(sid))

    def frames_dir(self, sid: int) -> Path:
        return self.session_dir(sid) / "frames"

    def frame_path(self, sid: int, index: int) -> Path:
        return self.frames_dir(sid) / f"{int(index)}.png"

    def frame_lock(self, sid: int) -> threading.Lock:
        """The lock that serialises frame appends of one session (hold it across check+add)."""
        with self._locks_guard:
            return self._frame_locks.setdefault(int(sid), threading.Lock())

    def last_frame(self, sid: int) -> FrameRow | None:
        row = self.db.query_one(
            "SELECT * FROM frames WHERE session_id = ? ORDER BY idx DESC LIMIT 1", (sid,)
        )
        return None if row is None else self._frame_row(row)

    def frame_count(self, sid: int) -> int:
        row = self.db.query_one("SELECT COUNT(*) AS n FROM frames WHERE session_id = ?", (sid,))
        return 0 if row is None else int(row["n"])

    def add_frame(
        self,
        sid: int,
        data: bytes,
        t: float,
        name: str,
        timestamp: str | None = None,
        index: int | None = None,
        fsync: bool = True,
    ) -> int:
        """Write a frame file durably, then its row; returns its index.

        The caller holds `frame_lock(sid)` when it derived ``t`` or ``index`` from the last
        frame. ``index`` defaults to the next one.
        """
        if index is None:
            last = self.last_frame(sid)
            index = 0 if last is None else last.index + 1
        self.write_frame_file(sid, index, data, fsync=fsync)
        self.db.execute(
            "INSERT OR REPLACE INTO frames(session_id, idx, t, name, timestamp, nbytes, stored_at) "
            "VALUES(?, ?, ?, ?, ?, ?, ?)",
            (sid, index, float(t), name, timestamp, len(data), time.time()),
        )
        return index

    def add_frames_bulk(self, sid: int, rows: Sequence[tuple[int, float, str, str | None, int]]) -> None:
        """Rows (index, t, name, timestamp, nbytes) for files already in place, one transaction."""
        now = time.time()
        with self.db.transaction() as c:
            c.executemany(
                "INSERT OR REPLACE INTO frames(session_id, idx, t, name, timestamp, nbytes, stored_at) "
                "VALUES(?, ?, ?, ?, ?, ?, ?)",
                [(sid, i, t, n, ts, nb, now) for i, t, n, ts, nb in rows],
            )

    def write_frame_file(self, sid: int, index: int, data: bytes, fsync: bool = True) -> None:
        """Write one frame file: temp file, fsync, rename into place, fsync the folder."""
        path = self.frame_path(sid, index)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{index}.tmp")
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
        if fsync:
            _fsync_dir(path.parent)

    @staticmethod
    def _frame_row(row: sqlite3.Row) -> FrameRow:
        return FrameRow(
            index=int(row["idx"]), t=float(row["t"]), name=str(row["name"]),
            timestamp=row["timestamp"], nbytes=int(row["nbytes"]),
        )

    def frame_rows(self, sid: int) -> list[FrameRow]:
        rows = self.db.query("SELECT * FROM frames WHERE session_id = ? ORDER BY idx", (sid,))
        return [self._frame_row(r) for r in rows]

    def frame_row(self, sid: int, index: int) -> FrameRow:
        row = self.db.query_one(
            "SELECT * FROM frames WHERE session_id = ? AND idx = ?", (sid, index)
        )
        if row is None:
            raise NotFound(f"frame {index} of session {sid} not found")
        return self._frame_row(row)

    def read_frame(self, sid: int, index: int) -> bytes:
        self.frame_row(sid, index)
        try:
            return self.frame_path(sid, index).read_bytes()
        except OSError as exc:
            raise NotFound(f"frame {index} of session {sid}: file missing ({exc.strerror})") from exc

    # ---- ground truth -----------------------------------------------------------------------
    def add_ground_truth(self, sid: int, rows: Iterable[Sequence[float]]) -> int:
        """Rows (frame, t, id, x, y, vx, vy, visible); returns how many were stored."""
        data = [tuple(r) for r in rows]
        with self.db.transaction() as c:
            c.executemany(
                "INSERT INTO ground_truth(session_id, frame, t, id, x, y, vx, vy, visible) "
                "VALUES(?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(sid, *r) for r in data],
            )
        return len(data)

    def ground_truth(self, sid: int) -> list[sqlite3.Row]:
        return self.db.query(
            "SELECT frame, t, id, x, y, vx, vy, visible FROM ground_truth "
            "WHERE session_id = ? ORDER BY frame, id",
            (sid,),
        )

    # ---- runs -------------------------------------------------------------------------------
    def create_run(
        self, sid: int, kind: str, params_json: str, total: int, name: str | None, status: str = "queued"
    ) -> int:
        cur = self.db.execute(
            "INSERT INTO runs(session_id, kind, name, params, status, total, created_at) "
            "VALUES(?, ?, ?, ?, ?, ?, ?)",
            (sid, kind, name, params_json, status, total, time.time()),
        )
        return int(cur.lastrowid or 0)

    def run_row(self, rid: int) -> sqlite3.Row:
        row = self.db.query_one("SELECT * FROM runs WHERE id = ?", (rid,))
        if row is None:
            raise NotFound(f"run {rid} not found")
        return row

    def run_rows(self, sid: int) -> list[sqlite3.Row]:
        return self.db.query("SELECT * FROM runs WHERE session_id = ? ORDER BY id", (sid,))

    def update_run(self, rid: int, **fields: Any) -> None:
        allowed = {"status", "done", "total", "error", "timings", "started_at", "finished_at", "name"}
        bad = set(fields) - allowed
        if bad:
            raise ValueError(f"not run fields: {sorted(bad)}")
        cols = ", ".join(f"{k} = ?" for k in fields)
        self.db.execute(f"UPDATE runs SET {cols} WHERE id = ?", (*fields.values(), rid))

    def add_run_frames(
        self, rid: int, rows: Sequence[tuple[int, float, str]], done: int | None = None,
        total: int | None = None,
    ) -> None:
        """Results (index, t, result JSON) in one transaction, with the run's progress (and
        its ``total``, for a live run whose frame count grows)."""
        with self.db.transaction() as c:
            c.executemany(
                "INSERT OR REPLACE INTO run_frames(run_id, idx, t, result) VALUES(?, ?, ?, ?)",
                [(rid, i, t, r) for i, t, r in rows],
            )
            if done is not None:
                c.execute("UPDATE runs SET done = ? WHERE id = ?", (done, rid))
            if total is not None:
                c.execute("UPDATE runs SET total = ? WHERE id = ?", (total, rid))

    def run_frames(self, rid: int, start: int = 0, stop: int | None = None) -> list[dict[str, Any]]:
        if stop is None:
            rows = self.db.query(
                "SELECT result FROM run_frames WHERE run_id = ? AND idx >= ? ORDER BY idx",
                (rid, start),
            )
        else:
            rows = self.db.query(
                "SELECT result FROM run_frames WHERE run_id = ? AND idx >= ? AND idx < ? ORDER BY idx",
                (rid, start, stop),
            )
        return [json.loads(r["result"]) for r in rows]

    def first_result_index(self, rid: int) -> int | None:
        row = self.db.query_one("SELECT MIN(idx) AS i FROM run_frames WHERE run_id = ?", (rid,))
        return None if row is None or row["i"] is None else int(row["i"])

    def unfinished_runs(self) -> list[sqlite3.Row]:
        """Runs left queued/running (by a crash or a shutdown), oldest first."""
        return self.db.query("SELECT * FROM runs WHERE status IN ('queued', 'running') ORDER BY id")

    def reset_run(self, rid: int) -> None:
        """Forget a run's partial results and queue it again (same id, same params)."""
        with self.db.transaction() as c:
            c.execute("DELETE FROM run_frames WHERE run_id = ?", (rid,))
            c.execute(
                "UPDATE runs SET status = 'queued', done = 0, error = NULL, started_at = NULL, "
                "finished_at = NULL, timings = '{}' WHERE id = ?",
                (rid,),
            )

    # ---- labels -----------------------------------------------------------------------------
    def set_labels(self, rid: int, sid: int, labels: Mapping[int, str]) -> float:
        now = time.time()
        with self.db.transaction() as c:
            c.executemany(
                "INSERT INTO labels(run_id, session_id, track_id, label, changed_at) "
                "VALUES(?, ?, ?, ?, ?)",
                [(rid, sid, int(tid), lab, now) for tid, lab in labels.items()],
            )
        return now

    def current_labels(self, rid: int) -> list[sqlite3.Row]:
        return self.db.query(
            "SELECT l.track_id, l.label, l.changed_at FROM labels l "
            "JOIN (SELECT track_id, MAX(id) AS mid FROM labels WHERE run_id = ? GROUP BY track_id) m "
            "ON l.id = m.mid ORDER BY l.track_id",
            (rid,),
        )

    def labelled_track_counts(self, sid: int) -> dict[int, int]:
        """Run id -> number of labelled tracks, for the runs of session ``sid`` with labels."""
        rows = self.db.query(
            "SELECT run_id, COUNT(DISTINCT track_id) AS n FROM labels WHERE session_id = ? "
            "GROUP BY run_id",
            (sid,),
        )
        return {int(r["run_id"]): int(r["n"]) for r in rows}

    def label_history(self, rid: int) -> list[sqlite3.Row]:
        return self.db.query(
            "SELECT track_id, label, changed_at FROM labels WHERE run_id = ? ORDER BY id", (rid,)
        )

    # ---- carried labels (suggestions) ---------------------------------------------------------
    def replace_suggestions(self, rid: int, rows: Sequence[tuple[int, str, int, int, float]]) -> float:
        """Replace the run's pending (``carried``) suggestions by ``rows`` (track_id, label,
        source_run_id, source_track_id, overlap) in one transaction; accepted / changed ones
        stay, and a row for a track that has one of those is skipped. Returns the time stamp."""
        now = time.time()
        with self.db.transaction() as c:
            c.execute("DELETE FROM label_suggestions WHERE run_id = ? AND status = 'carried'", (rid,))
            c.executemany(
                "INSERT OR IGNORE INTO label_suggestions(run_id, track_id, label, source_run_id, "
                "source_track_id, overlap, status, created_at) VALUES(?, ?, ?, ?, ?, ?, 'carried', ?)",
                [(rid, int(t), lab, int(sr), int(st), float(ov), now) for t, lab, sr, st, ov in rows],
            )
        return now

    def suggestions(self, rid: int) -> list[sqlite3.Row]:
        return self.db.query(
            "SELECT track_id, label, source_run_id, source_track_id, overlap, status, created_at "
            "FROM label_suggestions WHERE run_id = ? ORDER BY track_id",
            (rid,),
        )

    def set_suggestion_status(self, rid: int, statuses: Mapping[int, str]) -> None:
        with self.db.transaction() as c:
            c.executemany(
                "UPDATE label_suggestions SET status = ? WHERE run_id = ? AND track_id = ?",
                [(st, rid, int(t)) for t, st in statuses.items()],
            )

    # ---- auto-tune jobs ---------------------------------------------------------------------
    AUTOTUNE_FIELDS = frozenset({
        "status", "trials_done", "best_value", "best_number", "best_values", "best_params",
        "history", "error", "applied_preset", "applied_run_id", "finished_at",
    })

    def create_autotune(
        self, sid: int, objective: str, metric: str, budget: int, preset: str | None, config_json: str
    ) -> int:
        cur = self.db.execute(
            "INSERT INTO autotune_jobs(session_id, objective, metric, budget, preset, config, status, "
            "created_at) VALUES(?, ?, ?, ?, ?, ?, 'queued', ?)",
            (sid, objective, metric, int(budget), preset, config_json, time.time()),
        )
        return int(cur.lastrowid or 0)

    def autotune_row(self, tid: int) -> sqlite3.Row:
        row = self.db.query_one("SELECT * FROM autotune_jobs WHERE id = ?", (tid,))
        if row is None:
            raise NotFound(f"auto-tune job {tid} not found")
        return row

    def autotune_rows(self, sid: int | None = None) -> list[sqlite3.Row]:
        if sid is None:
            return self.db.query("SELECT * FROM autotune_jobs ORDER BY id")
        return self.db.query("SELECT * FROM autotune_jobs WHERE session_id = ? ORDER BY id", (sid,))

    def update_autotune(self, tid: int, **fields: Any) -> None:
        bad = set(fields) - self.AUTOTUNE_FIELDS
        if bad:
            raise ValueError(f"not auto-tune job fields: {sorted(bad)}")
        cols = ", ".join(f"{k} = ?" for k in fields)
        self.db.execute(f"UPDATE autotune_jobs SET {cols} WHERE id = ?", (*fields.values(), tid))

    # ---- presets ----------------------------------------------------------------------------
    def put_preset(self, name: str, params_json: str) -> None:
        now = time.time()
        self.db.execute(
            "INSERT INTO presets(name, params, created_at, updated_at) VALUES(?, ?, ?, ?) "
            "ON CONFLICT(name) DO UPDATE SET params = excluded.params, updated_at = excluded.updated_at",
            (name, params_json, now, now),
        )

    def preset_row(self, name: str) -> sqlite3.Row:
        row = self.db.query_one("SELECT * FROM presets WHERE name = ?", (name,))
        if row is None:
            raise NotFound(f"preset {name!r} not found")
        return row

    def preset_rows(self) -> list[sqlite3.Row]:
        return self.db.query("SELECT * FROM presets ORDER BY name")

    def delete_preset(self, name: str) -> None:
        self.preset_row(name)
        self.db.execute("DELETE FROM presets WHERE name = ?", (name,))
