"""FastAPI routes that put the viser client on the app's own origin.

- ``GET /viser/`` (``?session=ID``) redirects to ``/viser/s/{ID}/`` (the latest session if none).
- ``GET /viser/s/{sid}/`` serves the viser client bundled in the wheel (works offline) and makes
  sure the session's viewer exists.
- ``POST /viser/slots?session=ID`` a new embedded viewer page ("slot", ``app.viz.hub.ViewerSlots``)
  showing a session; ``GET /viser/slot/{slot}/`` serves the client for it and ``WS
  /viser/slot/{slot}/`` proxies its websocket to the slot's current session;
  ``POST /viser/slots/{slot}?session=ID`` moves the slot to another session (its websocket is
  closed, the booted client reconnects to the new session: a switch without a page load).
- ``WS  /viser/s/{sid}/`` proxies the client's websocket to that viewer's `ViserServer`, which
  listens on 127.0.0.1 on a free port (the subprotocol carries the viser version and is passed
  through).
- ``POST /viser/s/{sid}/clients/{cid}/key?key=`` a key pressed in one viewer (Space, Escape, P).
- ``POST /viser/s/{sid}/clients/{cid}/seek?plot=&fraction=`` a click on a Metrics chart.
- ``GET /viser/s/{sid}/replay.html`` downloads a standalone offline HTML replay of the session.
- ``GET /favicon.ico`` answers ``static/favicon.svg`` (the landing page links it as its icon).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import viser
import websockets
import websockets.asyncio.client
from fastapi import APIRouter, HTTPException, Query, Request, WebSocket, WebSocketDisconnect
from fastapi import Path as FPath
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse, Response
from starlette.concurrency import run_in_threadpool

from app.api.deps import MAX_ID, ws_close_not_found
from app.services import BadInput
from app.viz.hub import SLOT_RE

if TYPE_CHECKING:
    from app.viz.hub import VizHub
    from app.viz.viewer import ClientView

log = logging.getLogger(__name__)

CLIENT_HTML = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
STATIC_DIR = Path(__file__).resolve().parents[2] / "static"
FAVICON = "favicon.svg"
STATIC_TYPES = {".html": "text/html", ".css": "text/css", ".js": "text/javascript", ".png": "image/png", ".svg": "image/svg+xml"}


KEY_GUARD_JS = "viser_keys.js"
SLOT_PATTERN = "^" + SLOT_RE.pattern + "$"


def client_html() -> str:
    """The viser client page (a single self-contained HTML file shipped in the wheel), with
    ``static/viser_keys.js`` inlined first in its ``<head>``: camera keys pressed on a GUI
    widget (a focused slider's ArrowRight) move the widget, not the map."""
    html = CLIENT_HTML.read_text(encoding="utf-8")
    guard = (STATIC_DIR / KEY_GUARD_JS).read_text(encoding="utf-8")
    head = html.find("<head>")
    if head < 0:
        raise RuntimeError(f"{CLIENT_HTML}: no <head> to put {KEY_GUARD_JS} in (viser changed?)")
    at = head + len("<head>")
    return f"{html[:at]}\n<script>\n{guard}</script>{html[at:]}"


def _hub(conn: Request | WebSocket) -> VizHub:
    hub = getattr(conn.app.state, "viz", None)
    if hub is None:
        raise HTTPException(503, "the viewer is not running")
    return hub  # type: ignore[no-any-return]


async def _client_view(request: Request, sid: int, cid: int) -> ClientView:
    """The connected viewer ``cid`` of session ``sid``; 404 naming what is unknown."""
    hub = _hub(request)
    if not await run_in_threadpool(hub.session_exists, sid):
        raise HTTPException(404, f"session {sid} not found")
    view = (await run_in_threadpool(hub.viewer, sid)).view_of(cid)
    if view is None:
        raise HTTPException(404, f"viewer {cid} of session {sid} not connected")
    return view


async def _ensure_viewer(hub: VizHub, sid: int) -> None:
    """404 for an unknown session, else start its viewer (its viser server) if not running."""
    if not await run_in_threadpool(hub.session_exists, sid):
        raise HTTPException(404, f"session {sid} not found")
    await run_in_threadpool(hub.viewer, sid)


_page_cache: dict[str, str] = {}


def _page() -> str:
    if "page" not in _page_cache:
        _page_cache["page"] = client_html()
    return _page_cache["page"]


async def _proxy_ws(websocket: WebSocket, sid: int, repointed: asyncio.Event | None) -> None:
    """Proxy the viser client's websocket to session ``sid``'s `ViserServer` until either side
    closes (or ``repointed`` is set: the slot now shows another session, so the client is
    disconnected and reconnects there)."""
    hub = getattr(websocket.app.state, "viz", None)
    if hub is None:
        await websocket.close(code=1011)
        return
    protocols = list(websocket.scope.get("subprotocols") or [])
    chosen = next((p for p in protocols if p.startswith("viser-v")), None)
    if not await run_in_threadpool(hub.session_exists, sid):
        await ws_close_not_found(websocket, f"session {sid} not found", subprotocol=chosen)
        return
    viewer = await run_in_threadpool(hub.viewer, sid)
    url = f"ws://127.0.0.1:{viewer.port}/"
    try:
        upstream = await websockets.asyncio.client.connect(
            url,
            subprotocols=[websockets.Subprotocol(chosen)] if chosen else None,
            max_size=None,
            compression=None,
            open_timeout=10,
        )
    except (OSError, websockets.WebSocketException) as exc:
        log.warning("viser upstream for session %s unavailable: %s", sid, exc)
        await websocket.close(code=1011)
        return
    await websocket.accept(subprotocol=chosen)

    async def client_to_upstream() -> None:
        try:
            while True:
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                if msg.get("bytes") is not None:
                    await upstream.send(msg["bytes"])
                elif msg.get("text") is not None:
                    await upstream.send(msg["text"])
        except (WebSocketDisconnect, websockets.ConnectionClosed):
            pass

    async def upstream_to_client() -> None:
        try:
            async for data in upstream:
                if isinstance(data, bytes):
                    await websocket.send_bytes(data)
                else:
                    await websocket.send_text(data)
        except (WebSocketDisconnect, websockets.ConnectionClosed, RuntimeError):
            pass

    tasks: list[asyncio.Task[Any]] = [asyncio.create_task(client_to_upstream()), asyncio.create_task(upstream_to_client())]
    if repointed is not None:
        tasks.append(asyncio.create_task(repointed.wait()))
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close(code=1000, reason="moved to another session" if repointed is not None and repointed.is_set() else None)


def make_router() -> APIRouter:
    """Routes for the landing page and the viewer; the hub is ``app.state.viz`` (lifespan)."""
    router = APIRouter(tags=["viewer"])

    @router.get("/", include_in_schema=False)
    def landing() -> Response:
        return FileResponse(STATIC_DIR / "index.html", media_type="text/html", headers={"Cache-Control": "no-cache"})

    @router.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        # browsers ask for /favicon.ico on every page without a <link rel="icon"> (the viser
        # client's page has none): answer the SVG icon instead of a 404 in the console
        return FileResponse(STATIC_DIR / FAVICON, media_type="image/svg+xml", headers={"Cache-Control": "max-age=86400"})

    @router.get("/static/{name}", include_in_schema=False)
    def static_file(name: str) -> Response:
        path = STATIC_DIR / name
        if "/" in name or "\\" in name or name.startswith(".") or path.suffix not in STATIC_TYPES or not path.is_file():
            raise HTTPException(404, f"static file {name!r} not found")
        return FileResponse(path, media_type=STATIC_TYPES[path.suffix], headers={"Cache-Control": "no-cache"})

    @router.get("/viser", include_in_schema=False)
    @router.get("/viser/", include_in_schema=False)
    async def viser_root(request: Request, session: int | None = None) -> Response:
        hub = _hub(request)
        sid = session if session is not None else hub.default_session()
        if sid is None:
            return HTMLResponse("<p>No sessions yet: upload one on the <a href='/'>start page</a>.</p>")
        if session is not None and not await run_in_threadpool(hub.session_exists, session):
            raise HTTPException(404, f"session {session} not found")
        return RedirectResponse(f"/viser/s/{sid}/", status_code=307)

    @router.get("/viser/s/{sid}", include_in_schema=False)
    def viser_session_noslash(sid: int) -> Response:
        return RedirectResponse(f"/viser/s/{sid}/", status_code=307)

    @router.get("/viser/s/{sid}/", include_in_schema=False)
    async def viser_session_page(request: Request, sid: int) -> Response:
        hub = _hub(request)
        if not await run_in_threadpool(hub.session_exists, sid):
            raise HTTPException(404, f"session {sid} not found")
        await run_in_threadpool(hub.viewer, sid)
        return HTMLResponse(_page(), headers={"Cache-Control": "no-cache"})

    @router.get(
        "/viser/s/{sid}/replay.html", summary="Standalone offline HTML replay of a session",
        responses={404: {"description": "Unknown session"}, 422: {"description": "Bad start / stop / max_width"}},
    )
    async def viser_replay(
        request: Request,
        sid: int,
        start: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
        stop: Annotated[int | None, Query(ge=0, le=MAX_ID)] = None,
        max_width: Annotated[int, Query(ge=16, le=4096)] = 300,
    ) -> Response:
        """Frames ``start <= index < stop`` (``stop`` past the end = the last frame) of the run
        shown; 422 when ``stop < start``, as ``/api/runs/{rid}/results`` answers."""
        hub = _hub(request)
        if stop is not None and stop < start:
            raise BadInput(f"start={start}, stop={stop}: need 0 <= start <= stop")
        if not await run_in_threadpool(hub.session_exists, sid):
            raise HTTPException(404, f"session {sid} not found")
        html = await run_in_threadpool(hub.replay_html, sid, start, stop, max_width)
        return HTMLResponse(
            html,
            headers={"Content-Disposition": f'attachment; filename="echotrack-session-{sid}-replay.html"'},
        )

    @router.post(
        "/viser/s/{sid}/clients/{cid}/key", summary="A key pressed in one viewer (Space, Escape, P)",
        responses={404: {"description": "Unknown session or viewer"}, 422: {"description": "Unknown key"}},
    )
    async def viser_key(request: Request, sid: int, cid: int, key: Annotated[str, Query(max_length=16)]) -> dict[str, str]:
        """What the viewer page sends for the keys the viser client does not know: ``space``
        plays / pauses, ``escape`` leaves presenter mode, ``p`` toggles it (that viewer only)."""
        view = await _client_view(request, sid, cid)
        try:
            done = await run_in_threadpool(view.on_key, key.lower())
        except ValueError as exc:
            raise BadInput(str(exc)) from exc
        return {"key": key.lower(), "done": done}

    @router.post(
        "/viser/s/{sid}/clients/{cid}/seek", summary="A click on a Metrics chart of one viewer: show that frame",
        responses={404: {"description": "Unknown session or viewer"}, 422: {"description": "Unknown chart or fraction outside 0-1"}},
    )
    async def viser_seek(
        request: Request, sid: int, cid: int, plot: Annotated[str, Query(max_length=200)], fraction: float
    ) -> dict[str, int]:
        """``fraction`` (0-1) of the chart's width, left to right = its time axis."""
        view = await _client_view(request, sid, cid)
        try:
            index = await run_in_threadpool(view.seek_plot, plot, fraction)
        except ValueError as exc:
            raise BadInput(str(exc)) from exc
        return {"index": index}

    @router.websocket("/viser/s/{sid}")
    @router.websocket("/viser/s/{sid}/")
    async def viser_ws(websocket: WebSocket, sid: int) -> None:
        await _proxy_ws(websocket, sid, None)

    @router.post(
        "/viser/slots", summary="A new embedded viewer page (slot) showing a session", status_code=201,
        responses={404: {"description": "Unknown session"}},
    )
    async def viser_slot_new(request: Request, session: Annotated[int, Query(ge=0, le=MAX_ID)]) -> dict[str, int | str]:
        """The landing page's viewer iframes load ``/viser/slot/{slot}/``; a slot can later be
        moved to another session (``POST /viser/slots/{slot}``) without reloading its page."""
        hub = _hub(request)
        await _ensure_viewer(hub, session)
        return {"slot": hub.slots.new(session), "session": session}

    @router.post(
        "/viser/slots/{slot}", summary="Show another session in an embedded viewer page (slot)",
        responses={404: {"description": "Unknown slot or session"}},
    )
    async def viser_slot_point(
        request: Request, slot: Annotated[str, FPath(pattern=SLOT_PATTERN)], session: Annotated[int, Query(ge=0, le=MAX_ID)]
    ) -> dict[str, int | str]:
        """The slot's websocket is closed; its viser client reconnects at once to the same URL,
        now proxied to ``session``'s viewer, and shows that session from its first frame (a new
        viewer: frame, layers and camera start afresh, as on a first visit)."""
        hub = _hub(request)
        await _ensure_viewer(hub, session)
        if not hub.slots.point(slot, session):
            raise HTTPException(404, f"viewer slot {slot} not found")
        return {"slot": slot, "session": session}

    @router.get("/viser/slot/{slot}", include_in_schema=False)
    def viser_slot_noslash(slot: Annotated[str, FPath(pattern=SLOT_PATTERN)]) -> Response:
        return RedirectResponse(f"/viser/slot/{slot}/", status_code=307)

    @router.get("/viser/slot/{slot}/", include_in_schema=False)
    async def viser_slot_page(request: Request, slot: Annotated[str, FPath(pattern=SLOT_PATTERN)]) -> Response:
        hub = _hub(request)
        sid = hub.slots.target(slot)
        if sid is None:
            raise HTTPException(404, f"viewer slot {slot} not found")
        await _ensure_viewer(hub, sid)
        return HTMLResponse(_page(), headers={"Cache-Control": "no-cache"})

    @router.websocket("/viser/slot/{slot}")
    @router.websocket("/viser/slot/{slot}/")
    async def viser_slot_ws(websocket: WebSocket, slot: str) -> None:
        hub = getattr(websocket.app.state, "viz", None)
        if hub is None:
            await websocket.close(code=1011)
            return
        loop = asyncio.get_running_loop()
        repointed = asyncio.Event()
        # attached before the target is read: a move in between still closes this connection
        detach = hub.slots.attach(slot, lambda: loop.call_soon_threadsafe(repointed.set))
        try:
            sid = hub.slots.target(slot) if SLOT_RE.fullmatch(slot) else None
            if sid is None:
                chosen = next((p for p in websocket.scope.get("subprotocols") or [] if p.startswith("viser-v")), None)
                await ws_close_not_found(websocket, f"viewer slot {slot} not found", subprotocol=chosen)
                return
            await _proxy_ws(websocket, sid, repointed)
        finally:
            detach()

    return router
