"""The viewer's shared state, constants and small helpers (see app/viz/viewer/__init__.py)."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import viser
import viser.uplot
from numpy.typing import NDArray

from app.events import Event, Subscription
from app.viz import draw, params_ui, tables
from app.viz.adapt import view_from_json
from app.viz.backend import VizBackend
from app.viz.layers import LayerCache
from app.viz.scene import SceneLayers
from pipeline.config import SensorConfig

log = logging.getLogger("app.viz.viewer")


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
    "truth (green is ground truth's only); magenta = +1 s prediction, its circle the forecast's "
    "95 % spread (0.3 m when the predictor gives none).  \n"
    "**Tracks**: ID label (moved aside with a grey leader line when labels would overlap), "
    "trail and velocity arrow in the track's own colour (blue once labelled pedestrian, grey "
    "noise, orange unsure); yellow ring = selected track. Click a track in the map to select it."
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


class SessionLike(Protocol):
    """What a viewer reads from its session (`app.viz.viewer.session.SessionCore`): the data
    every viewer of the session shares."""

    backend: VizBackend
    sid: int
    info: dict[str, Any]
    sensor: SensorConfig
    server: viser.ViserServer
    port: int
    gt_by_frame: dict[int, NDArray[np.float64]]
    gt_tracks: dict[int, NDArray[np.float64]]

    @property
    def times(self) -> Sequence[float]: ...
    def raw_frame(self, index: int) -> NDArray[np.uint8] | None: ...
    def live_busy(self) -> bool: ...
    def acquire_layers(
        self, rid: int, params: dict[str, Any], live: bool, on_progress: Callable[[int, int], None]
    ) -> tuple[LayerCache, bool]: ...
    def release_layers(self, rid: int, on_progress: Callable[[int, int], None]) -> None: ...


class ViewerBase:
    """A session viewer's viser server and state (set up by `__init__`; the scene, the GUI
    handles and the threads are added by `SessionViewer`) and the helpers every part reads
    it with."""

    # set by SessionViewer.__init__ / TabsMixin._build_gui
    scene: SceneLayers
    _events: queue.Queue[Event]
    _sub: Subscription
    _render_thread: threading.Thread
    _play_thread: threading.Thread
    _event_thread: threading.Thread
    # the GUI handles (viser handle objects; see tabs.py)
    gui_frame_info: Any
    gui_play: Any
    gui_slider: Any
    gui_speed: Any
    gui_loop: Any
    gui_follow: Any
    gui_run: Any
    gui_compare_run: Any
    gui_ab_metrics: Any
    gui_layers: Any
    gui_trail: Any
    gui_run_status: Any
    gui_progress: Any
    gui_auto: Any
    gui_params: Any
    gui_preset_name: Any
    gui_preset_list: Any
    gui_preset_status: Any
    gui_excl: Any
    gui_excl_preview: Any
    gui_mask_status: Any
    gui_compare: Any
    gui_label_run: Any
    gui_show_labelled: Any
    gui_counts: Any
    gui_track: Any
    gui_unlabelled: Any
    gui_track_info: Any
    gui_label_buttons: Any
    gui_export: Any
    gui_carried: Any
    gui_accept_one: Any
    gui_accept_all: Any
    gui_track_table: Any
    gui_counts_plot: Any
    gui_err_plot: Any
    gui_metrics: Any
    gui_presenter: Any
    gui_export_status: Any
    gui_layer_status: Any

    def __init__(self, session: SessionLike, target: Any):
        """One viewer (browser tab) of ``session``: ``target`` is the viser scope its GUI and
        scene are written to (a `viser.ClientHandle`: this browser only; the `ViserServer`
        itself in tests without a browser)."""
        self.session = session
        self.target = target
        self.client: viser.ClientHandle | None = target if isinstance(target, viser.ClientHandle) else None
        self.backend = session.backend
        self.sid = session.sid
        self.info = session.info
        self.sensor = session.sensor
        self.server = session.server
        self.port = session.port
        self._bounds = draw.fov_bounds(self.sensor)  # overlays are clipped to the map
        self._lock = threading.RLock()
        self._render_cv = threading.Condition()
        self._render_due: float | None = None  # time.monotonic() by which to draw again
        self._last_render = 0.0
        self._closed = False
        self._closing = threading.Event()
        self._live_tables_at = 0.0  # time.monotonic() of the last live track-list rebuild
        self._live_tables_dirty = False  # live frames came in since

        # State.
        self.times: list[float] = list(session.times)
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
        # run B of a comparison (None: no comparison): its frame views, drawn over the run shown
        self.compare_run_id: int | None = None
        self.compare_views: list[draw.FrameView] = []
        self.views: list[draw.FrameView] = []
        self.labels: dict[int, str] = {}
        self.rows: list[tables.TrackRow] = []
        self.metrics: dict[int, dict[str, Any]] = {}
        self.params: dict[str, Any] = self.backend.session_params(self.sid) or self.backend.default_params()
        self.layer_cache: LayerCache | None = None
        self._layer_run_id: int | None = None
        self._show_gen = 0  # bumped by every show_run; only the latest one commits
        self.exclusion_threshold = 0.5
        self.presenter = False
        # (playing, loop, layers shown) to restore when presenter mode is turned off
        self._before_presenter: tuple[bool, bool, frozenset[str]] | None = None
        self._label_counts: dict[int, int] = {}  # run id -> tracks labelled (runs of this session)
        self._suppress = False
        self._run_kinds: dict[int, str] = {}
        self.run: dict[str, Any] = {}
        self._param_timer: threading.Timer | None = None

    @property
    def _gt_by_frame(self) -> dict[int, NDArray[np.float64]]:
        return self.session.gt_by_frame

    @property
    def _gt_tracks(self) -> dict[int, NDArray[np.float64]]:
        return self.session.gt_tracks

    def _gt_history(self, t: float) -> dict[int, NDArray[np.float64]]:
        out = {}
        for gid, arr in self._gt_tracks.items():
            m = (arr[:, 0] <= t + 1e-9) & (arr[:, 0] >= t - self.trail_seconds)
            if m.sum() >= 2 and abs(arr[m][-1, 0] - t) < 0.2:
                out[gid] = arr[m]
        return out

    def raw_frame(self, index: int) -> NDArray[np.uint8] | None:
        return self.session.raw_frame(index)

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

    def _labelled_runs(self) -> dict[int, int]:
        """Tracks labelled in each run of the session that has labels (run id -> count)."""
        try:
            return self.backend.labelled_runs(self.sid)
        except LookupError:  # session deleted meanwhile
            return {}

    def _live_busy(self) -> bool:
        return self.session.live_busy()

    def _on_autotune_event(self, kind: str, payload: dict[str, Any]) -> None:
        """Hook: an ``autotune_*`` bus event of the session (the Auto-tune part shows it)."""

    def _after_render(self, index: int, t: float) -> None:
        """Hook after a frame is drawn (the camera part moves the charts' frame marker)."""

    def map_scale(self) -> float:
        """The map's scale on screen (px per metre; the camera part knows the browser's)."""
        return 90.0

    def request_render(self, within_s: float = 0.0) -> None:
        """Ask for a redraw of the current state within ``within_s`` seconds (requests
        coalesce; at most one redraw per `MIN_RENDER_INTERVAL_S`)."""
        due = time.monotonic() + within_s
        with self._render_cv:
            if self._render_due is None or due < self._render_due:
                self._render_due = due
                self._render_cv.notify()

    def _position(self, index: int) -> int | None:
        """Position in ``self.views`` of frame ``index`` (results are in index order)."""
        views = self.views
        if 0 <= index < len(views) and views[index].index == index:
            return index
        for i, v in enumerate(views):
            if v.index == index:
                return i
        return None

    def _suppress_set(self, handle: Any, value: Any) -> None:
        self._suppress = True
        try:
            handle.value = value
        finally:
            self._suppress = False

    def _has_path(self, path: tuple[str, ...]) -> bool:
        try:
            params_ui.get_path(self.params, path)
            return True
        except (KeyError, TypeError):
            return False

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
