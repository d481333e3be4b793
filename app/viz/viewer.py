"""`SessionViewer`: one session's viser server, scene, GUI panels and playback.

Every viewer of a session connects (through the app's proxy) to the same `viser.ViserServer`,
whose scene and GUI are server-wide: all browsers see the same frame, layers, selection and
labels. The viewer only reads results from the backend (`VizBackend`) and writes scene handles;
user actions (labels, re-runs, presets, masks) go back through the backend.

Threads: viser runs GUI callbacks in its pool; a render thread draws the latest requested
state (requests coalesce); a playback thread advances the frame; a `LayerCache` thread
recomputes image layers. Shared state is guarded by ``self._lock``.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections import OrderedDict
from typing import Any

import numpy as np
import viser
import viser.uplot
from numpy.typing import NDArray

from app.events import Event, Subscription
from app.viz import draw, params_ui, tables
from app.viz.adapt import view_from_json
from app.viz.backend import VizBackend
from app.viz.layers import LayerCache, lower_thread_priority, yield_while
from app.viz.quiet import viser_quiet
from app.viz.scene import SceneLayers, set_top_down_camera
from pipeline.config import SensorConfig
from pipeline.frames import decode_png

log = logging.getLogger(__name__)

# Drawing: at most one redraw per MIN_RENDER_INTERVAL_S per session (all browsers of a session
# share the scene, so this is also the per-viewer rate); requests in between coalesce and the
# redraw shows the newest state (latest wins, no queue of draws).
MIN_RENDER_INTERVAL_S = 0.2
# a streamed frame whose image layers are late is drawn without them after this long
LIVE_LAYER_WAIT_S = 0.5
#: the Layers legend: every colour the map uses (app/viz/draw.py)
LEGEND = (
    "**Image**: red = persistent (PaTS s ≥ red_min), blue = transient; yellow tint = Otsu mask; "
    "purple = exclusion mask.  \n"
    "**Boxes**: light red = red clusters, orange = occlusion boxes, cyan = candidate clusters.  \n"
    "**Points**: white = detections (pink: a live red cluster, a standing walker); green = ground "
    "truth; magenta = +1 s prediction with its 0.3 m tolerance circle.  \n"
    "**Tracks**: ID label, trail and velocity arrow in the track's own colour (green once "
    "labelled pedestrian, grey noise, orange unsure); yellow ring = selected track. Click a "
    "track in the map to select it."
)
#: while a live run is shown, its track list, Label and Metrics panels are rebuilt at most this
#: often (s) from the frames streamed in, and once more when the run ends
LIVE_TABLES_EVERY_S = 1.0
RAW_CACHE_FRAMES = 16
SPEEDS = ("0.25x", "0.5x", "1x", "2x", "4x", "8x")
NONE_OPT = "—"
# Params naming server files are not accepted over the API (masks travel as polygons).
SERVER_PATH_PARAMS = frozenset({"detect.exclusion.mask_path", "predictor.model_path"})


# per-frame result fields only the drawing needs (kept in the frame's `draw.FrameView`); the
# viewer's copy of the results drops them (a long live session keeps one entry per frame)
VIEW_ONLY_FIELDS = frozenset({"candidates", "red_clusters", "occlusion_boxes", "removed", "timings_ms"})


def frame_info_text(index: int, count: int, t: float, detections: int, tracks: int) -> str:
    """The View tab's header line. Frame numbers are the 0-based frame indices the *Frame*
    slider, the REST API (``/frames/{index}``) and the CSV ``frame`` columns use, so the header
    and the slider always show the same number: ``Frame 68 of 0-479`` (480 frames)."""
    last = max(count - 1, 0)
    return f"**Frame {index} of 0-{last}** · t = {t:.2f} s · {detections} detections · {tracks} tracks"


def _slim(result: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in result.items() if k not in VIEW_ONLY_FIELDS}
    # the tables only count the detections (their positions are in the FrameView)
    out["detections"] = (None,) * len(result.get("detections") or ())
    return out


class SessionViewer:
    """The dashboard of one session (see module doc)."""

    def __init__(self, backend: VizBackend, sid: int, host: str = "127.0.0.1"):
        self.backend = backend
        self.sid = sid
        info = backend.session(sid)
        self.info = info
        self.sensor = SensorConfig.model_validate(info["sensor"])
        with viser_quiet():
            self.server = viser.ViserServer(host=host, port=0, label=f"EchoTrack · {info['name']}", verbose=False)
        self.port = self.server.get_port()
        self._lock = threading.RLock()
        self._render_cv = threading.Condition()
        self._render_due: float | None = None  # time.monotonic() by which to draw again
        self._last_render = 0.0
        self._closed = False
        self._closing = threading.Event()
        self._live_tables_at = 0.0  # time.monotonic() of the last live track-list rebuild
        self._live_tables_dirty = False  # live frames came in since

        # State.
        self.times: list[float] = backend.frame_times(sid)
        self.index = 0
        self.playing = False
        self.speed = 1.0
        self.loop = True
        self.follow_live = True
        self.trail_seconds = 3.0
        self.selected: int | None = None
        self.run_id: int | None = None
        self.prev_run_id: int | None = None
        self.pending_run_id: int | None = None
        self.results: list[dict[str, Any]] = []
        self.views: list[draw.FrameView] = []
        self.labels: dict[int, str] = {}
        self.rows: list[tables.TrackRow] = []
        self.metrics: dict[int, dict[str, Any]] = {}
        self.params: dict[str, Any] = backend.session_params(sid) or backend.default_params()
        self.layer_cache: LayerCache | None = None
        self._layer_run_id: int | None = None
        self._show_gen = 0  # bumped by every show_run; only the latest one commits
        self.exclusion_threshold = 0.5
        self.presenter = False
        # (playing, loop, layers shown) to restore when presenter mode is turned off
        self._before_presenter: tuple[bool, bool, frozenset[str]] | None = None
        self._label_counts: dict[int, int] = {}  # run id -> tracks labelled (runs of this session)
        self._raw_cache: OrderedDict[int, NDArray[np.uint8]] = OrderedDict()
        self._gt_by_frame: dict[int, NDArray[np.float64]] = {}
        self._gt_tracks: dict[int, NDArray[np.float64]] = {}
        self._suppress = False
        self._run_kinds: dict[int, str] = {}
        self.run: dict[str, Any] = {}
        self._param_timer: threading.Timer | None = None
        self._backlog_failed = False
        self._load_ground_truth()

        server = self.server
        # Frame the map for a ~880 x 720 px canvas (the landing page's embedded view) left of the
        # GUI panel. Not re-fitted per client: moving a client's camera from the server made the
        # 1.1.1 client stall for up to a minute in software WebGL.
        set_top_down_camera(server.initial_camera, self.sensor, viewport=(880, 720))
        server.gui.configure_theme(control_width="large", dark_mode=True, show_logo=False, show_share_button=False)
        self.scene = SceneLayers(server, self.sensor)
        self._build_gui()

        @server.scene.on_click()
        def _(event: viser.SceneClickEvent) -> None:
            self._on_scene_click(event.ray_origin, event.ray_direction)

        self._events: queue.Queue[Event] = queue.Queue()
        self._event_thread = threading.Thread(target=self._event_loop, name=f"viz-events-{sid}", daemon=True)
        self._event_thread.start()
        self._sub: Subscription = backend.bus.subscribe(self._on_event, session_id=sid)
        # the live pipeline's full results (pixel layers): image layers without recomputation
        self._unsub_live = backend.subscribe_live_results(sid, self._on_live_result)
        self._render_thread = threading.Thread(target=self._render_loop, name=f"viz-render-{sid}", daemon=True)
        self._render_thread.start()
        self._play_thread = threading.Thread(target=self._play_loop, name=f"viz-play-{sid}", daemon=True)
        self._play_thread.start()

        # the stream's live run, else the newest batch run, else the newest run (a finished live run)
        rid = info.get("live_run_id") or info.get("latest_run_id") or info.get("last_run_id")
        if rid is not None:
            self.show_run(int(rid))
        else:  # e.g. a fresh upload: say there is no run yet, and how to make one
            self._refresh_label_panel()
            self.gui_run_status.content = (
                "No run yet: press *Re-run now* (the values in Tune), or *Load preset* "
                "(`tracking_tuned` is the recommended one)."
            )
            self.request_render()

    # ------------------------------------------------------------------ data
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
        self._gt_by_frame = {k: np.asarray(v, np.float64) for k, v in by_frame.items()}
        self._gt_tracks = {k: np.asarray(v, np.float64) for k, v in by_id.items()}

    def _gt_history(self, t: float) -> dict[int, NDArray[np.float64]]:
        out = {}
        for gid, arr in self._gt_tracks.items():
            m = (arr[:, 0] <= t + 1e-9) & (arr[:, 0] >= t - self.trail_seconds)
            if m.sum() >= 2 and abs(arr[m][-1, 0] - t) < 0.2:
                out[gid] = arr[m]
        return out

    def raw_frame(self, index: int) -> NDArray[np.uint8] | None:
        with self._lock:
            img = self._raw_cache.get(index)
            if img is not None:
                self._raw_cache.move_to_end(index)
                return img
        try:
            img = decode_png(self.backend.frame_png(self.sid, index), f"frame {index}", self.sensor)
        except (LookupError, ValueError, OSError):
            return None
        with self._lock:
            self._raw_cache[index] = img
            while len(self._raw_cache) > RAW_CACHE_FRAMES:
                self._raw_cache.popitem(last=False)
        return img

    def show_run(self, rid: int) -> None:
        """Load a run's stored results and show them (keeps the current frame position).

        A live run's image layers come from the live pipeline (`_on_live_result`); the cache is
        made before the results are read so that no frame processed meanwhile is missed.
        Selections can overlap (each runs on its own thread): only the latest one is shown;
        an older one that finishes later changes nothing."""
        with self._lock:
            self._show_gen += 1
            gen = self._show_gen
        run = self.backend.run(rid)
        live = run.get("kind") == "live"
        params = run.get("params") or self.params
        cache = LayerCache(
            self.sensor,
            params,
            frame_png=lambda i: self.backend.frame_png(self.sid, i),
            frame_count=lambda: len(self.times),
            frame_time=lambda i: self.times[i],
            on_progress=self._on_layer_progress,
            live=live,
            busy=self._live_busy,
        )
        with self._lock:
            current = gen == self._show_gen
            if current:
                old, self.layer_cache, self._layer_run_id = self.layer_cache, cache, rid
        if not current:  # a later selection is being shown
            cache.stop()
            return
        if old is not None:
            old.stop()
        results = self.backend.results(rid)
        labels = self.backend.labels(rid)
        label_counts = self._labelled_runs()
        if live:
            first = int(results[0]["index"]) if results else 0
            cache.set_backfill(first, int(results[-1]["index"]) + 1 if results else first)
        with self._lock:
            if gen != self._show_gen:  # a later selection replaced the layers too
                return
            if self.run_id is not None and self.run_id != rid:
                self.prev_run_id = self.run_id
            self.run_id = rid
            self.run = run
            self.views = [self._view(r) for r in results]
            self.results = [_slim(r) for r in results]
            self.labels = labels
            self._label_counts = label_counts
            self.rows = tables.track_rows(results, labels)
            # the Tune controls show the params of the run shown, unless edits of the user are
            # still on their way to a re-run (then they stay; that run is shown when it is done)
            keep_edits = self._edits_pending()
            if not keep_edits:
                self.params = json.loads(json.dumps(params))
            self.times = self.backend.frame_times(self.sid)
        if not keep_edits:
            self._sync_param_controls()
        self._load_metrics(rid, results)
        self._refresh_panels()
        self.request_render()

    def _load_metrics(self, rid: int, results: list[dict[str, Any]] | None = None) -> None:
        try:
            m = dict(self.backend.metrics(rid))
        except (LookupError, ValueError) as exc:
            m = {"error": str(exc)}
        if results is None:
            try:
                results = self.backend.results(rid)
            except (LookupError, ValueError):
                results = []
        m["summary"] = tables.run_summary(results)
        try:
            m["summary"]["fps"] = float(self.backend.run(rid).get("timings", {}).get("fps", float("nan")))
        except (LookupError, ValueError):
            pass
        self.metrics[rid] = m

    def _view(self, result: dict[str, Any]) -> draw.FrameView:
        idx = int(result["index"])
        return view_from_json(result, self.sensor, gt=self._gt_by_frame.get(idx))

    # ------------------------------------------------------------------ events
    def _on_live_result(self, rid: int, frame: Any, result: Any) -> None:
        """Live worker's thread: keep the decoded frame for drawing (no re-read from disk) and
        hand the full result to the layer cache of that run."""
        if self._closed:
            return
        img = getattr(frame, "image", None)
        if isinstance(img, np.ndarray) and img.shape == (self.sensor.height, self.sensor.width):
            with self._lock:
                self._raw_cache[int(frame.index)] = img
                while len(self._raw_cache) > RAW_CACHE_FRAMES:
                    self._raw_cache.popitem(last=False)
        cache = self.layer_cache
        if cache is not None and cache.live and self._layer_run_id == rid:
            cache.feed(result)

    def _on_event(self, ev: Event) -> None:
        """Bus callback (publisher's thread): queue the event for the viewer's event thread."""
        if not self._closed:
            self._events.put(ev)

    def _event_loop(self) -> None:
        lower_thread_priority()
        while not self._closed:
            try:
                ev = self._events.get(timeout=LIVE_TABLES_EVERY_S)
            except queue.Empty:
                if self._live_tables_dirty:
                    try:
                        self._refresh_tables()
                    except Exception:  # noqa: BLE001 - as for events: keep the viewer going
                        log.exception("viewer %s: refreshing the live track list failed", self.sid)
                continue
            try:
                self._handle_event(ev)
            except Exception:  # noqa: BLE001 - one bad event must not stop the viewer
                log.exception("viewer %s: handling %s failed", self.sid, ev.kind)

    def _handle_event(self, ev: Event) -> None:
        if self._closed:
            return
        kind = ev.kind
        if kind == "frame_stored":
            with self._lock:
                idx = int(ev.payload["index"])
                while len(self.times) <= idx:
                    self.times.append(float(ev.payload.get("t", 0.0)))
                self.times[idx] = float(ev.payload.get("t", 0.0))
            if self.layer_cache is not None:
                self.layer_cache.poke()
            self._update_frame_slider()
        elif kind == "frame_processed":
            res = ev.payload.get("result")
            if res is None:
                return
            if ev.run_id is not None and ev.run_id != self.run_id and (self.follow_live or self.run_id is None):
                if ev.run_id not in self._run_kinds:
                    self._run_kinds[ev.run_id] = str(self.backend.run(ev.run_id).get("kind"))
                if self._run_kinds[ev.run_id] == "live":
                    self.show_run(ev.run_id)
                    return
            with self._lock:
                if ev.run_id != self.run_id:
                    return
                idx = int(res["index"])
                if idx == len(self.results):
                    self.results.append(_slim(res))
                    self.views.append(self._view(res))
                elif idx < len(self.results):
                    self.results[idx] = _slim(res)
                    self.views[idx] = self._view(res)
                else:
                    return
                if self.follow_live:
                    self.index = idx
                self._live_tables_dirty = True
                tables_due = time.monotonic() - self._live_tables_at >= LIVE_TABLES_EVERY_S
            if tables_due:  # else the event loop catches up once the stream pauses (<= 1 s)
                self._refresh_tables()
            self._update_frame_slider()
            if self.follow_live:
                cache = self.layer_cache
                fed = cache is not None and cache.live and cache.error is None
                # with fed layers, the layer cache asks for the redraw once the frame's layers
                # are in; this is the fallback if they are late
                self.request_render(LIVE_LAYER_WAIT_S if fed else 0.0)
        elif kind in ("run_progress", "run_started") and ev.run_id == self.pending_run_id:
            done = int(ev.payload.get("done", 0))
            known = int(ev.payload.get("total", 0))
            total = max(1, known)
            self.gui_progress.value = 100.0 * done / total  # type: ignore[misc]
            self.gui_run_status.content = (
                f"Re-running (run {ev.run_id}): {done}/{known} frames" if known > 0
                else f"Re-running (run {ev.run_id}): starting"  # run_started has no total
            )
        elif kind in ("run_done", "run_cancelled", "run_failed") and ev.run_id is not None and ev.run_id == self.run_id and ev.run_id != self.pending_run_id:
            self._refresh_tables()  # the run shown (a live one) ended: its final tracks
        elif kind == "run_done":
            if ev.run_id == self.pending_run_id:
                self.pending_run_id = None
                self.gui_progress.value = 100.0  # type: ignore[misc]
                self.gui_run_status.content = f"Run {ev.run_id} done."
                self.show_run(int(ev.run_id or 0))
            self._refresh_run_dropdown()
        elif kind in ("run_failed", "run_cancelled"):
            if ev.run_id == self.pending_run_id:
                self.pending_run_id = None
                err = ev.payload.get("error", kind)
                self.gui_run_status.content = f"Run {ev.run_id}: {kind.replace('run_', '')} {err if kind == 'run_failed' else ''}"
        elif kind == "run_created":
            self._refresh_run_dropdown()
        elif kind == "label_changed" and ev.run_id != self.run_id:
            self._label_counts = self._labelled_runs()  # another run's labels: for the note
            self._refresh_label_panel()
        elif kind == "label_changed" and ev.run_id == self.run_id:
            tid = int(ev.payload["track_id"])
            lab = ev.payload.get("label")
            with self._lock:
                if lab is None:
                    self.labels.pop(tid, None)
                else:
                    self.labels[tid] = str(lab)
            self._refresh_tables()
            self.request_render()

    def _refresh_tables(self) -> None:
        """Track list, Label and Metrics panels of the run shown from the results and labels it
        has now (after a label change; a live run's results grow with every streamed frame)."""
        rid = self.run_id
        with self._lock:
            self._live_tables_at = time.monotonic()
            self._live_tables_dirty = False
            results = list(self.results)
            self.rows = tables.track_rows(results, self.labels)
        if rid is not None:
            self._load_metrics(rid, results)
        self._refresh_panels()

    def _on_layer_progress(self, done: int, total: int) -> None:
        if self._closed:
            return
        if done % 20 == 0 or done == total:
            self.gui_layer_status.content = f"Image layers: {done}/{total} frames"
        if done == total or done % 100 == 0 or done - 1 == self.index:
            self.request_render()

    # ------------------------------------------------------------------ rendering
    def _live_busy(self) -> bool:
        try:
            busy = self.backend.live_backlog() > 0
        except Exception:  # noqa: BLE001 - never let this stop the drawing; but say why
            if not self._backlog_failed:  # once (this is asked several times a second), with the traceback
                log.exception("viewer %s: reading the live backlog failed; drawing without waiting", self.sid)
            self._backlog_failed = True
            return False
        self._backlog_failed = False
        return busy

    def request_render(self, within_s: float = 0.0) -> None:
        """Ask for a redraw of the current state within ``within_s`` seconds (requests
        coalesce; at most one redraw per `MIN_RENDER_INTERVAL_S`)."""
        due = time.monotonic() + within_s
        with self._render_cv:
            if self._render_due is None or due < self._render_due:
                self._render_due = due
                self._render_cv.notify()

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
        with self._lock:
            index = self.index
            pos = self._position(index)
            views = self.views
            frame = views[pos] if pos is not None else None
            labels = dict(self.labels)
            selected = self.selected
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
        )
        self.scene.update(sd, image)
        n = len(frame.tracks)
        self.gui_frame_info.content = frame_info_text(index, len(self.times), t, len(frame.detections), n)

    def _position(self, index: int) -> int | None:
        """Position in ``self.views`` of frame ``index`` (results are in index order)."""
        views = self.views
        if 0 <= index < len(views) and views[index].index == index:
            return index
        for i, v in enumerate(views):
            if v.index == index:
                return i
        return None

    # ------------------------------------------------------------------ playback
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

    def _suppress_set(self, handle: Any, value: Any) -> None:
        self._suppress = True
        try:
            handle.value = value
        finally:
            self._suppress = False

    def _update_frame_slider(self) -> None:
        n = max(1, len(self.times))
        if self.gui_slider.max != n - 1:
            self.gui_slider.max = n - 1
        if self.follow_live and self.run.get("kind") == "live":
            self._suppress_set(self.gui_slider, min(self.index, n - 1))

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        n = max(1, len(self.times))
        tabs = gui.add_tab_group()

        # ---- View tab
        with tabs.add_tab("View", viser.Icon.EYE):
            self.gui_frame_info = gui.add_markdown("Loading…")
            self.gui_play = gui.add_button_group("Playback", ("Play", "Pause", "◀ Step", "Step ▶"))
            self.gui_slider = gui.add_slider("Frame", min=0, max=n - 1, step=1, initial_value=0)
            self.gui_speed = gui.add_dropdown("Speed", SPEEDS, initial_value="1x")
            self.gui_loop = gui.add_checkbox("Loop", initial_value=True)
            self.gui_follow = gui.add_checkbox("Follow live stream", initial_value=True)
            self.gui_run = gui.add_dropdown("Run shown", (NONE_OPT,), initial_value=NONE_OPT)
            with gui.add_folder("Layers"):
                self.gui_layers: dict[str, viser.GuiCheckboxHandle] = {}
                for key in draw.ALL_LAYERS:
                    self.gui_layers[key] = gui.add_checkbox(draw.LAYER_TITLES[key], initial_value=key in draw.DEFAULT_ON)
                self.gui_trail = gui.add_slider("Trail length (s)", min=0.5, max=20.0, step=0.5, initial_value=3.0)
            gui.add_markdown(LEGEND)

        @self.gui_play.on_click
        def _(ev: viser.GuiEvent) -> None:
            v = self.gui_play.value
            if v == "Play":
                self.playing = True
            elif v == "Pause":
                self.playing = False
            elif v.startswith("◀"):
                self.playing = False
                self.set_index(self.index - 1)
            else:
                self.playing = False
                self.set_index(self.index + 1)

        @self.gui_slider.on_update
        def _(ev: viser.GuiEvent) -> None:
            if self._suppress or ev.client is None:
                return
            self.set_index(int(self.gui_slider.value), from_slider=True)

        @self.gui_speed.on_update
        def _(ev: viser.GuiEvent) -> None:
            self.speed = float(self.gui_speed.value.rstrip("x"))

        @self.gui_loop.on_update
        def _(ev: viser.GuiEvent) -> None:
            self.loop = bool(self.gui_loop.value)

        @self.gui_follow.on_update
        def _(ev: viser.GuiEvent) -> None:
            self.follow_live = bool(self.gui_follow.value)

        @self.gui_run.on_update
        def _(ev: viser.GuiEvent) -> None:
            if self._suppress or ev.client is None or self.gui_run.value == NONE_OPT:
                return
            rid = int(self.gui_run.value.split()[1])
            threading.Thread(target=self.show_run, args=(rid,), daemon=True).start()

        for cb in self.gui_layers.values():
            cb.on_update(self._on_layer_toggle_event)

        @self.gui_trail.on_update
        def _(ev: viser.GuiEvent) -> None:
            self.trail_seconds = float(self.gui_trail.value)
            self.request_render()

        # ---- Tune tab
        with tabs.add_tab("Tune", viser.Icon.ADJUSTMENTS):
            self.gui_run_status = gui.add_markdown("Change a parameter to re-run the session.")
            self.gui_progress = gui.add_progress_bar(0.0, animated=False)
            self.gui_auto = gui.add_checkbox("Re-run on change", initial_value=True)
            rerun = gui.add_button("Re-run now", icon=viser.Icon.PLAYER_PLAY)
            reset = gui.add_button("Reset to defaults", icon=viser.Icon.REFRESH)
            self.gui_params: dict[str, tuple[params_ui.ParamSpec, Any]] = {}
            for group, specs in params_ui.groups(params_ui.param_specs()).items():
                with gui.add_folder(group, expand_by_default=group in ("detect.pats",)):
                    for spec in specs:
                        if spec.key in SERVER_PATH_PARAMS:
                            continue
                        self.gui_params[spec.key] = (spec, self._add_param_control(gui, spec))
            with gui.add_folder("Presets"):
                self.gui_preset_name = gui.add_text("Preset name", initial_value="my-preset")
                save_preset = gui.add_button("Save preset")
                self.gui_preset_list = gui.add_dropdown("Saved presets", (NONE_OPT,), initial_value=NONE_OPT)
                load_preset = gui.add_button("Load preset")
            with gui.add_folder("Site exclusion mask"):
                gui.add_markdown("Derived from the noise map: pixels active in more than the threshold share of frames.")
                self.gui_excl = gui.add_slider("Activity threshold", min=0.05, max=1.0, step=0.01, initial_value=0.5)
                self.gui_excl_preview = gui.add_checkbox("Preview mask", initial_value=False)
                save_mask = gui.add_button("Save mask with session params")
                self.gui_mask_status = gui.add_markdown("")
            with gui.add_folder("Last two runs"):
                self.gui_compare = gui.add_markdown("_No runs yet._")

        @rerun.on_click
        def _(ev: viser.GuiEvent) -> None:
            self.start_rerun()

        @reset.on_click
        def _(ev: viser.GuiEvent) -> None:
            self.set_params(self.backend.default_params(), rerun=True, name="defaults")

        @save_preset.on_click
        def _(ev: viser.GuiEvent) -> None:
            name = self.gui_preset_name.value.strip()
            if name:
                self.backend.save_preset(name, self.params)
                self._refresh_presets(select=name)

        @load_preset.on_click
        def _(ev: viser.GuiEvent) -> None:
            name = self.gui_preset_list.value
            if name != NONE_OPT:
                self.set_params(self.backend.preset(name), rerun=True, name=f"preset {name}")

        @self.gui_excl.on_update
        def _(ev: viser.GuiEvent) -> None:
            self.exclusion_threshold = float(self.gui_excl.value)
            self._update_mask_status()
            if "exclusion" in self.scene.visible:
                self.request_render()

        @self.gui_excl_preview.on_update
        def _(ev: viser.GuiEvent) -> None:
            self._suppress_set(self.gui_layers["exclusion"], bool(self.gui_excl_preview.value))
            self._on_layer_toggle()

        @save_mask.on_click
        def _(ev: viser.GuiEvent) -> None:
            self.save_exclusion_mask()

        # ---- Label tab
        with tabs.add_tab("Label", viser.Icon.TAG):
            self.gui_label_run = gui.add_markdown("")
            self.gui_show_labelled = gui.add_button("Show the run with labels", icon=viser.Icon.TAG, visible=False)
            self.gui_counts = gui.add_markdown("")
            self.gui_track = gui.add_dropdown("Track", (NONE_OPT,), initial_value=NONE_OPT)
            self.gui_unlabelled = gui.add_checkbox("Only unlabelled", initial_value=False)
            self.gui_track_info = gui.add_markdown("_Select a track (click it in the map or pick it here)._")
            self.gui_label_buttons = gui.add_button_group("Mark as", tables.LABELS)
            clear = gui.add_button("Clear label")
            nxt = gui.add_button("Next unlabelled ▶")
            goto = gui.add_button("Jump to its first frame")
            self.gui_export = gui.add_markdown("")
            with gui.add_folder("All tracks", expand_by_default=True):
                self.gui_track_table = gui.add_markdown("")

        @self.gui_show_labelled.on_click
        def _(ev: viser.GuiEvent) -> None:
            rid = self._labelled_elsewhere()
            if rid is not None:
                threading.Thread(target=self.show_run, args=(rid,), daemon=True).start()

        @self.gui_track.on_update
        def _(ev: viser.GuiEvent) -> None:
            if self._suppress or ev.client is None:
                return
            v = self.gui_track.value
            self.select_track(None if v == NONE_OPT else int(v))

        @self.gui_unlabelled.on_update
        def _(ev: viser.GuiEvent) -> None:
            self._refresh_track_dropdown()

        @self.gui_label_buttons.on_click
        def _(ev: viser.GuiEvent) -> None:
            if self.selected is not None:
                self.set_label(self.selected, self.gui_label_buttons.value)

        @clear.on_click
        def _(ev: viser.GuiEvent) -> None:
            if self.selected is not None:
                self.set_label(self.selected, None)

        @nxt.on_click
        def _(ev: viser.GuiEvent) -> None:
            nid = tables.next_unlabelled(self.rows, self.selected)
            if nid is not None:
                self.select_track(nid, jump=True)

        @goto.on_click
        def _(ev: viser.GuiEvent) -> None:
            if self.selected is not None:
                self.select_track(self.selected, jump=True)

        # ---- Metrics tab
        with tabs.add_tab("Metrics", viser.Icon.CHART_LINE):
            x0 = np.zeros(2)
            self.gui_counts_plot = gui.add_uplot(
                (x0, x0, x0),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="detections", stroke="#ffffff", width=1),
                    viser.uplot.Series(label="tracks", stroke="#ff9f1c", width=2),
                ),
                title="Per-frame counts",
                scales={"x": {"time": False}},
                aspect=2.0,
            )
            self.gui_err_plot = gui.add_uplot(
                (x0, x0),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="+1 s error (m)", stroke="#ff00ff", width=2, spanGaps=False),
                ),
                title="Prediction error over time (+1 s, m)",
                scales={"x": {"time": False}},
                aspect=2.0,
            )
            self.gui_metrics = gui.add_markdown("")

        # ---- Demo tab
        with tabs.add_tab("Demo", viser.Icon.PRESENTATION):
            self.gui_presenter = gui.add_checkbox("Presenter mode", initial_value=False)
            gui.add_markdown("Clean layers, autoplay loop and large labels for an audience.")
            export = gui.add_button("Export standalone HTML replay", icon=viser.Icon.DOWNLOAD)
            self.gui_export_status = gui.add_markdown("")
            gui.add_markdown(
                f"Or download it directly: [replay.html](/viser/s/{self.sid}/replay.html) "
                "(plays offline in any browser)."
            )
            self.gui_layer_status = gui.add_markdown("")

        @self.gui_presenter.on_update
        def _(ev: viser.GuiEvent) -> None:
            self.set_presenter(bool(self.gui_presenter.value))

        @export.on_click
        def _(ev: viser.GuiEvent) -> None:
            if ev.client is None:
                return
            from app.viz.replay import replay_html

            self.gui_export_status.content = f"Building the replay of {len(self.times)} frames ..."
            html = replay_html(self, 0, None, 300)
            ev.client.send_file_download(f"echotrack-session-{self.sid}-replay.html", html.encode("utf-8"))
            # viser 1.1.1 offers the file as a link in a notification (no automatic download)
            self.gui_export_status.content = (
                f"Replay ready ({len(html) / 1e6:.1f} MB): click the file link in the notification "
                "to save it."
            )

        self._refresh_presets()
        self._refresh_run_dropdown()

    def _add_param_control(self, gui: viser.GuiApi, spec: params_ui.ParamSpec) -> Any:
        value = params_ui.get_path(self.params, spec.path) if self._has_path(spec.path) else spec.default
        hint = spec.description or None
        h: Any
        if spec.kind in ("int", "float"):
            assert spec.lo is not None and spec.hi is not None and spec.step is not None
            h = gui.add_slider(spec.name, min=spec.lo, max=spec.hi, step=spec.step, initial_value=float(value), hint=hint)
        elif spec.kind == "bool":
            h = gui.add_checkbox(spec.name, initial_value=bool(value), hint=hint)
        elif spec.kind == "choice":
            h = gui.add_dropdown(spec.name, spec.choices, initial_value=str(value), hint=hint)
        else:
            h = gui.add_text(spec.name, initial_value="" if value is None else str(value), hint=hint)

        def on_change(ev: viser.GuiEvent, spec: params_ui.ParamSpec = spec, h: Any = h) -> None:
            # only a user's change (viser calls this synchronously with client=None when the
            # server assigns the value: showing a run's params never re-runs)
            if self._suppress or ev.client is None:
                return
            self.params = params_ui.set_path(self.params, spec.path, params_ui.coerce(spec, h.value))
            if self.gui_auto.value:
                self._schedule_rerun()

        h.on_update(on_change)
        return h

    def _has_path(self, path: tuple[str, ...]) -> bool:
        try:
            params_ui.get_path(self.params, path)
            return True
        except (KeyError, TypeError):
            return False

    # ------------------------------------------------------------------ actions
    def _on_layer_toggle_event(self, ev: viser.GuiEvent) -> None:
        if not self._suppress:
            self._on_layer_toggle()

    def _on_layer_toggle(self) -> None:
        vis = {k for k, cb in self.gui_layers.items() if cb.value}
        self.scene.set_visible(vis)
        self.request_render()

    def _on_scene_click(self, origin: tuple[float, float, float], direction: tuple[float, float, float]) -> None:
        with self._lock:
            pos = self._position(self.index)
            tracks = self.views[pos].tracks if pos is not None else ()
        tid = draw.pick_track(origin, direction, tracks)
        if tid is not None:
            self.select_track(tid)

    def select_track(self, tid: int | None, jump: bool = False) -> None:
        self.selected = tid
        if jump and tid is not None:
            row = next((r for r in self.rows if r.id == tid), None)
            if row is not None:
                self.playing = False
                self.set_index(row.first_frame)
        self._refresh_label_panel()
        self.request_render()

    def set_label(self, tid: int, label: str | None) -> None:
        """Save a label through the backend at once (the bus event refreshes every viewer)."""
        if self.run_id is None:
            return
        self.backend.set_label(self.run_id, tid, label)
        with self._lock:
            if label is None:
                self.labels.pop(tid, None)
            else:
                self.labels[tid] = label
            self.rows = tables.track_rows(self.results, self.labels)
        self._refresh_label_panel()
        self.request_render()

    @staticmethod
    def _control_value(spec: params_ui.ParamSpec, value: Any) -> Any:
        """A params value as its control holds it."""
        if spec.kind == "text":
            return "" if value is None else str(value)
        if spec.kind in ("int", "float"):
            return float(value)
        if spec.kind == "bool":
            return bool(value)
        return str(value)

    def _sync_param_controls(self) -> None:
        """Show ``self.params`` in the Tune controls (a field the params lack shows its default).
        Server-side assignments: the controls' callbacks ignore them, so nothing re-runs."""
        for spec, h in self.gui_params.values():
            value = params_ui.get_path(self.params, spec.path) if self._has_path(spec.path) else spec.default
            h.value = self._control_value(spec, value)

    def _edits_pending(self) -> bool:
        """A change of the user waits for its re-run (the 0.6 s timer) or its re-run is running."""
        timer = self._param_timer
        return (timer is not None and timer.is_alive()) or self.pending_run_id is not None

    def set_params(self, params: dict[str, Any], rerun: bool, name: str = "dashboard") -> None:
        """Show these params in the controls; with ``rerun``, start a run named ``name``."""
        self.params = json.loads(json.dumps(params))
        self._sync_param_controls()
        if rerun:
            self.start_rerun(name)

    def _schedule_rerun(self) -> None:
        if self._param_timer is not None:
            self._param_timer.cancel()
        self._param_timer = threading.Timer(0.6, self.start_rerun)
        self._param_timer.daemon = True
        self._param_timer.start()

    def start_rerun(self, name: str = "dashboard") -> None:
        """Start a background re-run of the session with the current params, named ``name``
        (the preset it came from, "defaults", or "dashboard" for tuned controls)."""
        try:
            if self.pending_run_id is not None:
                self.backend.cancel_run(self.pending_run_id)
            run = self.backend.start_run(self.sid, self.params, name=name)
        except (ValueError, LookupError) as exc:
            self.gui_run_status.content = f"**Invalid parameters:** {exc}"
            return
        self.pending_run_id = int(run["id"])
        self.gui_progress.value = 0.0  # type: ignore[misc]
        self.gui_run_status.content = f"Re-running (run {run['id']})…"
        if run.get("status") == "done":
            self.pending_run_id = None
            threading.Thread(target=self.show_run, args=(int(run["id"]),), daemon=True).start()

    def save_exclusion_mask(self) -> None:
        """Derive the site mask from the noise map, save it (as polygons in metres, the form the
        API accepts) with the session's params, and re-run with it."""
        noise = self.layer_cache.noise_map() if self.layer_cache is not None else None
        if noise is None:
            self.gui_mask_status.content = "No noise map yet (image layers still computing)."
            return
        mask = draw.exclusion_mask(noise, self.exclusion_threshold)
        polys = draw.mask_polygons(mask, self.sensor)
        params = params_ui.set_path(self.params, ("detect", "exclusion", "polygons_m"), [[list(p) for p in poly] for poly in polys])
        params = params_ui.set_path(params, ("detect", "exclusion", "mask_path"), None)
        try:
            self.backend.set_session_params(self.sid, params)
        except (ValueError, LookupError) as exc:
            self.gui_mask_status.content = f"**Could not save:** {exc}"
            return
        self.gui_mask_status.content = (
            f"Saved {len(polys)} polygon(s) covering {int(mask.sum())} px (threshold "
            f"{self.exclusion_threshold:.2f}) with the session's params; re-running."
        )
        self.set_params(params, rerun=True)

    def _update_mask_status(self) -> None:
        noise = self.layer_cache.noise_map() if self.layer_cache is not None else None
        if noise is not None:
            n = int(draw.exclusion_mask(noise, self.exclusion_threshold).sum())
            self.gui_mask_status.content = f"{n} px ({100 * n / noise.size:.1f} %) above the threshold."

    def set_presenter(self, on: bool) -> None:
        """Presenter layers, large labels and autoplay with loop; turning it off restores the
        layers and the playing / loop state from before."""
        if on and not self.presenter:
            shown = frozenset(k for k, cb in self.gui_layers.items() if cb.value)
            self._before_presenter = (self.playing, self.loop, shown)
        before = self._before_presenter
        self.presenter = on
        vis = draw.PRESENTER_ON if on else (before[2] if before is not None else draw.DEFAULT_ON)
        self._suppress = True
        try:
            for k, cb in self.gui_layers.items():
                cb.value = k in vis  # type: ignore[misc]
        finally:
            self._suppress = False
        self.scene.set_font_scale(2.0 if on else 1.0)
        self.scene.set_visible(vis)
        if on:
            self.loop = True
            self.playing = True
            self._suppress_set(self.gui_loop, True)
        elif before is not None:
            self.playing, self.loop = before[0], before[1]
            self._before_presenter = None
            self._suppress_set(self.gui_loop, self.loop)
        self.request_render()

    # ------------------------------------------------------------------ panels
    def _refresh_panels(self) -> None:
        self._refresh_run_dropdown()
        self._refresh_label_panel()
        self._refresh_plots()
        self._refresh_metrics()
        self._update_frame_slider()

    def _refresh_run_dropdown(self) -> None:
        try:
            runs = self.backend.runs(self.sid)
        except LookupError:
            return
        opts = tuple(f"run {r['id']} · {r.get('status', '')}" + (f" · {r['name']}" if r.get("name") else "") for r in runs) or (NONE_OPT,)
        cur = next((o for o in opts if self.run_id is not None and o.startswith(f"run {self.run_id} ")), opts[0])
        self._suppress = True
        try:
            self.gui_run.options = opts
            self.gui_run.value = cur  # type: ignore[misc]
        finally:
            self._suppress = False

    def _refresh_presets(self, select: str | None = None) -> None:
        names = tuple(self.backend.presets()) or (NONE_OPT,)
        self.gui_preset_list.options = names
        if select is not None and select in names:
            self.gui_preset_list.value = select  # type: ignore[misc]

    def _refresh_track_dropdown(self) -> None:
        rows = self.rows
        if self.gui_unlabelled.value:
            rows = [r for r in rows if r.label is None]
        opts = (NONE_OPT,) + tuple(str(r.id) for r in rows)
        if self.selected is not None and str(self.selected) not in opts:
            opts = opts + (str(self.selected),)
        self._suppress = True
        try:
            self.gui_track.options = opts
            self.gui_track.value = str(self.selected) if self.selected is not None else NONE_OPT  # type: ignore[misc]
        finally:
            self._suppress = False

    def _refresh_label_panel(self) -> None:
        rows = self.rows
        self._refresh_track_dropdown()
        sel = next((r for r in rows if r.id == self.selected), None)
        if sel is None:
            self.gui_track_info.content = "_Select a track (click it in the map or pick it here)._"
        else:
            self.gui_track_info.content = (
                f"**ID {sel.id}** · label: **{sel.label or 'unlabelled'}** · {sel.n_points} frames "
                f"({sel.duration_s:.1f} s) · mean {sel.mean_speed:.2f} m/s · path {sel.path_m:.1f} m  \n"
                f"Suggested: _{sel.suggestion}_ ({sel.reason}); not applied until you click."
            )
        counts = tables.label_counts(rows)
        share = tables.noise_share(counts)
        pm = self._pedestrian_prediction_metrics()
        self.gui_counts.content = (
            f"{counts['total']} tracks · {counts['pedestrian']} pedestrian · {counts['noise']} noise · "
            f"{counts['unsure']} unsure · {counts['unlabelled']} unlabelled  \n"
            f"Noise-ID share: **{tables.fmt(share * 100 if share is not None else None, 1)} %**"
            + (f"  \n+1 s RMSE / hit rate (pedestrians): {pm}" if pm else "")
        )
        self.gui_track_table.content = tables.track_table_md(rows, self.selected)
        self._refresh_label_run(counts["pedestrian"])

    def _labelled_runs(self) -> dict[int, int]:
        """Tracks labelled in each run of the session that has labels (run id -> count)."""
        try:
            return self.backend.labelled_runs(self.sid)
        except LookupError:  # session deleted meanwhile
            return {}

    def _labelled_elsewhere(self) -> int | None:
        """The run to offer when the run shown has no labels: the run shown before it if that
        one has labels, else the newest run with labels."""
        counts = {k: v for k, v in self._label_counts.items() if k != self.run_id}
        if self.labels or not counts:
            return None
        if self.prev_run_id in counts:
            return self.prev_run_id
        return max(counts)

    def _refresh_label_run(self, pedestrians: int) -> None:
        """Which run the labels and the export belong to; a way back to a run with labels."""
        rid = self.run_id
        if rid is None:
            self.gui_label_run.content = (
                "_No run shown yet: labels belong to a run. Make one in the Tune tab (*Re-run now*, "
                "or *Load preset* `tracking_tuned`)._"
            )
            self.gui_show_labelled.visible = False
            return
        name = self.run.get("name")
        head = f"**Labels of run {rid}**" + (f" ({name})" if name else "") + f": {len(self.labels)} tracks labelled."
        other = self._labelled_elsewhere()
        if other is None:
            self.gui_label_run.content = head + " Labels belong to one run: a re-run has new track IDs and starts unlabelled."
            self.gui_show_labelled.visible = False
        else:
            n = self._label_counts.get(other, 0)
            self.gui_label_run.content = (
                f"{head}  \n**Run {other} has {n} labelled track{'s' if n != 1 else ''}**: labels belong to one "
                "run (track IDs differ between runs), so they are not carried over to this one."
            )
            self.gui_show_labelled.label = f"Show run {other} (its {n} label{'s' if n != 1 else ''})"
            self.gui_show_labelled.visible = True
        note = "" if pedestrians else " (no pedestrian labels in this run yet: the dataset CSV has only its header)"
        self.gui_export.content = (
            f"[Export labelled dataset of run {rid} (CSV)](/api/runs/{rid}/export.csv) · "
            f"[tracks.csv](/api/runs/{rid}/tracks.csv){note}"
        )

    def _pedestrian_prediction_metrics(self) -> str:
        """+1 s RMSE / hit rate on pedestrian-labelled tracks: the backend's scores (this run and
        the cv / kalman baselines) when present, else the per-frame estimate from the results."""
        ped = {tid for tid, lab in self.labels.items() if lab == "pedestrian"}
        if not ped:
            return ""
        m = self.metrics.get(self.run_id or -1, {})
        pred = m.get("prediction") if isinstance(m, dict) else None
        if isinstance(pred, dict) and pred.get("online"):
            parts = []
            for name in ("online", "cv", "kalman"):
                p = pred.get(name) or {}
                if p.get("rmse_m") is not None:
                    hr = p.get("hit_rate")
                    parts.append(
                        f"{'this run' if name == 'online' else name} **{p['rmse_m']:.3f} m** / "
                        f"{tables.fmt(hr * 100 if isinstance(hr, float) else None, 0)} %"
                    )
            if parts:
                return " · ".join(parts)
        _, err = tables.prediction_errors(self.results, only_ids=ped)
        good = err[~np.isnan(err)]
        return f"≈ **{float(np.sqrt(np.mean(good**2))):.3f} m** ({len(good)} frames)" if len(good) else ""

    def _refresh_plots(self) -> None:
        res = self.results
        if len(res) < 2:
            return
        t, d, k = tables.frame_series(res)
        self.gui_counts_plot.data = (t, d, k)
        te, err = tables.prediction_errors(res)
        ok = ~np.isnan(err)
        if ok.sum() >= 2:
            self.gui_err_plot.data = (te[ok], err[ok])

    def _refresh_metrics(self) -> None:
        rid, prev = self.run_id, self.prev_run_id
        if rid is None:
            return
        cur = self.metrics.get(rid)
        self.gui_metrics.content = f"#### Run {rid} metrics\n" + tables.metrics_md(cur)
        if prev is None:
            try:
                runs = [r for r in self.backend.runs(self.sid) if r["id"] != rid and r.get("status") == "done"]
            except LookupError:
                runs = []
            if runs:
                prev = int(runs[-1]["id"])
        if prev is not None and prev not in self.metrics:
            self._load_metrics(prev)
        self.gui_compare.content = tables.compare_md(
            self.metrics.get(prev) if prev is not None else None, cur, f"run {prev}" if prev else "—", f"run {rid}"
        )

    # ------------------------------------------------------------------ life cycle
    def close(self) -> None:
        self._closed = True
        self._closing.set()
        self.playing = False
        self._sub.close()
        self._unsub_live()
        if self.layer_cache is not None:
            self.layer_cache.stop(join_timeout_s=5.0)
        with self._render_cv:
            self._render_cv.notify_all()
        self._render_thread.join(timeout=5.0)  # let a frame being drawn finish first
        with viser_quiet():
            self.server.stop()
