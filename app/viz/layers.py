"""Image layers of a run, recomputed in-process through `pipeline.runner.Pipeline`.

The backend stores vector results only; the Otsu mask and the PaTS bands of each frame are
recomputed here with the run's own params over the session's frames (the front-end runs at
well over 100 fps) and kept as small PNG bit-code images (`app.viz.adapt.encode_layers`). A
`LayerCache` is filled by a background thread: batch runs from frame 0 to the end, live
sessions keep the pipeline and extend as frames arrive. The noise map (Fig. 11) is the running
share of frames in which each pixel was foreground.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.viz.adapt import decode_layers, encode_layers
from app.viz.draw import LayerImages
from pipeline.config import Params, SensorConfig
from pipeline.frames import Frame, decode_png

log = logging.getLogger(__name__)


class LayerCache:
    """Per-frame image layers of one run (thread-safe).

    ``frames_png(i)`` reads frame i's PNG bytes; ``frame_times()`` the times; ``on_progress`` is
    called with (done, total) after each batch of frames.
    """

    def __init__(
        self,
        sensor: SensorConfig,
        params: dict[str, Any],
        frame_png: Callable[[int], bytes],
        frame_count: Callable[[], int],
        frame_time: Callable[[int], float],
        on_progress: Callable[[int, int], None] | None = None,
    ):
        self.sensor = sensor
        self.params = params
        self._frame_png = frame_png
        self._frame_count = frame_count
        self._frame_time = frame_time
        self._on_progress = on_progress
        self._codes: dict[int, bytes] = {}
        self._fg_sum: NDArray[np.int32] = np.zeros((sensor.height, sensor.width), np.int32)
        self._n = 0
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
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
            if self._n == 0:
                return None
            return (self._fg_sum / float(self._n)).astype(np.float32)

    def poke(self) -> None:
        """New frames may be available (live sessions)."""
        self._wake.set()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def _work(self) -> None:
        try:
            from pipeline.runner import Pipeline

            pipe = Pipeline(self.sensor, Params.model_validate(self.params))
        except Exception as exc:  # noqa: BLE001 - show the reason in the GUI, keep the viewer up
            self.error = f"image layers unavailable: {exc}"
            log.warning(self.error)
            return
        k = 0
        while not self._stop.is_set():
            total = self._frame_count()
            if k >= total:
                self._wake.wait(timeout=1.0)
                self._wake.clear()
                continue
            try:
                img = decode_png(self._frame_png(k), f"frame {k}", self.sensor)
                res = pipe.process(Frame(index=k, t=self._frame_time(k), image=img, name=str(k)))
                code = encode_layers(res)
            except Exception as exc:  # noqa: BLE001 - a bad frame must not kill the viewer
                self.error = f"frame {k}: {exc}"
                log.warning("layer recompute failed at frame %s: %s", k, exc)
                k += 1
                continue
            with self._lock:
                self._codes[k] = code
                self._fg_sum += res.detection.foreground
                self._n = k + 1
            k += 1
            if self._on_progress is not None and (k % 20 == 0 or k == total):
                self._on_progress(k, total)
