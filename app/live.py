"""Live processing of streamed frames: one `LiveSession` (a Pipeline + a worker thread) per
session that receives frames.

Frames arrive already stored (file + row); `LiveSession.submit` queues them and the worker
processes them in order, stores each result in the session's live run and publishes
``frame_processed`` with the arrival-to-result latency.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from app.events import EventBus
from app.results import frame_result_dict
from app.store import Store
from pipeline.frames import Frame

log = logging.getLogger(__name__)


@dataclass
class Pending:
    """A queued frame; ``done`` is set when its result (or error) is in."""

    frame: Frame
    arrived: float
    done: threading.Event = field(default_factory=threading.Event)
    result: dict[str, Any] | None = None
    error: str | None = None


class LiveQueueFull(RuntimeError):
    """The live backlog is at its limit (the API answers 503)."""


class LiveSession:
    """Processes one session's streamed frames in arrival order on its own thread."""

    def __init__(
        self,
        session_id: int,
        run_id: int,
        pipeline: Any,
        store: Store,
        bus: EventBus,
        max_queue: int,
        on_stop: Callable[[LiveSession], None] | None = None,
    ):
        self.session_id = session_id
        self.run_id = run_id
        self.pipeline = pipeline
        self.store = store
        self.bus = bus
        self.processed = 0
        self.last_index = -1
        self.latencies_ms: list[float] = []
        self.cpu_ms: list[float] = []  # CPU time of this thread per frame (process + store)
        self._queue: queue.Queue[Pending | None] = queue.Queue(maxsize=max_queue)
        self._on_stop = on_stop
        self._thread = threading.Thread(
            target=self._loop, name=f"echotrack-live-{session_id}", daemon=True
        )
        self._thread.start()

    def submit(self, frame: Frame, arrived: float) -> Pending:
        item = Pending(frame=frame, arrived=arrived)
        try:
            self._queue.put_nowait(item)
        except queue.Full as exc:
            raise LiveQueueFull(
                f"session {self.session_id}: live backlog full ({self._queue.maxsize} frames); "
                "the frame is stored and will be processed by a batch run"
            ) from exc
        return item

    @property
    def backlog(self) -> int:
        return self._queue.qsize()

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                break
            c0 = time.thread_time()
            try:
                r = self.pipeline.process(item.frame)
                d = frame_result_dict(r)
                self.processed += 1
                self.last_index = item.frame.index
                self.store.add_run_frames(
                    self.run_id, [(d["index"], d["t"], json.dumps(d))], done=self.processed
                )
                latency = (time.perf_counter() - item.arrived) * 1e3
                self.latencies_ms.append(latency)
                self.cpu_ms.append((time.thread_time() - c0) * 1e3)
                if len(self.latencies_ms) > 10_000:
                    del self.latencies_ms[:5_000]
                    del self.cpu_ms[:5_000]
                item.result = d
                self.bus.emit(
                    "frame_processed",
                    session_id=self.session_id,
                    run_id=self.run_id,
                    index=d["index"],
                    t=d["t"],
                    result=d,
                    latency_ms=latency,
                )
            except Exception as exc:  # noqa: BLE001 - record, tell viewers, keep streaming
                log.exception("live processing failed on session %d", self.session_id)
                item.error = f"{type(exc).__name__}: {exc}"
                self.bus.emit(
                    "frame_failed",
                    session_id=self.session_id,
                    run_id=self.run_id,
                    index=item.frame.index,
                    error=item.error,
                )
            finally:
                item.done.set()

    def stop(self, timeout: float = 10.0) -> None:
        """Process what is queued, then stop the thread."""
        self._queue.put(None)
        self._thread.join(timeout=timeout)
        if self._on_stop is not None:
            self._on_stop(self)
