"""Live processing of streamed frames: one `LiveSession` (a Pipeline + a worker thread) per
session that receives frames.

Frames arrive already stored (file + row); `LiveSession.submit` queues them and the worker
processes them in order on its own thread (never on the server's event loop), stores each
result in the session's live run and publishes ``frame_processed`` with the
arrival-to-result latency. The result is encoded to JSON once (`EncodedResult`): the stored
row and every websocket reuse that text. When frames are waiting, up to `BATCH_FRAMES` of them
are processed and their results committed in one transaction.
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
from pipeline.types import FrameResult

log = logging.getLogger(__name__)

BATCH_FRAMES = 16  # at most this many waiting frames share one result commit
BATCH_S = 0.05  # ... and at most this long of processing


class EncodedResult(dict[str, Any]):
    """A result dict that carries its JSON text (``.json``), encoded once by the live worker."""

    def __init__(self, d: dict[str, Any], text: str):
        super().__init__(d)
        self.json = text


def result_json(d: Any) -> str:
    """JSON text of a result: the cached encoding of an `EncodedResult`, else ``json.dumps``."""
    return d.json if isinstance(d, EncodedResult) else json.dumps(d)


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
        on_result: Callable[[int, Frame, FrameResult], None] | None = None,
    ):
        self.session_id = session_id
        self.run_id = run_id
        self.pipeline = pipeline
        self.store = store
        self.bus = bus
        self.processed = 0
        self.received = 0  # frames submitted to this run (its ``total``)
        self.last_index = -1
        self.latencies_ms: list[float] = []
        self.cpu_ms: list[float] = []  # CPU time of this thread per frame (process + store)
        self._queue: queue.Queue[Pending | None] = queue.Queue(maxsize=max_queue)
        self._on_stop = on_stop
        # called with (run id, frame, full FrameResult incl. pixel layers) after each frame is published
        # (the dashboard draws its image layers from it instead of recomputing them)
        self._on_result = on_result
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
        self.received += 1
        return item

    @property
    def backlog(self) -> int:
        return self._queue.qsize()

    def _loop(self) -> None:
        stopping = False
        while not stopping:
            item = self._queue.get()
            if item is None:
                break
            batch = [item]
            t_end = time.perf_counter() + BATCH_S
            done: list[tuple[Pending, EncodedResult, float, FrameResult]] = []
            while batch:
                it = batch.pop()
                c0 = time.thread_time()
                try:
                    r = self.pipeline.process(it.frame)
                    d = frame_result_dict(r)
                    done.append((it, EncodedResult(d, json.dumps(d)), time.thread_time() - c0, r))
                except Exception as exc:  # noqa: BLE001 - record, tell viewers, keep streaming
                    log.exception("live processing failed on session %d", self.session_id)
                    self._fail(it, f"{type(exc).__name__}: {exc}")
                if len(done) < BATCH_FRAMES and time.perf_counter() < t_end:
                    try:
                        nxt = self._queue.get_nowait()
                    except queue.Empty:
                        pass
                    else:
                        if nxt is None:
                            stopping = True
                        else:
                            batch.append(nxt)
            if done:
                self._commit(done)

    def _commit(self, done: list[tuple[Pending, EncodedResult, float, FrameResult]]) -> None:
        """Store the batch's results in one transaction, then publish them in order.

        ``done`` holds (frame, result, CPU seconds spent processing it, the full result)."""
        c0 = time.thread_time()
        try:
            self.store.add_run_frames(
                self.run_id, [(d["index"], d["t"], d.json) for _, d, _, _ in done],
                done=self.processed + len(done), total=max(self.received, self.processed + len(done)),
            )
        except Exception as exc:  # noqa: BLE001 - e.g. disk full: tell viewers, keep streaming
            log.exception("storing live results failed on session %d", self.session_id)
            for it, _, _, _ in done:
                self._fail(it, f"{type(exc).__name__}: {exc}")
            return
        now = time.perf_counter()
        commit_cpu = (time.thread_time() - c0) / len(done)
        for it, d, cpu, _ in done:
            self.processed += 1
            self.last_index = it.frame.index
            latency = (now - it.arrived) * 1e3
            self.latencies_ms.append(latency)
            self.cpu_ms.append((cpu + commit_cpu) * 1e3)
            it.result = d
            self.bus.emit(
                "frame_processed", session_id=self.session_id, run_id=self.run_id,
                index=d["index"], t=d["t"], result=d, latency_ms=latency,
            )
            it.done.set()
        if self._on_result is not None:
            for it, _, _, full in done:
                try:
                    self._on_result(self.run_id, it.frame, full)
                except Exception:  # noqa: BLE001 - a viewer's problem must not stop the stream
                    log.exception("live result listener failed on session %d", self.session_id)
        if len(self.latencies_ms) > 10_000:
            del self.latencies_ms[:5_000]
            del self.cpu_ms[:5_000]

    def _fail(self, it: Pending, error: str) -> None:
        """A frame that gets no result: tell viewers (``frame_failed``) and its waiter."""
        it.error = error
        self.bus.emit(
            "frame_failed", session_id=self.session_id, run_id=self.run_id,
            index=it.frame.index, error=error,
        )
        it.done.set()

    def stop(self, drain: bool = True, timeout_s: float = 60.0) -> bool:
        """Stop the thread and wait for it to end, so that none of this run's writes is still
        running afterwards; False (logged) if it is still running after ``timeout_s``.

        ``drain``: process what is queued first; else the queued frames are dropped from the
        queue (they are stored; a batch run can process them) and only the batch in hand
        (at most `BATCH_FRAMES` frames) is finished. Each dropped frame gets ``frame_failed``
        (so a stream client gets an answer for it) and its waiter an error.
        """
        if not drain:
            dropped = 0
            while True:
                try:
                    it = self._queue.get_nowait()
                except queue.Empty:
                    break
                if it is not None:
                    self._fail(it, "live run stopped before this frame was processed; it is stored")
                    dropped += 1
            if dropped:
                log.info("session %d: %d queued frames left for a batch run", self.session_id, dropped)
        self._queue.put(None)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.error("session %d: live worker still busy %.0f s after stop", self.session_id, timeout_s)
            return False
        if self._on_stop is not None:
            self._on_stop(self)
        return True
