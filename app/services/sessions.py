"""Sessions and their frames: list / create / delete sessions, read stored frames (PNG bytes,
decoded images via the frame cache, ground truth) and store one streamed frame (`add_frame`).
"""

from __future__ import annotations

import concurrent.futures
import math
import os
import shutil
import time
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta
from pathlib import PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.live import LiveQueueFull, Pending
from app.schemas import FrameResultOut, FramesInfo, FrameStored, SessionOut
from app.services.core import default_sensor
from app.services.errors import BadInput, LiveUnavailable, TooLarge
from app.services.live import LiveMixin
from app.store import Conflict, FrameRow, NotFound
from pipeline.config import SensorConfig
from pipeline.frames import Frame, encode_png, parse_sensor_timestamp


class SessionsMixin(LiveMixin):
    """Sessions and their stored frames."""

    def list_sessions(self) -> list[SessionOut]:
        """All sessions, oldest first."""
        return [self._session_out(r) for r in self.store.session_rows()]

    def find_session(self, name: str) -> SessionOut | None:
        """The session with this name, or None."""
        sid = self.store.session_id_by_name(name)
        return None if sid is None else self.get_session(sid)

    def create_session(
        self, name: str, sensor: SensorConfig | None = None, source: str = "api"
    ) -> SessionOut:
        """An empty session (frames come from the stream endpoints). 409 if the name is taken."""
        name = self._check_name(name)
        sensor = sensor or default_sensor()
        sid = self.store.create_session(name, sensor.model_dump_json(), source)
        out = self.get_session(sid)
        self.bus.emit("session_created", session_id=sid, session=out.model_dump(mode="json"))
        return out

    @staticmethod
    def _check_name(name: str) -> str:
        name = name.strip()
        if not name or len(name) > 200 or any(ord(c) < 32 for c in name):
            raise BadInput("name: 1-200 printable characters expected")
        return name

    def delete_session(self, sid: int, job_timeout_s: float = 30.0) -> None:
        """Delete a session, its frames (files), runs and labels.

        Holds the session's frame lock throughout, so no streamed frame is added and no live
        run is started meanwhile. Queued batch runs are dropped from the queue, running ones
        cancelled; if they have not all stopped within ``job_timeout_s`` (one deadline) ->
        `Conflict` and nothing is deleted. Then the live run is stopped.
        """
        self.store.session_row(sid)
        with self.store.frame_lock(sid):
            running = []
            # batch runs, and auto-tune jobs (job key -<job id>, app/services/autotune.py)
            keys = [int(r["id"]) for r in self.store.run_rows(sid)]
            tune_ids = [int(r["id"]) for r in self.store.autotune_rows(sid)]
            for rid in keys + [-t for t in tune_ids]:
                if not self.jobs.discard(rid) and self.jobs.cancel(rid):
                    running.append(rid)
            deadline = time.monotonic() + job_timeout_s
            for rid in running:
                try:  # a failure is the run's own record
                    self.jobs.wait(rid, timeout=max(0.0, deadline - time.monotonic()))
                except concurrent.futures.TimeoutError as exc:
                    what = f"run {rid}" if rid >= 0 else f"auto-tune job {-rid}"
                    raise Conflict(
                        f"session {sid}: {what} did not stop within {job_timeout_s:g} s "
                        "after cancel; nothing was deleted, try again"
                    ) from exc
            self._stop_live(sid, drain=False)
            with self._cursors_lock:
                for rid in [r for r, c in self._cursors.items() if c.session_id == sid]:
                    self._cursors.pop(rid, None)
            self.cache.drop(sid)
            self.store.delete_session(sid)
            for t in tune_ids:
                shutil.rmtree(self.settings.data_dir / "autotune" / str(t), ignore_errors=True)
        self.bus.emit("session_deleted", session_id=sid)

    def frames_info(self, sid: int) -> FramesInfo:
        """Count, times (s) and stored file names of a session's frames."""
        self.store.session_row(sid)
        rows = self.store.frame_rows(sid)
        return FramesInfo(session_id=sid, count=len(rows), times=[r.t for r in rows], names=[r.name for r in rows])

    def ground_truth(self, sid: int) -> list[dict[str, Any]]:
        """The session's ground-truth rows {frame, t, id, x, y, vx, vy, visible} ([] if none)."""
        self.store.session_row(sid)
        return [dict(r) for r in self.store.ground_truth(sid)]

    def frame_png(self, sid: int, index: int) -> bytes:
        """The stored PNG bytes of one frame."""
        self.store.session_row(sid)
        return self.store.read_frame(sid, index)

    def session_frames(self, sid: int) -> list[Frame]:
        """All decoded frames of a session (from the in-memory cache; loads on a miss)."""
        sensor = self._sensor(sid)

        def one(r: FrameRow) -> Frame:
            data = self.store.read_frame(sid, r.index)
            img, _ = self._decode(data, f"session {sid} frame {r.index}", sensor)
            ts = datetime.fromisoformat(r.timestamp) if r.timestamp else None
            return Frame(index=r.index, t=r.t, image=img, name=r.name, timestamp=ts)

        def load() -> list[Frame]:
            # PNG decoding releases the GIL: decode on a few threads, keep index order
            with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
                return list(pool.map(one, self.store.frame_rows(sid)))

        return self.cache.get(sid, load)

    def frame_image(self, sid: int, index: int) -> NDArray[np.uint8]:
        """One decoded frame, (H, W) uint8."""
        frames = self.session_frames(sid)
        if not 0 <= index < len(frames):
            raise NotFound(f"frame {index} of session {sid} not found")
        return frames[index].image

    def add_frame(
        self,
        sid: int,
        data: bytes,
        t: float | None = None,
        name: str | None = None,
        timestamp: datetime | None = None,
        wait: bool = False,
        timeout: float = 30.0,
        arrived: float | None = None,
    ) -> FrameStored:
        """Store one streamed PNG frame durably, then queue it for the live pipeline.

        Time, in order of precedence: ``t`` (s since the session's first frame), ``timestamp``
        or a sensor-style ``name`` (``[YYYY-MM-DD HH-MM-SS-mmm].png``, relative to the
        session's first timestamp), else the previous frame's t + 1/frame_rate. Times must
        increase (`Conflict` otherwise). With ``wait`` the result is returned too. ``arrived``
        (`time.perf_counter`) is when the frame reached the server, if earlier than this call
        (the latency of its results is counted from there).
        """
        arrived = time.perf_counter() if arrived is None else arrived
        sensor = self._sensor(sid)
        label = name or "frame"
        img, notes = self._decode(data, label, sensor)
        if notes:
            data = encode_png(img)
        if t is not None and not math.isfinite(t):
            raise BadInput("t: must be a finite number of seconds")
        ts = timestamp or (parse_sensor_timestamp(name) if name else None)
        if ts is not None and ts.tzinfo is not None:  # compare as naive UTC
            ts = ts.astimezone(UTC).replace(tzinfo=None)
        with self.store.frame_lock(sid):
            row = self.store.session_row(sid)
            last = self.store.last_frame(sid)
            count = 0 if last is None else last.index + 1
            if count >= self.settings.max_frames_per_session:
                raise TooLarge(
                    f"session {sid} holds {count} frames: max_frames_per_session="
                    f"{self.settings.max_frames_per_session}"
                )
            if t is None and ts is not None:
                t0s = row["t0"]
                if t0s is None:
                    t0 = ts if last is None else ts - timedelta(seconds=last.t + sensor.frame_interval)
                    self.store.set_session_field(sid, "t0", t0.isoformat())
                else:
                    t0 = datetime.fromisoformat(t0s)
                t = (ts - t0).total_seconds()
            if t is None:
                t = 0.0 if last is None else last.t + sensor.frame_interval
            if last is not None and t <= last.t:
                raise Conflict(
                    f"frame time t={t:.6g} s is not after the last frame's t={last.t:.6g} s "
                    f"(frame {last.index}); times must increase"
                )
            if last is None and t < 0:
                raise BadInput(f"t: {t} s is negative")
            fname = PurePosixPath(name.replace("\\", "/")).name if name else f"{count}.png"
            index = self.store.add_frame(
                sid, data, t, fname[:200], ts.isoformat() if ts else None, index=count
            )
            frame = Frame(index=index, t=t, image=img, name=fname, timestamp=ts)
            self.cache.append(sid, frame)
            self.bus.emit("frame_stored", session_id=sid, index=index, t=t, name=fname)
            # queued under the frame lock, so two producers' frames reach the live pipeline in
            # index order
            pending: Pending | None = None
            try:
                pending = self._live_session(sid, sensor).submit(frame, arrived)
            except (LiveUnavailable, LiveQueueFull) as exc:  # stored; a batch run can process it later
                notes.append(str(exc))
        result = None
        if pending is not None:
            if wait:
                if not pending.done.wait(timeout):
                    notes.append(f"frame {index}: not processed within {timeout:g} s (live backlog)")
                elif pending.error is not None:
                    notes.append(f"frame {index}: processing failed: {pending.error}")
                else:
                    result = pending.result
        return FrameStored(
            session_id=sid, index=index, t=t, name=fname, warnings=notes,
            result=FrameResultOut.model_validate(result) if result is not None else None,
        )
