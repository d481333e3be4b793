"""The Tune tab's *Auto-tune* folder: pick the objective and the trial budget, start a job
(`Services.start_autotune`), follow its progress and best-so-far plot from the bus's
``autotune_*`` events, cancel it, and *Apply best* (a preset and a re-run, shown when done).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
import viser.uplot

from app.viz.viewer.camera import CameraMixin

AUTO_OBJECTIVE = "auto (ground truth, else labels)"
OBJECTIVES = {AUTO_OBJECTIVE: None, "ground truth": "gt", "labels": "labels"}


class AutotuneMixin(CameraMixin):
    """Auto-tune controls (the job itself runs in the backend)."""

    autotune_id: int | None = None
    gui_at_objective: Any
    gui_at_trials: Any
    gui_at_status: Any
    gui_at_progress: Any
    gui_at_plot: Any
    gui_at_cancel: Any
    gui_at_apply: Any

    def _build_autotune(self, gui: viser.GuiApi) -> None:
        with gui.add_folder("Auto-tune", expand_by_default=False):
            gui.add_markdown(
                "Optuna trials of the pipeline on this session, each scored against its ground truth or "
                "its labelled runs (HOTA minus 0.5 x the noise-ID share; docs/tuning.md)."
            )
            self.gui_at_objective = gui.add_dropdown("Objective", tuple(OBJECTIVES), initial_value=AUTO_OBJECTIVE)
            self.gui_at_trials = gui.add_number("Trial budget", initial_value=20, min=1, max=500, step=1)
            start = gui.add_button("Start auto-tune", icon=viser.Icon.PLAYER_PLAY)
            self.gui_at_progress = gui.add_progress_bar(0.0, animated=False)
            self.gui_at_status = gui.add_markdown("")
            x0 = np.zeros(2)
            self.gui_at_plot = gui.add_uplot(
                (x0, x0, x0),
                (
                    viser.uplot.Series(label="trial"),
                    viser.uplot.Series(label="value", stroke="#9aa3b2", width=1),
                    viser.uplot.Series(label="best so far", stroke="#ffd400", width=2),
                ),
                title="Auto-tune: best so far",
                scales={"x": {"time": False}},
                aspect=2.0,
            )
            self.gui_at_cancel = gui.add_button("Cancel auto-tune", icon=viser.Icon.PLAYER_STOP, visible=False)
            self.gui_at_apply = gui.add_button("Apply best", icon=viser.Icon.CHECK, visible=False)

        @start.on_click
        def _(ev: viser.GuiEvent) -> None:
            self.start_autotune(OBJECTIVES.get(self.gui_at_objective.value), int(self.gui_at_trials.value))

        @self.gui_at_cancel.on_click
        def _(ev: viser.GuiEvent) -> None:
            if self.autotune_id is not None:
                self._show_autotune(self.backend.cancel_autotune(self.autotune_id))

        @self.gui_at_apply.on_click
        def _(ev: viser.GuiEvent) -> None:
            self.apply_autotune()

    def start_autotune(self, objective: str | None, trials: int) -> None:
        try:
            job = self.backend.start_autotune(self.sid, objective, trials)
        except (ValueError, LookupError) as exc:
            self.gui_at_status.content = f"**Not started:** {exc}"
            return
        self.autotune_id = int(job["id"])
        self._show_autotune(job)

    def apply_autotune(self) -> None:
        if self.autotune_id is None:
            return
        try:
            out = self.backend.apply_autotune(self.autotune_id)
        except (ValueError, LookupError, RuntimeError) as exc:
            self.gui_at_status.content = f"**Not applied:** {exc}"
            return
        run = out["run"]
        self.pending_run_id = int(run["id"])
        self.gui_at_status.content = (
            f"Best params saved as preset **{out['preset']['name']}**; re-running (run {run['id']}), "
            "shown when done."
        )
        self._refresh_presets(select=str(out["preset"]["name"]))

    def _on_autotune_event(self, kind: str, payload: dict[str, Any]) -> None:
        tid = payload.get("autotune_id") or (payload.get("autotune") or {}).get("id")
        if self.autotune_id is None or tid != self.autotune_id:
            return
        self._show_autotune(self.backend.get_autotune(self.autotune_id))

    def _show_autotune(self, job: dict[str, Any]) -> None:
        """Status line, progress bar, best-so-far plot and the buttons of job ``job``."""
        done, budget = int(job.get("trials_done", 0)), max(1, int(job.get("budget", 1)))
        status = str(job.get("status"))
        best = job.get("best_value")
        self.gui_at_progress.value = 100.0 * done / budget  # type: ignore[misc]
        line = f"Auto-tune {job['id']} ({job.get('objective')}): **{status}**, {done}/{budget} trials"
        if best is not None:
            line += f", best **{float(best):.3f}** (trial {job.get('best_number')})"
        if job.get("error"):
            line += f"  \n{job['error']}"
        if job.get("applied_preset"):
            line += f"  \nApplied as preset **{job['applied_preset']}** (run {job.get('applied_run_id')})."
        hist = job.get("history") or []
        if len(hist) >= 1:
            n = np.asarray([float(h["number"]) for h in hist], np.float64)
            v = np.asarray([np.nan if h.get("value") is None else float(h["value"]) for h in hist], np.float64)
            b = np.asarray([np.nan if h.get("best_so_far") is None else float(h["best_so_far"]) for h in hist], np.float64)
            ok = ~np.isnan(b)
            if ok.sum() >= 1:
                n, v, b = n[ok], np.where(np.isnan(v[ok]), b[ok], v[ok]), b[ok]
                if len(n) == 1:  # uPlot needs two points for a line
                    n, v, b = np.r_[n, n + 1e-6], np.r_[v, v], np.r_[b, b]
                self.gui_at_plot.data = (n, v, b)
        running = status in ("queued", "running")
        self.gui_at_cancel.visible = running
        self.gui_at_apply.visible = status in ("done", "cancelled") and best is not None and not job.get("applied_preset")
        self.gui_at_status.content = line  # last: the line says what the controls already show
