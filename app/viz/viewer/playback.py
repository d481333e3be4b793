"""Rendering and playback: the render thread (coalesced redraws), composing a frame's image
layers, drawing the scene, the frame slider and the play thread.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from numpy.typing import NDArray

from app.viz import compare, draw
from app.viz.layers import lower_thread_priority, yield_while
from app.viz.viewer.base import (
    MIN_RENDER_INTERVAL_S,
    ViewerBase,
    frame_info_text,
)

log = logging.getLogger("app.viz.viewer")

class PlaybackMixin(ViewerBase):
    """Drawing the current frame and advancing it."""

    def _on_layer_progress(self, done: int, total: int) -> None:
        if self._closed:
            return
        if done % 20 == 0 or done == total:
            self.gui_layer_status.content = f"Image layers: {done}/{total} frames"
        if done == total or done % 100 == 0 or done - 1 == self.index:
            self.request_render()

    def _render_loop(self) -> None:
        lower_thread_priority()  # drawing never delays the live pipeline
        while not self._closed:
            with self._render_cv:
                while not self._closed:
                    if self._render_due is None:
                        self._render_cv.wait(timeout=1.0)
                        continue
                    wait = max(self._render_due, self._last_render + MIN_RENDER_INTERVAL_S) - time.monotonic()
                    if wait <= 0:
                        break
                    self._render_cv.wait(timeout=wait)
                self._render_due = None
            if self._closed:
                return
            yield_while(self._live_busy, self._closing)  # streamed frames first
            try:
                self.render()
            except Exception:  # noqa: BLE001 - keep drawing subsequent frames
                log.exception("render failed")
            self._last_render = time.monotonic()

    def frame_images(self, index: int) -> tuple[draw.LayerImages | None, NDArray[np.float32] | None]:
        cache = self.layer_cache
        if cache is None:
            return None, None
        return cache.get(index), cache.noise_map()

    def compose(self, index: int) -> NDArray[np.uint8]:
        """The map image of frame ``index`` with the visible image layers (sensor orientation)."""
        raw = self.raw_frame(index) if 0 <= index < len(self.times) else None
        vis = self.scene.visible
        cache = self.layer_cache
        if raw is not None and cache is not None and "raw" in vis and not vis & {"noise_map", "exclusion"}:
            code = cache.get_code(index)
            if code is not None:
                return draw.compose_code(raw, code, vis)
        layers = cache.get(index) if cache is not None else None
        # the noise map (a division over the whole image) only when a layer shows it
        noise = cache.noise_map() if cache is not None and ("noise_map" in vis or "exclusion" in vis) else None
        excl = draw.exclusion_mask(noise, self.exclusion_threshold) if (noise is not None and "exclusion" in vis) else None
        return draw.compose_image(raw, layers, vis, noise=noise, exclusion=excl, shape=(self.sensor.height, self.sensor.width))

    def render(self) -> None:
        t0 = time.perf_counter()
        with self._lock:
            index = self.index
            pos = self._position(index)
            views = self.views
            frame = views[pos] if pos is not None else None
            labels = dict(self.labels)
            selected = self.selected
            compare_views = self.compare_views
            t = self.times[index] if 0 <= index < len(self.times) else 0.0
        image = draw.to_texture(self.compose(index))
        if frame is None:
            frame = draw.FrameView(index=index, t=t, detections=np.zeros((0, 2)), gt=self._gt_by_frame.get(index, np.zeros((0, 3))))
            history: list[draw.FrameView] = [frame]
            upto = 0
        else:
            history = views
            upto = pos if pos is not None else 0
        sd = draw.scene_draw(
            frame,
            history,
            upto,
            labels,
            trail_seconds=self.trail_seconds,
            selected=selected,
            gt_history=self._gt_history(t) if self._gt_tracks else None,
            show_label_names=not self.presenter,
            px_per_m=self.map_scale(),
            font_scale=self.scene.font_scale,
            bounds=self._bounds,
        )
        if compare_views:
            pos_b = next((i for i, v in enumerate(compare_views) if v.index == index), None)
            sd = compare.overlay(
                sd, frame, compare_views[pos_b] if pos_b is not None else None, compare_views,
                pos_b if pos_b is not None else 0, self.trail_seconds, self.map_scale(),
                self.scene.font_scale, self._bounds,
            )
        else:
            sd = compare.without_compare(sd)
        self.scene.update(sd, image)
        n = len(frame.tracks)
        self.gui_frame_info.content = frame_info_text(index, len(self.times), t, len(frame.detections), n)
        self._after_render(index, t)
        timings = getattr(self, "timings", None)
        if timings is not None and "first_render_s" not in timings:
            timings["first_render_s"] = time.perf_counter() - t0
            timings["first_frame_sent_at"] = time.time()

    def set_index(self, index: int, from_slider: bool = False) -> None:
        n = len(self.times)
        if n == 0:
            return
        with self._lock:
            self.index = max(0, min(n - 1, index))
        if not from_slider:
            self._suppress_set(self.gui_slider, self.index)
        self.request_render()

    def _play_loop(self) -> None:
        while not self._closed:
            if not self.playing or len(self.times) < 2:
                time.sleep(0.05)
                continue
            with self._lock:
                i = self.index
                n = len(self.times)
                dt = (self.times[i + 1] - self.times[i]) if i + 1 < n else self.sensor.frame_interval
            time.sleep(max(1 / 60, min(2.0, dt if dt > 0 else self.sensor.frame_interval) / self.speed))
            if not self.playing:
                continue
            if i + 1 >= n:
                if self.loop:
                    self.set_index(0)
                else:
                    self.playing = False
                    self._suppress_set(self.gui_play, "Play")
                continue
            self.set_index(i + 1)

    def _update_frame_slider(self) -> None:
        n = max(1, len(self.times))
        if self.gui_slider.max != n - 1:
            self.gui_slider.max = n - 1
        if self.follow_live and self.run.get("kind") == "live":
            self._suppress_set(self.gui_slider, min(self.index, n - 1))
