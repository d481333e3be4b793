"""Run handling: showing a run (results, views, layer cache, metrics) and following the bus's
events about the session (new runs, progress, live frames, labels).
"""

from __future__ import annotations

import json
import logging
import queue
import time

from app.events import Event
from app.viz import tables
from app.viz.layers import lower_thread_priority
from app.viz.viewer.base import (
    LIVE_LAYER_WAIT_S,
    LIVE_TABLES_EVERY_S,
    _slim,
)
from app.viz.viewer.panels import PanelsMixin

log = logging.getLogger("app.viz.viewer")

class RunsMixin(PanelsMixin):
    """Which run is shown, and keeping it current."""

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
        cache, made = self.session.acquire_layers(rid, params, live, self._on_layer_progress)
        with self._lock:
            current = gen == self._show_gen
            if current:
                old, self.layer_cache, self._layer_run_id = self._layer_run_id, cache, rid
        if not current:  # a later selection is being shown
            self.session.release_layers(rid, self._on_layer_progress)
            return
        if old is not None and old != rid:
            self.session.release_layers(old, self._on_layer_progress)
        elif old == rid:  # shown again: one acquisition is enough
            self.session.release_layers(rid, self._on_layer_progress)
        results = self.backend.results(rid)
        labels = self.backend.labels(rid)
        label_counts = self._labelled_runs()
        if live and made:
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
        self._load_carried()
        self._load_metrics(rid, results)
        self._refresh_panels()
        self.request_render()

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
            if kind == "run_done" and self.run.get("kind") != "live":
                # a batch run shown while it ran (e.g. an upload's default run, opened at once):
                # its results were read part-way, load them all
                self.show_run(int(ev.run_id))
                self._refresh_run_dropdown()
            else:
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
        elif kind.startswith("autotune_"):
            self._on_autotune_event(kind, dict(ev.payload))
        elif kind == "labels_carried" and ev.run_id == self.run_id:
            self._load_carried()
            self._refresh_label_panel()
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
            if tid in self.carried:
                self._load_carried()  # accepted or changed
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
