"""`VizHub`: the dashboard's per-session viewers, started in the app's lifespan.

One `SessionViewer` (with its own `viser.ViserServer` on 127.0.0.1, free port) per session that
someone opened; the proxy in `app.viz.proxy` forwards ``/viser/s/{sid}/`` to it. Viewers are
created lazily and closed with the hub (or when their session is deleted).
`ServicesBackend` adapts ``app.services.Services`` to the `VizBackend` protocol.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.events import Event, EventBus
from app.viz.backend import VizBackend
from app.viz.viewer import SessionViewer

log = logging.getLogger(__name__)


class ServicesBackend:
    """`VizBackend` over the backend's in-process `Services` facade."""

    def __init__(self, services: Any):
        self.services = services
        self.bus: EventBus = services.bus

    def sessions(self) -> list[dict[str, Any]]:
        return [s.model_dump(mode="json") for s in self.services.list_sessions()]

    def session(self, sid: int) -> dict[str, Any]:
        out = self.services.get_session(sid).model_dump(mode="json")
        live = self.services.live_run_id(sid)
        if live is not None:
            out["live_run_id"] = live
        return dict(out)

    def frame_times(self, sid: int) -> list[float]:
        return list(self.services.frames_info(sid).times)

    def frame_png(self, sid: int, index: int) -> bytes:
        return bytes(self.services.frame_png(sid, index))

    def ground_truth(self, sid: int) -> list[dict[str, Any]]:
        return [dict(r) for r in self.services.store.ground_truth(sid)]

    def runs(self, sid: int) -> list[dict[str, Any]]:
        return [r.model_dump(mode="json") for r in self.services.list_runs(sid)]

    def run(self, rid: int) -> dict[str, Any]:
        return dict(self.services.get_run(rid).model_dump(mode="json"))

    def results(self, rid: int, start: int = 0, stop: int | None = None) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        pos = start
        while True:
            page = self.services.results(rid, pos, stop)
            frames = [f.model_dump(mode="json") for f in page.frames]
            out.extend(frames)
            if not frames or (stop is not None and page.stop >= stop) or len(frames) < page.stop - page.start:
                return out
            pos = page.stop

    def start_run(self, sid: int, params: dict[str, Any], name: str | None = None) -> dict[str, Any]:
        p = self.services.validate_params(params)
        return dict(self.services.create_run(sid, params=p, name=name).model_dump(mode="json"))

    def cancel_run(self, rid: int) -> None:
        self.services.cancel_run(rid)

    def labels(self, rid: int) -> dict[int, str]:
        return {int(lab.track_id): str(lab.label) for lab in self.services.labels(rid).labels}

    def labelled_runs(self, sid: int) -> dict[int, int]:
        return self.services.labelled_runs(sid)

    def set_label(self, rid: int, track_id: int, label: str | None) -> None:
        if label is None:
            label = "unsure"
        self.services.set_label(rid, track_id, label)

    def suggestions(self, rid: int) -> list[dict[str, Any]]:
        """Labels carried to run ``rid`` from earlier labelled runs (every status)."""
        return [s.model_dump(mode="json") for s in self.services.suggestions(rid)]

    def accept_suggestions(self, rid: int, track_ids: list[int] | None = None) -> None:
        self.services.accept_suggestions(rid, track_ids)

    def start_autotune(self, sid: int, objective: str | None, trials: int) -> dict[str, Any]:
        return dict(self.services.start_autotune(sid, objective=objective, trials=trials).model_dump(mode="json"))

    def get_autotune(self, tid: int) -> dict[str, Any]:
        return dict(self.services.get_autotune(tid).model_dump(mode="json"))

    def cancel_autotune(self, tid: int) -> dict[str, Any]:
        return dict(self.services.cancel_autotune(tid).model_dump(mode="json"))

    def apply_autotune(self, tid: int) -> dict[str, Any]:
        return dict(self.services.apply_autotune(tid).model_dump(mode="json"))

    def metrics(self, rid: int) -> dict[str, Any]:
        return dict(self.services.metrics(rid).model_dump(mode="json"))

    def default_params(self) -> dict[str, Any]:
        return dict(self.services.default_params().model_dump(mode="json"))

    def session_params(self, sid: int) -> dict[str, Any] | None:
        import json

        raw = self.services.store.session_row(sid)["live_params"]
        return json.loads(raw) if raw else None

    def set_session_params(self, sid: int, params: dict[str, Any]) -> None:
        self.services.set_live_params(sid, self.services.validate_params(params))

    def presets(self) -> list[str]:
        return [p.name for p in self.services.list_presets()]

    def preset(self, name: str) -> dict[str, Any]:
        return dict(self.services.get_preset(name).params)

    def save_preset(self, name: str, params: dict[str, Any]) -> None:
        self.services.put_preset(name, self.services.validate_params(params))

    def mask_dir(self, sid: int) -> str:
        return str(Path(self.services.settings.data_dir) / "masks" / f"session-{sid}")

    def subscribe_live_results(self, sid: int, fn: Callable[[int, Any, Any], None]) -> Callable[[], None]:
        return self.services.subscribe_live_results(sid, fn)  # type: ignore[no-any-return]

    def live_backlog(self) -> int:
        return int(self.services.live_backlog())


class VizHub:
    """Lazily created `SessionViewer`s keyed by session id (thread-safe)."""

    def __init__(self, backend: VizBackend, host: str = "127.0.0.1"):
        self.backend = backend
        self.host = host
        self._viewers: dict[int, SessionViewer] = {}
        self._lock = threading.Lock()
        self._sub = backend.bus.subscribe(self._on_event, kinds=("session_deleted",))

    @classmethod
    def from_services(cls, services: Any) -> VizHub:
        return cls(ServicesBackend(services))

    def session_exists(self, sid: int) -> bool:
        try:
            self.backend.session(sid)
            return True
        except LookupError:
            return False

    def default_session(self) -> int | None:
        sessions = self.backend.sessions()
        return int(sessions[0]["id"]) if sessions else None

    def viewer(self, sid: int) -> SessionViewer:
        with self._lock:
            v = self._viewers.get(sid)
            if v is None:
                v = SessionViewer(self.backend, sid, host=self.host)
                self._viewers[sid] = v
            return v

    def replay_html(self, sid: int, start: int = 0, stop: int | None = None, max_width: int = 300) -> str:
        from app.viz.replay import replay_html

        view = self.viewer(sid).newest_view()
        if view is not None:  # the run and layers a browser shows
            return replay_html(view, start, stop, max_width)
        scratch = SessionViewer(self.backend, sid, host=self.host, serve_clients=False)
        try:  # nobody is watching: the session's default run on a private server
            return replay_html(scratch.open_view(), start, stop, max_width)
        finally:
            scratch.close()

    def _on_event(self, ev: Event) -> None:
        if ev.session_id is None:
            return
        with self._lock:
            v = self._viewers.pop(ev.session_id, None)
        if v is not None:
            threading.Thread(target=v.close, daemon=True).start()

    def close(self) -> None:
        self._sub.close()
        with self._lock:
            viewers = list(self._viewers.values())
            self._viewers.clear()
        for v in viewers:
            try:
                v.close()
            except Exception:  # noqa: BLE001 - close the others regardless
                log.exception("closing viewer failed")
