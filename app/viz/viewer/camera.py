"""A viewer's camera and its page: the map fitted to the browser's canvas (on load, on resize,
on presenter mode), presenter mode's page side (the GUI panel minimised, the landing page told
to hide its side panel) and the keys the page sends back (Space, Escape, P).
"""

from __future__ import annotations

import json
import logging
import threading

import viser
from viser import _messages

from app.viz import layout
from app.viz.scene import fit_camera
from app.viz.viewer.actions import ActionsMixin

log = logging.getLogger("app.viz.viewer")

#: width (px) of viser's GUI panel with ``control_width="large"`` at the right of the canvas
PANEL_PX = 420


class CameraMixin(ActionsMixin):
    """Fitting this viewer's camera; presenter mode's page side; keys from the page."""

    _fitted: tuple[int, int, bool] | None = None
    _marker_t: float | None = None
    _camera_lock: threading.Lock

    def _start_camera(self) -> None:
        self._camera_lock = threading.Lock()
        self._fitted = None
        client = self.client
        if client is None:
            return
        self._run_js(f"window.__echotrack = {json.dumps({'sid': self.sid, 'client': client.client_id})};")

        @client.camera.on_update
        def _(cam: viser.CameraHandle) -> None:
            self._maybe_fit(refit=False)

    def _run_js(self, source: str) -> None:
        client = self.client
        if client is None:
            return
        client._websock_connection.queue_message(_messages.RunJavascriptMessage(source=source))

    def canvas_px(self) -> tuple[int, int]:
        """The client's canvas size (px; (0, 0) before its first camera message)."""
        client = self.client
        if client is None:
            return (0, 0)
        return int(client.camera.image_width), int(client.camera.image_height)

    def _maybe_fit(self, refit: bool) -> None:
        """Frame the whole map in this client's canvas: on its first camera message (load), when
        its canvas size changes (resize) and with ``refit`` (presenter mode on / off). Camera
        moves of the user in between are kept."""
        client = self.client
        if client is None or self._closed:
            return
        w, h = self.canvas_px()
        if w <= 0 or h <= 0:
            return
        key = (w, h, self.presenter)
        with self._camera_lock:
            if not refit and self._fitted == key:
                return
            self._fitted = key
        panel = 0 if self.presenter else PANEL_PX
        pos, look = fit_camera(w, h, self.sensor, panel_px=panel, fov=float(client.camera.fov))
        log.info("viewer %s client %s: camera fitted to %s x %s px (panel %s px)", self.sid, client.client_id, w, h, panel)
        with client.atomic():
            client.camera.position = pos  # position first: on a client camera it drags look_at along
            client.camera.look_at = look
        # the page counts the fits (tests wait for the first before judging the camera)
        self._run_js("window.__echotrackFitted = (window.__echotrackFitted || 0) + 1;")
        self.request_render()  # labels are laid out for the new scale

    def _push_plot_ranges(self) -> None:
        """The charts' x ranges to the page (its script draws the frame marker, maps clicks)."""
        ranges = {k: list(v) for k, v in self.plot_ranges.items()}
        self._run_js(f"window.__echotrackPlots = {json.dumps(ranges)}; window.__echotrackDraw && window.__echotrackDraw();")

    def _after_render(self, index: int, t: float) -> None:
        """Move the charts' current-frame marker to ``t`` (s)."""
        if self.client is None or t == self._marker_t:
            return
        self._marker_t = t
        self._run_js(f"window.__echotrackNow = {float(t)!r}; window.__echotrackDraw && window.__echotrackDraw();")

    def map_scale(self) -> float:
        """px per metre of the map as fitted to this browser's canvas (90 before it is known)."""
        w, h = self.canvas_px()
        if w <= 0 or h <= 0:
            return 90.0
        s = self.sensor
        span_x = (s.fov_x[1] - s.fov_x[0]) + 0.65  # fit_camera's margins
        span_y = s.fov_y[1] + 0.75
        return layout.px_per_m_for(w, h, 0 if self.presenter else PANEL_PX, span_x, span_y)

    def set_presenter(self, on: bool) -> None:
        """Presenter mode (see `ActionsMixin.set_presenter`); for a browser also: its GUI panel
        minimised (Escape or P brings it back), the landing page's side panel hidden, the map
        refitted to the whole canvas."""
        super().set_presenter(on)
        if self.gui_presenter.value != on:
            self._suppress_set(self.gui_presenter, on)
        client = self.client
        if client is None:
            return
        try:
            if on:
                client.gui.main_panel.minimize()
            else:
                client.gui.main_panel.expand()
        except Exception:  # noqa: BLE001 - the panel commands are cosmetic
            log.exception("viewer %s: presenter panel", self.sid)
        msg = json.dumps({"echotrack": "presenter", "on": on, "sid": self.sid, "client": client.client_id})
        self._run_js(f"try {{ window.parent.postMessage({msg}, location.origin); }} catch (e) {{}}")
        self._maybe_fit(refit=True)

    def on_key(self, key: str) -> str:
        """A key the page forwards (static/viser_keys.js, static/app.js): ``space`` plays /
        pauses, ``escape`` leaves presenter mode, ``p`` toggles it. Returns what it did."""
        if key == "space":
            self.toggle_play()
            return "playing" if self.playing else "paused"
        if key == "escape":
            if self.presenter:
                self.set_presenter(False)
            return "presenter off"
        if key == "p":
            self.set_presenter(not self.presenter)
            return f"presenter {'on' if self.presenter else 'off'}"
        raise ValueError(f"key={key!r}: expected one of space, escape, p")

    def toggle_play(self) -> None:
        self.playing = not self.playing
        self.request_render()

