"""`SessionCore`: what every viewer of one session shares (the viser server, frame times, ground
truth, decoded raw frames, the image layers of each run shown) and the list of its viewers.

View state (frame, playback, layers, camera, presenter mode, the run shown) belongs to each
viewer (`app.viz.viewer.ClientView`, one per browser tab); data (runs, labels, presets) lives in
the backend and reaches every viewer through the bus's events.
"""

from __future__ import annotations

import functools
import logging
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from app.events import Event, Subscription
from app.viz.backend import VizBackend
from app.viz.layers import LayerCache
from app.viz.quiet import viser_quiet
from app.viz.scene import set_top_down_camera
from pipeline.config import SensorConfig
from pipeline.frames import decode_png

log = logging.getLogger("app.viz.viewer")

RAW_CACHE_FRAMES = 32


class _SharedLayers:
    """One run's `LayerCache` and the viewers showing it (their progress callbacks)."""

    def __init__(self, cache: LayerCache):
        self.cache = cache
        self.listeners: list[Callable[[int, int], None]] = []


class SessionCore:
    """The shared part of a session's dashboard (see module doc)."""

    def __init__(self, backend: VizBackend, sid: int, host: str = "127.0.0.1"):
        self.backend = backend
        self.sid = sid
        self.info: dict[str, Any] = backend.session(sid)
        self.sensor = SensorConfig.model_validate(self.info["sensor"])
        with viser_quiet():
            self.server = viser.ViserServer(host=host, port=0, label=f"EchoTrack · {self.info['name']}", verbose=False)
        self.port = self.server.get_port()
        # the camera a browser starts with, before it is fitted to its own canvas
        set_top_down_camera(self.server.initial_camera, self.sensor, viewport=(880, 720))
        self._lock = threading.RLock()
        self._closed = False
        self._times: list[float] = backend.frame_times(sid)
        self._raw: OrderedDict[int, NDArray[np.uint8]] = OrderedDict()
        self._layers: dict[int, _SharedLayers] = {}
        self._backlog_failed = False
        self.gt_by_frame: dict[int, NDArray[np.float64]] = {}
        self.gt_tracks: dict[int, NDArray[np.float64]] = {}
        self._load_ground_truth()
        self._sub: Subscription = backend.bus.subscribe(self._on_event, session_id=sid, kinds=("frame_stored",))
        # the live pipeline's full results (pixel layers): image layers without recomputation
        self._unsub_live = backend.subscribe_live_results(sid, self._on_live_result)

    # -- shared data ------------------------------------------------------------------------
    @property
    def times(self) -> list[float]:
        with self._lock:
            return list(self._times)

    def _frame_count(self) -> int:
        return len(self._times)

    def _frame_time(self, i: int) -> float:
        return self._times[i]

    @property
    def has_ground_truth(self) -> bool:
        return bool(self.gt_tracks)

    def _load_ground_truth(self) -> None:
        try:
            rows = self.backend.ground_truth(self.sid) if self.info.get("has_ground_truth") else []
        except LookupError:
            rows = []
        by_frame: dict[int, list[list[float]]] = {}
        by_id: dict[int, list[list[float]]] = {}
        for r in rows:
            if int(r.get("visible", 1)):
                by_frame.setdefault(int(r["frame"]), []).append([float(r["id"]), float(r["x"]), float(r["y"])])
                by_id.setdefault(int(r["id"]), []).append([float(r["t"]), float(r["x"]), float(r["y"])])
        self.gt_by_frame = {k: np.asarray(v, np.float64) for k, v in by_frame.items()}
        self.gt_tracks = {k: np.asarray(v, np.float64) for k, v in by_id.items()}

    def raw_frame(self, index: int) -> NDArray[np.uint8] | None:
        """Frame ``index`` decoded (H, W) uint8 (a small LRU cache shared by the viewers)."""
        with self._lock:
            img = self._raw.get(index)
            if img is not None:
                self._raw.move_to_end(index)
                return img
        try:
            img = decode_png(self.backend.frame_png(self.sid, index), f"frame {index}", self.sensor)
        except (LookupError, ValueError, OSError):
            return None
        self._keep_raw(index, img)
        return img

    def _keep_raw(self, index: int, img: NDArray[np.uint8]) -> None:
        with self._lock:
            self._raw[index] = img
            self._raw.move_to_end(index)
            while len(self._raw) > RAW_CACHE_FRAMES:
                self._raw.popitem(last=False)

    def live_busy(self) -> bool:
        try:
            busy = self.backend.live_backlog() > 0
        except Exception:  # noqa: BLE001 - never let this stop the drawing; but say why
            if not self._backlog_failed:  # once (this is asked several times a second), with the traceback
                log.exception("viewer %s: reading the live backlog failed; drawing without waiting", self.sid)
            self._backlog_failed = True
            return False
        self._backlog_failed = False
        return busy

    # -- image layers, one cache per run shown (by any viewer) ------------------------------
    def acquire_layers(
        self, rid: int, params: dict[str, Any], live: bool, on_progress: Callable[[int, int], None]
    ) -> tuple[LayerCache, bool]:
        """The image layers of run ``rid`` (made when no viewer shows it yet: then ``True``);
        ``on_progress(done, total)`` is called as frames come in until `release_layers`."""
        with self._lock:
            shared = self._layers.get(rid)
            made = shared is None
            if shared is None:
                cache = LayerCache(
                    self.sensor,
                    params,
                    frame_png=lambda i: self.backend.frame_png(self.sid, i),
                    frame_count=self._frame_count,
                    frame_time=self._frame_time,
                    on_progress=functools.partial(self._layer_progress, rid),
                    live=live,
                    busy=self.live_busy,
                )
                shared = self._layers[rid] = _SharedLayers(cache)
            shared.listeners.append(on_progress)
            return shared.cache, made

    def release_layers(self, rid: int, on_progress: Callable[[int, int], None]) -> None:
        """A viewer no longer shows run ``rid``; the last one out stops its cache."""
        with self._lock:
            shared = self._layers.get(rid)
            if shared is None:
                return
            if on_progress in shared.listeners:
                shared.listeners.remove(on_progress)
            if shared.listeners:
                return
            del self._layers[rid]
        shared.cache.stop()

    def _layer_progress(self, rid: int, done: int, total: int) -> None:
        with self._lock:
            shared = self._layers.get(rid)
            listeners = list(shared.listeners) if shared is not None else []
        for fn in listeners:
            try:
                fn(done, total)
            except Exception:  # noqa: BLE001 - one viewer's failure must not stop the others
                log.exception("viewer %s: layer progress callback failed", self.sid)

    # -- events -----------------------------------------------------------------------------
    def _on_event(self, ev: Event) -> None:
        if self._closed or ev.kind != "frame_stored":
            return
        idx = int(ev.payload["index"])
        t = float(ev.payload.get("t", 0.0))
        with self._lock:
            while len(self._times) <= idx:
                self._times.append(t)
            self._times[idx] = t
            caches = [s.cache for s in self._layers.values()]
        for c in caches:
            c.poke()

    def _on_live_result(self, rid: int, frame: Any, result: Any) -> None:
        """Live worker's thread: keep the decoded frame for drawing (no re-read from disk) and
        hand the full result to the layer cache of that run."""
        if self._closed:
            return
        img = getattr(frame, "image", None)
        if isinstance(img, np.ndarray) and img.shape == (self.sensor.height, self.sensor.width):
            self._keep_raw(int(frame.index), img)
        with self._lock:
            shared = self._layers.get(rid)
        if shared is not None and shared.cache.live:
            shared.cache.feed(result)

    def close_core(self) -> None:
        self._closed = True
        self._sub.close()
        self._unsub_live()
        with self._lock:
            caches = [s.cache for s in self._layers.values()]
            self._layers.clear()
        for c in caches:
            c.stop(join_timeout_s=5.0)
        with viser_quiet():
            self.server.stop()
