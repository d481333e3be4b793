"""`SessionViewer`: one session's viser server and its viewers; `ClientView`: one viewer.

Every browser tab on a session connects (through the app's proxy) to the session's
`viser.ViserServer`; on connect it gets its own `ClientView`, whose GUI and scene are written
through that client's handle (``client.gui``, ``client.scene``, ``client.camera``), so the frame,
playback, layers, camera, selection, presenter mode and the run shown are per viewer. What is
data (runs, labels, presets) lives in the backend: an action of one viewer goes through the
backend, whose bus event reaches every viewer. The viewers share the session's frame times,
ground truth, decoded frames and the image layers of each run (`session.SessionCore`).

Threads per viewer: viser runs GUI callbacks in its pool; a render thread draws the latest
requested state (requests coalesce); a playback thread advances the frame; an event thread
follows the bus. A run's `LayerCache` thread recomputes image layers once for all viewers.

The parts, one module each: session.py (shared per session), base.py (a viewer's state,
helpers), playback.py (rendering, playback), panels.py (panel contents), runs.py (showing a
run, bus events), actions.py (what controls do), tabs.py (the GUI tabs), camera.py (fitting
the map to the canvas, presenter mode's page side).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from typing import Any

import viser

from app.events import Event, Subscription
from app.viz.backend import VizBackend
from app.viz.scene import SceneLayers
from app.viz.viewer.base import frame_info_text as frame_info_text
from app.viz.viewer.session import SessionCore
from app.viz.viewer.tabs import TabsMixin

log = logging.getLogger("app.viz.viewer")

#: a new viewer's start (GUI, run, first frame) is held back and sent as one message window;
#: at most this long (s) is waited for the first frame
FIRST_FRAME_WAIT_S = 2.0


class ClientView(TabsMixin):
    """The dashboard as one browser tab sees it (see module doc)."""

    def __init__(self, session: SessionCore, target: Any):
        t0 = time.perf_counter()
        #: wall-clock time (time.time()) the viewer started: the browser's connection is complete
        self.created_at = time.time()
        super().__init__(session, target)
        #: where this viewer's start went (s): GUI build, loading the run shown, the first draw
        self.timings: dict[str, float] = {}
        target.gui.configure_theme(control_width="large", dark_mode=True, show_logo=False, show_share_button=False)
        self.scene = SceneLayers(target, self.sensor)
        self._build_gui()
        self.timings["gui_build_s"] = time.perf_counter() - t0

        @target.scene.on_click()
        def _(event: viser.SceneClickEvent) -> None:
            self._on_scene_click(event.ray_origin, event.ray_direction)

        self._events: queue.Queue[Event] = queue.Queue()
        self._event_thread = threading.Thread(target=self._event_loop, name=f"viz-events-{self.sid}", daemon=True)
        self._event_thread.start()
        self._sub: Subscription = self.backend.bus.subscribe(self._on_event, session_id=self.sid)
        self._render_thread = threading.Thread(target=self._render_loop, name=f"viz-render-{self.sid}", daemon=True)
        self._render_thread.start()
        self._play_thread = threading.Thread(target=self._play_loop, name=f"viz-play-{self.sid}", daemon=True)
        self._play_thread.start()
        self._start_camera()

        # the stream's live run, else the newest batch run, else the newest run (a finished live run)
        info = self.backend.session(self.sid)
        rid = info.get("live_run_id") or info.get("latest_run_id") or info.get("last_run_id")
        t1 = time.perf_counter()
        if rid is not None:
            self.show_run(int(rid))
            self.timings["show_run_s"] = time.perf_counter() - t1
        else:  # e.g. a fresh upload: say there is no run yet, and how to make one
            self._refresh_label_panel()
            self.gui_run_status.content = (
                "No run yet: press *Re-run now* (the values in Tune), or *Load preset* "
                "(`tracking_tuned` is the recommended one)."
            )
            self.request_render()

    def wait_first_frame(self, timeout: float) -> bool:
        """Wait (at most ``timeout`` s) until the first frame has been drawn (False: not yet)."""
        end = time.perf_counter() + timeout
        while "first_frame_sent_at" not in self.timings and not self._closed:
            if time.perf_counter() > end:
                return False
            time.sleep(0.01)
        return "first_frame_sent_at" in self.timings

    def close(self) -> None:
        """Stop this viewer's threads and give back its image layers (the session stays)."""
        if self._closed:
            return
        self._closed = True
        self._closing.set()
        self.playing = False
        self._sub.close()
        if self._layer_run_id is not None:
            self.session.release_layers(self._layer_run_id, self._on_layer_progress)
        with self._render_cv:
            self._render_cv.notify_all()
        if self._render_thread is not threading.current_thread():
            self._render_thread.join(timeout=5.0)  # let a frame being drawn finish first


class SessionViewer(SessionCore):
    """A session's viser server with one `ClientView` per connected browser."""

    def __init__(self, backend: VizBackend, sid: int, host: str = "127.0.0.1", serve_clients: bool = True):
        super().__init__(backend, sid, host)
        self._views: dict[int, ClientView] = {}
        self._views_lock = threading.Lock()
        self._stopping = False  # set (under the lock) when close starts: no view is added after
        if serve_clients:
            self.server.on_client_connect(self._on_connect)
            self.server.on_client_disconnect(self._on_disconnect)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self._closed:
            return
        try:
            # one message window for the whole start (GUI, run, first frame): the client applies
            # it in one go and draws once, instead of once per window as they trickle in
            with client.atomic():
                view = ClientView(self, client)
                view.wait_first_frame(FIRST_FRAME_WAIT_S)
        except Exception:  # noqa: BLE001 - a client gone while its view was built
            if self._stopping:  # the viewer (and maybe the services) closed meanwhile
                log.debug("viewer %s: view of client %s not built: closing", self.sid, client.client_id)
                return
            log.exception("viewer %s: building the view of client %s failed", self.sid, client.client_id)
            return
        with self._views_lock:
            stopping = self._stopping
            if not stopping:
                self._views[client.client_id] = view
        if stopping:  # the viewer closed while this view was built: nobody else will close it
            view.close()

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._views_lock:
            view = self._views.pop(client.client_id, None)
        if view is not None:
            view.close()

    def open_view(self) -> ClientView:
        """A viewer over the server-wide scope (tests without a browser; every browser would see it)."""
        view = ClientView(self, self.server)
        with self._views_lock:
            self._views[-1 - len(self._views)] = view
        return view

    def views(self) -> list[ClientView]:
        with self._views_lock:
            return list(self._views.values())

    def view_of(self, client_id: int) -> ClientView | None:
        with self._views_lock:
            return self._views.get(client_id)

    def newest_view(self) -> ClientView | None:
        views = self.views()
        return views[-1] if views else None

    def close(self) -> None:
        """Close every view (their render threads end before the services they read close),
        then the session's server."""
        with self._views_lock:
            self._stopping = True
            views = list(self._views.values())
            self._views.clear()
        for v in views:
            try:
                v.close()
            except Exception:  # noqa: BLE001 - close the others regardless
                log.exception("closing a view failed")
        self.close_core()
