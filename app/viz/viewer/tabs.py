"""The GUI: the View, Tune, Label, Metrics and Demo tabs and their controls (`_build_gui`)."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
import viser
import viser.uplot

from app.viz import draw, params_ui, tables
from app.viz.viewer.autotune import AutotuneMixin
from app.viz.viewer.base import (
    LEGEND,
    NONE_OPT,
    SERVER_PATH_PARAMS,
    SPEEDS,
)
from app.viz.viewer.panels import COUNTS_TITLE, ERROR_TITLE


class TabsMixin(AutotuneMixin):
    """Building the tabs (their callbacks call the actions)."""

    def _build_gui(self) -> None:
        gui = self.target.gui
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
            self.gui_compare_run = gui.add_dropdown(
                "Compare with (B)", (NONE_OPT,), initial_value=NONE_OPT,
                hint="Overlay another run at the same frame: A (run shown) amber, B sky blue; metrics side by side in Metrics.",
            )
            with gui.add_folder("Layers"):
                self.gui_layers: dict[str, viser.GuiCheckboxHandle] = {}
                for key in draw.ALL_LAYERS:
                    # the Ground truth layer only for a session that has ground truth
                    shown = key != "ground_truth" or bool(self.session.gt_tracks)
                    self.gui_layers[key] = gui.add_checkbox(
                        draw.LAYER_TITLES[key], initial_value=key in draw.DEFAULT_ON, visible=shown
                    )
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

        @self.gui_compare_run.on_update
        def _(ev: viser.GuiEvent) -> None:
            if self._suppress or ev.client is None:
                return
            v = self.gui_compare_run.value
            rid = None if v == NONE_OPT else int(v.split()[1])
            threading.Thread(target=self.set_compare, args=(rid,), daemon=True).start()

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
                self.gui_preset_status = gui.add_markdown("")
                self.gui_preset_list = gui.add_dropdown("Saved presets", (NONE_OPT,), initial_value=NONE_OPT)
                load_preset = gui.add_button("Load preset")
            self._build_autotune(gui)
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
            self.save_preset(self.gui_preset_name.value)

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
            self.gui_accept_one = gui.add_button("Accept carried label", icon=viser.Icon.CHECK, visible=False)
            clear = gui.add_button("Clear label")
            nxt = gui.add_button("Next unlabelled ▶")
            goto = gui.add_button("Jump to its first frame")
            self.gui_carried = gui.add_markdown("")
            self.gui_accept_all = gui.add_button("Accept all carried labels", icon=viser.Icon.CHECKS, visible=False)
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
                self.set_label(self.selected, tables.label_of_button(self.gui_label_buttons.value))

        @self.gui_accept_one.on_click
        def _(ev: viser.GuiEvent) -> None:
            if self.selected is not None:
                self.accept_carried([self.selected])

        @self.gui_accept_all.on_click
        def _(ev: viser.GuiEvent) -> None:
            self.accept_carried(None)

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
                title=COUNTS_TITLE,
                scales={"x": {"time": False}},
                aspect=2.0,
            )
            self.gui_err_plot = gui.add_uplot(
                (x0, x0),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="+1 s error (m)", stroke="#ff00ff", width=2, spanGaps=False),
                ),
                title=ERROR_TITLE,
                scales={"x": {"time": False}},
                aspect=2.0,
            )
            self.gui_metrics = gui.add_markdown("")
            self.gui_ab_metrics = gui.add_markdown("")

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
            if self._suppress:
                return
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
