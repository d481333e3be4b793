"""The GUI panels' contents: run / preset / track dropdowns, the Label panel (counts, which
run holds the labels), the plots and the Metrics panel.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.viz import tables
from app.viz.viewer.base import (
    NONE_OPT,
)
from app.viz.viewer.playback import PlaybackMixin

#: the Metrics tab's charts (their titles name them to the page's marker / seek script)
COUNTS_TITLE = "Per-frame counts"
ERROR_TITLE = "Prediction error over time (+1 s, m)"


class PanelsMixin(PlaybackMixin):
    """Refreshing the panels from the shown run."""

    #: track id -> the label carried to it from an earlier run (backend suggestion rows)
    carried: dict[int, dict[str, Any]] = {}

    def _load_carried(self) -> None:
        rid = self.run_id
        try:
            rows = self.backend.suggestions(rid) if rid is not None else []
        except (LookupError, ValueError, AttributeError):
            rows = []
        self.carried = {int(r["track_id"]): r for r in rows}

    #: chart title -> its x range (t, s), for the current-frame marker and click-to-seek
    plot_ranges: dict[str, tuple[float, float]] = {}

    def _push_plot_ranges(self) -> None:
        """Hook: the camera part sends the ranges to the browser."""

    def _refresh_ab_metrics(self) -> None:
        """Metrics tab: run A (shown) and run B (compared) side by side, when comparing."""
        b = self.compare_run_id
        if b is None or self.run_id is None:
            self.gui_ab_metrics.content = ""
            return
        self.gui_ab_metrics.content = f"#### Compare: A = run {self.run_id}, B = run {b}\n" + tables.compare_md(
            self.metrics.get(self.run_id), self.metrics.get(b), f"A: run {self.run_id}", f"B: run {b}"
        )

    def set_compare(self, rid: int | None) -> None:
        """Overlay run ``rid`` (B) on the run shown (A) at the same frame; None ends it."""
        if rid is None or rid == self.run_id:
            with self._lock:
                self.compare_run_id, self.compare_views = None, []
        else:
            results = self.backend.results(rid)
            views = [self._view(r) for r in results]
            if rid not in self.metrics:
                self._load_metrics(rid, results)
            with self._lock:
                self.compare_run_id, self.compare_views = rid, views
        self._refresh_run_dropdown()
        self._refresh_ab_metrics()
        self.request_render()

    def save_preset(self, name: str) -> None:
        """Save the params shown in Tune as preset ``name`` and say so (or why not)."""
        name = name.strip()
        if not name:
            self.gui_preset_status.content = "**Not saved:** give the preset a name."
            return
        try:
            self.backend.save_preset(name, self.params)
        except (ValueError, LookupError) as exc:
            self.gui_preset_status.content = f"**Not saved:** {exc}"
            return
        self._refresh_presets(select=name)
        src = f"run {self.run_id}'s" if self.run_id is not None and not self._edits_pending() else "the edited"
        self.gui_preset_status.content = f"✓ Saved preset **{name}** ({src} params as shown in Tune)."

    def seek_plot(self, title: str, fraction: float) -> int:
        """A click on chart ``title`` at ``fraction`` (0-1) of its width: show the frame nearest
        to that time (playback pauses). Returns the frame index."""
        rng = self.plot_ranges.get(title)
        if rng is None:
            raise ValueError(f"plot {title!r}: expected one of {sorted(self.plot_ranges)}")
        if not 0.0 <= fraction <= 1.0:
            raise ValueError(f"fraction={fraction}: expected 0 <= fraction <= 1")
        t = rng[0] + fraction * (rng[1] - rng[0])
        times = np.asarray(self.times, np.float64)
        if not len(times):
            raise ValueError("the session has no frames")
        index = int(np.argmin(np.abs(times - t)))
        self.playing = False
        self.set_index(index)
        return index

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
        b_opts = (NONE_OPT,) + tuple(o for o in opts if o != NONE_OPT)
        b_cur = next((o for o in b_opts if self.compare_run_id is not None and o.startswith(f"run {self.compare_run_id} ")), NONE_OPT)
        self._suppress = True
        try:
            self.gui_run.options = opts
            self.gui_run.value = cur  # type: ignore[misc]
            self.gui_compare_run.options = b_opts
            self.gui_compare_run.value = b_cur  # type: ignore[misc]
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
        buttons = tables.label_buttons(sel.label if sel is not None else None)
        if tuple(self.gui_label_buttons.options) != buttons:
            self.gui_label_buttons.options = buttons
        if sel is None:
            self.gui_track_info.content = "_Select a track (click it in the map or pick it here)._"
        else:
            carried = self.carried.get(sel.id)
            note = ""
            if carried is not None and carried.get("status") == "carried":
                note = (
                    f"  \n**Carried: {carried['label']}** (from run {carried['source_run_id']} track "
                    f"{carried['source_track_id']}, {100 * float(carried.get('overlap', 0)):.0f} % of its rows): "
                    "*Accept carried label* takes it, *Mark as* changes it."
                )
            self.gui_track_info.content = (
                f"**ID {sel.id}** · label: **{sel.label or 'unlabelled'}** · {sel.n_points} frames "
                f"({sel.duration_s:.1f} s) · mean {sel.mean_speed:.2f} m/s · path {sel.path_m:.1f} m  \n"
                f"Suggested: _{sel.suggestion}_ ({sel.reason}); not applied until you click." + note
            )
        pending = [tid for tid, c in self.carried.items() if c.get("status") == "carried"]
        sel_pending = sel is not None and sel.id in pending
        self.gui_accept_one.visible = sel_pending
        self.gui_accept_all.visible = bool(pending)
        self.gui_accept_all.label = f"Accept all carried labels ({len(pending)})"
        n_carried = len(self.carried)
        self.gui_carried.content = (
            f"**{n_carried} label{'s' if n_carried != 1 else ''} carried** from earlier runs: "
            f"{len(pending)} waiting, {sum(c.get('status') == 'accepted' for c in self.carried.values())} accepted, "
            f"{sum(c.get('status') == 'changed' for c in self.carried.values())} changed."
            if n_carried else ""
        )
        counts = tables.label_counts(rows)
        share = tables.noise_share(counts)
        pm = self._pedestrian_prediction_metrics()
        self.gui_counts.content = (
            f"{counts['total']} tracks · {counts['pedestrian']} pedestrian · {counts['noise']} noise · "
            f"{counts['unsure']} unsure · {counts['unlabelled']} unlabelled  \n"
            f"Labelled noise-ID share: **{tables.fmt(share * 100 if share is not None else None, 1)} %** "
            f"({tables.NOISE_SHARE_DEFINITION})"
            + (f"  \n+1 s RMSE / hit rate (pedestrians): {pm}" if pm else "")
        )
        self.gui_track_table.content = tables.track_table_md(rows, self.selected)
        self._refresh_label_run(counts["pedestrian"])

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
            self.gui_label_run.content = head + (
                " Labels belong to one run; a re-run gets them carried over as suggestions (tracks that "
                "follow a labelled track), for you to accept or change."
            )
            self.gui_show_labelled.visible = False
        else:
            n = self._label_counts.get(other, 0)
            self.gui_label_run.content = (
                f"{head}  \n**Run {other} has {n} labelled track{'s' if n != 1 else ''}**: labels belong to one "
                "run (track IDs differ between runs); those carried over to this one are listed below."
            )
            self.gui_show_labelled.label = f"Show run {other} (its {n} label{'s' if n != 1 else ''})"
            self.gui_show_labelled.visible = True
        note = "" if self.labels else " (no labels in this run yet: the label column is empty)"
        self.gui_export.content = (
            f"[Export labelled dataset of run {rid} (CSV)](/api/runs/{rid}/export.csv) "
            f"(every track row with its label) · [tracks.csv](/api/runs/{rid}/tracks.csv) · "
            f"[MOTChallenge (mot.txt)](/api/runs/{rid}/mot.txt){note}"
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
        ranges = {COUNTS_TITLE: (float(t[0]), float(t[-1]))}
        te, err = tables.prediction_errors(res)
        ok = ~np.isnan(err)
        if ok.sum() >= 2:
            self.gui_err_plot.data = (te[ok], err[ok])
            ranges[ERROR_TITLE] = (float(te[ok][0]), float(te[ok][-1]))
        self.plot_ranges = ranges
        self._push_plot_ranges()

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
        self._refresh_ab_metrics()
        self.gui_compare.content = tables.compare_md(
            self.metrics.get(prev) if prev is not None else None, cur, f"run {prev}" if prev else "—", f"run {rid}"
        )
