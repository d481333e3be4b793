"""Image layers of a run, recomputed in-process through `pipeline.runner.Pipeline`.

The backend stores vector results only; the Otsu mask and the PaTS bands of each frame are
recomputed here with the run's own params over the session's frames (the front-end runs at
well over 100 fps) and kept as small compressed bit-code images (`app.viz.adapt.encode_layers`). A
`LayerCache` is filled by a background thread: batch runs from frame 0 to the end, live
sessions keep the pipeline and extend as frames arrive. The noise map (Fig. 11) is the running
share of frames in which each pixel was foreground.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.viz.adapt import decode_code, decode_layers, encode_code, layer_code
from app.viz.draw import LayerImages
from pipeline.config import Params, SensorConfig
from pipeline.frames import Frame, decode_png
from pipeline.types import FrameResult

log = logging.getLogger(__name__)


FEED_PENDING = 8  # fed results waiting for the worker; older ones are dropped (no layers)


def lower_thread_priority(niceness: int = 10) -> None:
    """Make the calling thread yield the CPU to the server's other threads (Linux: per-thread
    nice value; elsewhere, or without permission, nothing happens). Drawing runs at this lower
    priority so the live pipeline never waits for it."""
    import os

    get_id = getattr(threading, "get_native_id", None)
    setprio = getattr(os, "setpriority", None)
    if get_id is None or setprio is None:
        return
    try:
        setprio(os.PRIO_PROCESS, get_id(), niceness)
    except OSError:
        pass


MAX_YIELD_S = 1.0  # the longest drawing / layer work waits for the live pipelines


def yield_while(busy: Callable[[], bool] | None, stop: threading.Event, max_s: float = MAX_YIELD_S) -> None:
    """Wait (at most ``max_s``) while ``busy()``: the dashboard's work gives way to streamed
    frames waiting for the live pipeline (same process, same GIL, same cores)."""
    if busy is None:
        return
    deadline = time.monotonic() + max_s
    while busy() and not stop.is_set() and time.monotonic() < deadline:
        stop.wait(0.01)


class LayerCache:
    """Per-frame image layers of one run (thread-safe).

    ``frames_png(i)`` reads frame i's PNG bytes; ``frame_times()`` the times; ``on_progress`` is
    called with (done, total) after each batch of frames.

    Batch runs (``live=False``): the worker recomputes frames ``first_index..`` with its own
    `Pipeline`. Live runs (``live=True``): the live pipeline's own results are handed over with
    `feed` (same params, same frames, so the same layers) and only encoded here; only the frames
    the run had processed before this cache existed (``index < backfill_until``) are recomputed,
    then the pipeline is dropped. Fed results the worker could not take in time (more than
    `FEED_PENDING` waiting) are skipped: those frames show without image layers.
    """

    def __init__(
        self,
        sensor: SensorConfig,
        params: dict[str, Any],
        frame_png: Callable[[int], bytes],
        frame_count: Callable[[], int],
        frame_time: Callable[[int], float],
        on_progress: Callable[[int, int], None] | None = None,
        live: bool = False,
        first_index: int = 0,
        busy: Callable[[], bool] | None = None,
    ):
        self.sensor = sensor
        self.params = params
        self.live = live
        self.first_index = int(first_index)
        self._frame_png = frame_png
        self._frame_count = frame_count
        self._frame_time = frame_time
        self._on_progress = on_progress
        self._busy = busy
        self._codes: dict[int, bytes] = {}
        self._last: tuple[int, NDArray[np.uint8]] | None = None
        self._fg_sum: NDArray[np.int32] = np.zeros((sensor.height, sensor.width), np.int32)
        self._n = 0
        self._frames_seen = 0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._fed: dict[int, FrameResult] = {}
        self._backfill_until: int | None = None if live else -1
        self.error: str | None = None
        self._thread = threading.Thread(target=self._work, name="viz-layers", daemon=True)
        self._thread.start()

    @property
    def done(self) -> int:
        return self._n

    def get(self, index: int) -> LayerImages | None:
        with self._lock:
            data = self._codes.get(index)
        return decode_layers(data) if data is not None else None

    def noise_map(self) -> NDArray[np.float32] | None:
        with self._lock:
            if self._frames_seen == 0:
                return None
            return (self._fg_sum / float(self._frames_seen)).astype(np.float32)

    def feed(self, result: FrameResult) -> None:
        """A live result of this run (called on the live worker's thread: only queues it)."""
        if not self.live or self._stop.is_set():
            return
        with self._lock:
            self._fed[int(result.index)] = result
            while len(self._fed) > FEED_PENDING:
                del self._fed[min(self._fed)]
        self._wake.set()

    def set_backfill(self, first_index: int, until: int) -> None:
        """Live runs: the run starts at frame ``first_index``; frames ``< until`` were processed
        before this cache was fed (they are recomputed). Until this is called, fed results wait."""
        self.first_index = int(first_index)
        self._backfill_until = max(int(until), self.first_index)
        self._wake.set()

    def poke(self) -> None:
        """New frames may be available (live sessions)."""
        self._wake.set()

    def stop(self, join_timeout_s: float | None = None) -> None:
        """Ask the worker to stop after its current frame; with ``join_timeout_s``, also wait
        that long for it (on close, so that no frame is mid-computation at interpreter exit)."""
        self._stop.set()
        self._wake.set()
        if join_timeout_s is not None and self._thread is not threading.current_thread():
            self._thread.join(join_timeout_s)

    def get_code(self, index: int) -> NDArray[np.uint8] | None:
        """Frame ``index``'s layer code (H, W) uint8 (`app.viz.adapt` bits), None if not ready."""
        with self._lock:
            last = self._last
            if last is not None and last[0] == index:
                return last[1]
            data = self._codes.get(index)
        return decode_code(data) if data is not None else None

    def _store(self, k: int, res: FrameResult) -> None:
        arr = layer_code(res)
        code = encode_code(arr)
        with self._lock:
            self._last = (k, arr)  # the newest frame, uncompressed: what a live viewer draws
            self._codes[k] = code
            self._fg_sum += res.detection.foreground
            self._frames_seen += 1
            self._n = k + 1

    def _work(self) -> None:
        lower_thread_priority()
        pipe: Any = None
        while self.live and self._backfill_until is None and not self._stop.is_set():
            self._wake.wait(timeout=1.0)
            self._wake.clear()
        k = self.first_index
        while not self._stop.is_set():
            total = self._frame_count()
            backfill = self._backfill_until
            res: FrameResult | None = None
            if self.live and backfill is not None and k >= backfill:
                pipe = None  # caught up with the live pipeline: no recomputation from here on
                with self._lock:
                    for old in [i for i in self._fed if i < k]:
                        del self._fed[old]
                    if self._fed:
                        k = min(self._fed)  # a gap (skipped while busy) has no layers
                        res = self._fed.pop(k)
                if res is None:
                    self._wake.wait(timeout=1.0)
                    self._wake.clear()
                    continue
            elif k >= total:
                self._wake.wait(timeout=1.0)
                self._wake.clear()
                continue
            yield_while(self._busy, self._stop)
            try:
                if res is None:
                    if pipe is None:
                        from pipeline.runner import Pipeline

                        pipe = Pipeline(self.sensor, Params.model_validate(self.params))
                    img = decode_png(self._frame_png(k), f"frame {k}", self.sensor)
                    res = pipe.process(Frame(index=k, t=self._frame_time(k), image=img, name=str(k)))
                self._store(k, res)
            except Exception as exc:  # noqa: BLE001 - a bad frame must not kill the viewer
                self.error = f"frame {k}: {exc}"
                log.warning("layer recompute failed at frame %s: %s", k, exc, exc_info=True)
                if pipe is None and not self.live:
                    return
            k += 1
            if self._on_progress is not None and (k % 20 == 0 or k == total or self.live):
                self._on_progress(k, max(total, k))
