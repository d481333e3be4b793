"""User actions: selecting and labelling tracks, layer toggles, scene clicks, params edits and
re-runs, the exclusion mask, presenter mode.
"""

from __future__ import annotations

import json
import threading
from typing import Any

import viser
import viser.uplot

from app.viz import draw, params_ui, tables
from app.viz.viewer.runs import RunsMixin


class ActionsMixin(RunsMixin):
    """What the GUI controls do."""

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

    def accept_carried(self, track_ids: list[int] | None) -> None:
        """Take carried labels (these tracks', or every waiting one) through the backend."""
        if self.run_id is None:
            return
        self.backend.accept_suggestions(self.run_id, track_ids)
        with self._lock:
            for tid, c in self.carried.items():
                if c.get("status") == "carried" and (track_ids is None or tid in track_ids):
                    self.labels[tid] = str(c["label"])
            self.rows = tables.track_rows(self.results, self.labels)
        self._load_carried()
        self._refresh_label_panel()
        self.request_render()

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
