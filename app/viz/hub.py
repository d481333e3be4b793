"""`VizHub`: the dashboard's per-session viewers, started in the app's lifespan.

One `SessionViewer` (with its own `viser.ViserServer` on 127.0.0.1, free port) per session that
someone opened; the proxy in `app.viz.proxy` forwards ``/viser/s/{sid}/`` to it. Viewers are
created lazily and closed with the hub (or when their session is deleted).
`ViewerSlots`: the landing page's embedded viewers connect through re-pointable "slots"
(``/viser/slot/{token}/``), so one booted viser client can be moved to another session.
`ServicesBackend` adapts ``app.services.Services`` to the `VizBackend` protocol.
"""

from __future__ import annotations

import logging
import re
import secrets
import threading
import time
from collections import OrderedDict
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


SLOT_RE = re.compile(r"[A-Za-z0-9_-]{16}")


class ViewerSlots:
    """Which session each embedded viewer page ("slot") shows, and how to move it (thread-safe).

    A slot is a random 16-character token naming one viewer page of the landing page
    (``/viser/slot/{token}/``); its websocket is proxied to the slot's current session. `point`
    moves a slot to another session and closes the slot's open websockets (the ``on_repoint``
    callbacks their proxies registered): viser's client reconnects to the same URL, which now
    leads to the new session's server, clears its GUI and scene and applies that server's state,
    so a switch skips the client's boot. At most ``max_slots`` are remembered (the least recently
    pointed are forgotten first; a forgotten slot's page answers 404 on reload).
    """

    def __init__(self, max_slots: int = 256):
        self.max_slots = max_slots
        self._target: OrderedDict[str, int] = OrderedDict()
        self._closers: dict[str, set[Callable[[], None]]] = {}
        #: when (time.time()) each slot's websocket last reached the proxy (`python -m app bench-switch`)
        self.connected_at: dict[str, float] = {}
        self._lock = threading.Lock()

    def new(self, sid: int) -> str:
        """A new slot showing session ``sid``; returns its token."""
        token = secrets.token_urlsafe(12)  # 16 characters of [A-Za-z0-9_-]
        with self._lock:
            self._target[token] = sid
            while len(self._target) > self.max_slots:
                old, _ = self._target.popitem(last=False)
                self._closers.pop(old, None)
                self.connected_at.pop(old, None)
        return token

    def target(self, slot: str) -> int | None:
        """The session slot ``slot`` shows (None: unknown slot)."""
        with self._lock:
            return self._target.get(slot)

    def point(self, slot: str, sid: int) -> bool:
        """Show session ``sid`` in slot ``slot`` (False: unknown slot). Closes the slot's open
        websockets when the session changes."""
        with self._lock:
            if slot not in self._target:
                return False
            changed = self._target[slot] != sid
            self._target[slot] = sid
            self._target.move_to_end(slot)
            closers = list(self._closers.get(slot, ())) if changed else []
        for close in closers:
            close()
        return True

    def attach(self, slot: str, on_repoint: Callable[[], None]) -> Callable[[], None]:
        """Call ``on_repoint`` when slot ``slot`` is moved to another session; returns the detach."""
        with self._lock:
            self._closers.setdefault(slot, set()).add(on_repoint)
            if slot in self._target:
                self.connected_at[slot] = time.time()

        def detach() -> None:
            with self._lock:
                fns = self._closers.get(slot)
                if fns is not None:
                    fns.discard(on_repoint)
                    if not fns:
                        del self._closers[slot]

        return detach


class VizHub:
    """Lazily created `SessionViewer`s keyed by session id (thread-safe)."""

    def __init__(self, backend: VizBackend, host: str = "127.0.0.1"):
        self.backend = backend
        self.host = host
        self._viewers: dict[int, SessionViewer] = {}
        self._lock = threading.Lock()
        #: the landing page's re-pointable viewer pages
        self.slots = ViewerSlots()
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
