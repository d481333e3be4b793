"""`SessionViewer`: one session's viser server, scene, GUI panels and playback.

Every viewer of a session connects (through the app's proxy) to the same `viser.ViserServer`,
whose scene and GUI are server-wide: all browsers see the same frame, layers, selection and
labels. The viewer only reads results from the backend (`VizBackend`) and writes scene handles;
user actions (labels, re-runs, presets, masks) go back through the backend.

Threads: viser runs GUI callbacks in its pool; a render thread draws the latest requested
state (requests coalesce); a playback thread advances the frame; a `LayerCache` thread
recomputes image layers. Shared state is guarded by ``self._lock``.

The parts, one module each: base.py (state, helpers), playback.py (rendering, playback),
panels.py (panel contents), runs.py (showing a run, bus events), actions.py (what controls
do), tabs.py (the GUI tabs); `SessionViewer` combines them.
"""

from __future__ import annotations

import queue
import threading

import viser

from app.events import Event, Subscription
from app.viz.backend import VizBackend
from app.viz.quiet import viser_quiet
from app.viz.scene import SceneLayers, set_top_down_camera
from app.viz.viewer.base import frame_info_text as frame_info_text
from app.viz.viewer.tabs import TabsMixin


class SessionViewer(TabsMixin):
    """The dashboard of one session (see module doc)."""

    def __init__(self, backend: VizBackend, sid: int, host: str = "127.0.0.1"):
        super().__init__(backend, sid, host)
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
        info = self.info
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
