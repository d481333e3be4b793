"""SQLite connection and schema migrations.

The schema version lives in ``PRAGMA user_version``; `MIGRATIONS` is the ordered list of SQL
scripts, migration *i* (1-based) takes the schema from version i-1 to i. Opening a database
applies the missing ones in one transaction each. The connection runs in WAL mode with foreign
keys on; one connection is shared by all threads behind a re-entrant lock (`Database.lock`).
"""

from __future__ import annotations

import sqlite3
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

MIGRATIONS: tuple[str, ...] = (
    # 1: initial schema
    """
    CREATE TABLE meta (
        key TEXT PRIMARY KEY,
        value TEXT NOT NULL
    );
    CREATE TABLE sessions (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        name TEXT NOT NULL UNIQUE,
        sensor TEXT NOT NULL,
        source TEXT NOT NULL,
        created_at REAL NOT NULL,
        t0 TEXT,
        live_params TEXT
    );
    CREATE TABLE frames (
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        idx INTEGER NOT NULL,
        t REAL NOT NULL,
        name TEXT NOT NULL,
        timestamp TEXT,
        nbytes INTEGER NOT NULL,
        stored_at REAL NOT NULL,
        PRIMARY KEY (session_id, idx)
    ) WITHOUT ROWID;
    CREATE TABLE ground_truth (
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        frame INTEGER NOT NULL,
        t REAL NOT NULL,
        id INTEGER NOT NULL,
        x REAL NOT NULL,
        y REAL NOT NULL,
        vx REAL NOT NULL,
        vy REAL NOT NULL,
        visible INTEGER NOT NULL
    );
    CREATE INDEX ground_truth_session ON ground_truth(session_id, frame);
    CREATE TABLE runs (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        kind TEXT NOT NULL,
        name TEXT,
        params TEXT NOT NULL,
        status TEXT NOT NULL,
        done INTEGER NOT NULL DEFAULT 0,
        total INTEGER NOT NULL DEFAULT 0,
        error TEXT,
        timings TEXT NOT NULL DEFAULT '{}',
        created_at REAL NOT NULL,
        started_at REAL,
        finished_at REAL
    );
    CREATE INDEX runs_session ON runs(session_id);
    CREATE TABLE run_frames (
        run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
        idx INTEGER NOT NULL,
        t REAL NOT NULL,
        result TEXT NOT NULL,
        PRIMARY KEY (run_id, idx)
    ) WITHOUT ROWID;
    CREATE TABLE labels (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        track_id INTEGER NOT NULL,
        label TEXT NOT NULL,
        changed_at REAL NOT NULL
    );
    CREATE INDEX labels_run ON labels(run_id, track_id, id);
    CREATE TABLE presets (
        name TEXT PRIMARY KEY,
        params TEXT NOT NULL,
        created_at REAL NOT NULL,
        updated_at REAL NOT NULL
    );
    """,
    # 2: labels carried to a new run of a session (suggestions), auto-tune jobs; adds tables only
    """
    CREATE TABLE label_suggestions (
        run_id INTEGER NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
        track_id INTEGER NOT NULL,
        label TEXT NOT NULL,
        source_run_id INTEGER NOT NULL,
        source_track_id INTEGER NOT NULL,
        overlap REAL NOT NULL,
        status TEXT NOT NULL DEFAULT 'carried',
        created_at REAL NOT NULL,
        PRIMARY KEY (run_id, track_id)
    ) WITHOUT ROWID;
    CREATE TABLE autotune_jobs (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        session_id INTEGER NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
        objective TEXT NOT NULL,
        metric TEXT NOT NULL,
        budget INTEGER NOT NULL,
        preset TEXT,
        config TEXT NOT NULL,
        status TEXT NOT NULL,
        trials_done INTEGER NOT NULL DEFAULT 0,
        best_value REAL,
        best_number INTEGER,
        best_values TEXT NOT NULL DEFAULT '{}',
        best_params TEXT,
        history TEXT NOT NULL DEFAULT '[]',
        error TEXT,
        applied_preset TEXT,
        applied_run_id INTEGER,
        created_at REAL NOT NULL,
        finished_at REAL
    );
    CREATE INDEX autotune_jobs_session ON autotune_jobs(session_id);
    """,
)


class Database:
    """One SQLite connection (WAL, foreign keys) shared across threads behind `lock`."""

    def __init__(self, path: Path, migrations: Sequence[str] = MIGRATIONS):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.lock = threading.RLock()
        self.conn = sqlite3.connect(
            str(self.path), check_same_thread=False, isolation_level=None, timeout=30.0
        )
        self.conn.row_factory = sqlite3.Row
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self.conn.execute("PRAGMA foreign_keys=ON")
        self.conn.execute("PRAGMA busy_timeout=30000")
        self.migrate(migrations)

    @property
    def version(self) -> int:
        with self.lock:
            return int(self.conn.execute("PRAGMA user_version").fetchone()[0])

    def migrate(self, migrations: Sequence[str] = MIGRATIONS) -> int:
        """Apply the migrations above the current ``user_version``; returns the new version."""
        with self.lock:
            current = self.version
            if current > len(migrations):
                raise RuntimeError(
                    f"{self.path}: database schema version {current} is newer than this "
                    f"server's {len(migrations)}; upgrade EchoTrack"
                )
            for number, script in enumerate(migrations[current:], start=current + 1):
                # executescript commits first; run the script and the version bump atomically.
                self.conn.executescript(
                    f"BEGIN IMMEDIATE;\n{script}\nPRAGMA user_version = {number};\nCOMMIT;"
                )
            return self.version

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """``with db.transaction() as c:`` runs the block in one IMMEDIATE transaction."""
        with self.lock:
            self.conn.execute("BEGIN IMMEDIATE")
            try:
                yield self.conn
            except BaseException:
                self.conn.execute("ROLLBACK")
                raise
            self.conn.execute("COMMIT")

    def query(self, sql: str, args: Sequence[Any] = ()) -> list[sqlite3.Row]:
        with self.lock:
            return list(self.conn.execute(sql, tuple(args)).fetchall())

    def query_one(self, sql: str, args: Sequence[Any] = ()) -> sqlite3.Row | None:
        with self.lock:
            row = self.conn.execute(sql, tuple(args)).fetchone()
            return row  # type: ignore[no-any-return]

    def execute(self, sql: str, args: Sequence[Any] = ()) -> sqlite3.Cursor:
        with self.lock:
            return self.conn.execute(sql, tuple(args))

    def close(self) -> None:
        with self.lock:
            try:
                self.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            except sqlite3.Error:
                pass
            self.conn.close()
