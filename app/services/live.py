"""Live streams: the per-session live pipeline (`app.live.LiveSession`) that streamed frames are
queued to, its params, its run, subscribers to its results and its backlog / latency figures.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from typing import Any

from app.live import LiveSession
from app.services.core import ServicesCore
from app.services.errors import LiveUnavailable
from app.services.params import check_api_params
from pipeline.config import Params, SensorConfig
from pipeline.frames import Frame

log = logging.getLogger("app.services")

class LiveMixin(ServicesCore):
    """The live pipelines of streamed sessions (one per session, in this process)."""

    def _live_params(self, sid: int) -> Params:
        raw = self.store.session_row(sid)["live_params"]
        return Params.model_validate_json(raw) if raw else Params()

    def _live_session(self, sid: int, sensor: SensorConfig) -> LiveSession:
        with self._live_lock:
            live = self._live.get(sid)
            if live is not None:
                return live
            params = self._live_params(sid)
            try:
                pipe = self._pipeline_factory(sensor, params)
            except Exception as exc:  # noqa: BLE001 - e.g. a predictor model that cannot load
                log.exception("live pipeline of session %d cannot start", sid)
                raise LiveUnavailable(
                    f"live processing unavailable ({type(exc).__name__}: {exc}); the frame is stored"
                ) from exc
            # total = frames this live run has received (it grows with the stream: the live
            # worker writes it with each commit), done = those processed
            rid = self.store.create_run(
                sid, "live", params.model_dump_json(), total=0, name="live", status="running"
            )
            self.store.update_run(rid, started_at=time.time())
            live = LiveSession(
                sid, rid, pipe, self.store, self.bus, self.settings.live_queue_frames,
                on_result=functools.partial(self._live_result, sid),
            )
            self._live[sid] = live
        self.bus.emit("run_created", session_id=sid, run_id=rid, run=self.get_run(rid).model_dump(mode="json"))
        return live

    def _live_result(self, sid: int, rid: int, frame: Frame, result: Any) -> None:
        with self._live_lock:
            sinks = list(self._live_sinks.get(sid, ()))
        for fn in sinks:
            fn(rid, frame, result)

    def subscribe_live_results(self, sid: int, fn: Callable[[int, Frame, Any], None]) -> Callable[[], None]:
        """Call ``fn(run_id, Frame, FrameResult)`` (decoded image; pixel layers) for each frame the session's
        live pipeline processes in this process, on the live worker's thread after the frame's
        ``frame_processed`` event: keep it short (queue it). Returns the unsubscribe function."""
        with self._live_lock:
            self._live_sinks.setdefault(sid, []).append(fn)

        def unsubscribe() -> None:
            with self._live_lock:
                sinks = self._live_sinks.get(sid, [])
                if fn in sinks:
                    sinks.remove(fn)
                if not sinks:
                    self._live_sinks.pop(sid, None)

        return unsubscribe

    def live_params(self, sid: int) -> Params:
        """Params of the session's live pipeline (defaults until set)."""
        return self._live_params(sid)

    def live_run_id(self, sid: int) -> int | None:
        """The run receiving this session's streamed results in this process, if any."""
        with self._live_lock:
            live = self._live.get(sid)
        return None if live is None else live.run_id

    def set_live_params(self, sid: int, params: Params) -> None:
        """Params for the session's live pipeline; the current live run (if any) is finished
        and the next streamed frame starts a new one."""
        check_api_params(params)
        # under the frame lock, so no frame is being queued to the old pipeline meanwhile
        with self.store.frame_lock(sid):
            self.store.set_session_field(sid, "live_params", params.model_dump_json())
            live = self._stop_live(sid, drain=False)  # queued frames get frame_failed (stored)
        if live is not None:
            self._live_run_done(sid, live.run_id)

    def _stop_live(self, sid: int, drain: bool, rid: int | None = None) -> LiveSession | None:
        """Take the session's live pipeline out (only if it runs ``rid``, when given) and stop
        it (`LiveSession.stop`); the caller holds the session's frame lock, so no frame is
        queued to it meanwhile. Returns the stopped session, or None when there was none."""
        with self._live_lock:
            live = self._live.get(sid)
            if live is None or (rid is not None and live.run_id != rid):
                return None
            self._live.pop(sid)
        live.stop(drain=drain)
        return live

    def _live_run_done(self, sid: int, rid: int) -> None:
        """Record a stopped live run as done and tell viewers (``run_done``)."""
        self.store.update_run(rid, status="done", finished_at=time.time())
        self.bus.emit("run_done", session_id=sid, run_id=rid, run=self.get_run(rid).model_dump(mode="json"))

    def live_backlog(self) -> int:
        """Streamed frames waiting for the live pipelines (all sessions; the dashboard's drawing
        waits while there are any)."""
        with self._live_lock:
            lives = list(self._live.values())
        return sum(live.backlog for live in lives)

    def live_cpu_ms(self, sid: int) -> list[float]:
        """CPU time (ms) the live worker spent per frame (pipeline + result row) in this process."""
        with self._live_lock:
            live = self._live.get(sid)
        return [] if live is None else list(live.cpu_ms)

    def live_latencies_ms(self, sid: int) -> list[float]:
        """Arrival-to-result latencies (ms) of the frames processed live in this process."""
        with self._live_lock:
            live = self._live.get(sid)
        return [] if live is None else list(live.latencies_ms)
