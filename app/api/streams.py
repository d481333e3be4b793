"""Websockets: ``/api/sessions/{sid}/stream`` (frames in), ``/api/sessions/{sid}/events`` and
``/api/events`` (events out).

Stream protocol: send binary messages, each one PNG frame. To give a frame its time, send a
JSON text message just before it: ``{"t": 1.25}`` (s since the session's first frame) or
``{"name": "[2025-06-01 12-30-05-250].png"}`` or ``{"timestamp": "2025-06-01T12:30:05.250"}``;
it applies to the next binary message only. The server answers each frame with
``{"type": "stored", "index", "t", "name", "warnings"}`` once it is durably stored, then
``{"type": "processed", "index", "t", "latency_ms", "result"}`` when its results are in.
Problems answer ``{"type": "error", "status": 4xx, "detail": "..."}`` and the socket stays open.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool

from app.api.deps import error_status, ws_services
from app.api.sessions import parse_frame_meta
from app.events import AsyncQueueSubscriber, Event
from app.security import require_free_space, storage_error
from app.services import BadInput, NotFound

router = APIRouter(tags=["streams"])


async def _sender(ws: WebSocket, out: asyncio.Queue[dict[str, Any] | None]) -> None:
    while True:
        msg = await out.get()
        if msg is None:
            return
        await ws.send_json(msg)


@router.websocket("/sessions/{sid}/stream")
async def stream(ws: WebSocket, sid: int) -> None:
    svc = ws_services(ws)
    try:
        svc.get_session(sid)
    except NotFound as exc:
        await ws.close(code=4404, reason=str(exc)[:120])
        return
    await ws.accept()
    loop = asyncio.get_running_loop()
    out: asyncio.Queue[dict[str, Any] | None] = asyncio.Queue()
    sender = asyncio.create_task(_sender(ws, out))
    sub = AsyncQueueSubscriber(
        svc.bus, loop, maxsize=svc.settings.event_queue, kinds={"frame_processed", "frame_failed"}, session_id=sid
    )

    async def forward() -> None:
        while True:
            ev = await sub.get()
            if ev.kind == "frame_processed":
                p = ev.payload
                await out.put(
                    {"type": "processed", "index": p["index"], "t": p["t"], "run_id": ev.run_id,
                     "latency_ms": p["latency_ms"], "result": p["result"]}
                )
            else:
                await out.put({"type": "failed", "index": ev.payload.get("index"), "detail": ev.payload.get("error")})

    forwarder = asyncio.create_task(forward())
    meta: dict[str, Any] = {}
    try:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                break
            if msg.get("text") is not None:
                try:
                    meta = parse_frame_meta(msg["text"])
                except BadInput as exc:
                    await out.put({"type": "error", "status": 422, "detail": str(exc)})
                continue
            data = msg.get("bytes")
            if data is None:
                continue
            try:
                require_free_space(svc.settings, len(data))
                stored = await run_in_threadpool(
                    svc.add_frame, sid, data, meta.get("t"), meta.get("name"), meta.get("timestamp")
                )
            except Exception as exc:  # noqa: BLE001 - report it to the client, keep the socket
                storage = storage_error(exc, svc.settings.data_dir)  # disk full / read-only
                status = storage.status if storage is not None else error_status(exc)
                if status == 500:
                    raise
                detail = str(storage if storage is not None else exc).strip("'\"")
                await out.put({"type": "error", "status": status, "detail": detail})
            else:
                await out.put(
                    {"type": "stored", "index": stored.index, "t": stored.t, "name": stored.name,
                     "warnings": stored.warnings}
                )
            meta = {}
    except WebSocketDisconnect:
        pass
    finally:
        sub.close()
        forwarder.cancel()
        await out.put(None)
        with contextlib.suppress(Exception):
            await asyncio.wait_for(sender, timeout=2.0)
        sender.cancel()


async def _pump_events(ws: WebSocket, sub: AsyncQueueSubscriber, hello: dict[str, Any]) -> None:
    await ws.send_json(hello)

    async def drain_client() -> None:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return

    async def push() -> None:
        reported = 0
        while True:
            ev: Event = await sub.get()
            if sub.dropped > reported:  # the viewer fell behind: say so, then carry on
                await ws.send_json(
                    {"kind": "lagged", "session_id": ev.session_id, "run_id": None,
                     "payload": {"dropped": sub.dropped - reported}}
                )
                reported = sub.dropped
            await ws.send_json(ev.to_json())

    tasks = [asyncio.create_task(drain_client()), asyncio.create_task(push())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        sub.close()


@router.websocket("/sessions/{sid}/events")
async def session_events(ws: WebSocket, sid: int) -> None:
    """Events of one session as JSON {kind, session_id, run_id, payload}; the first message is
    ``{"kind": "hello", "payload": {"session": ..., "live_run_id": ...}}`` (the view to restore)."""
    svc = ws_services(ws)
    try:
        session = svc.get_session(sid)
    except NotFound as exc:
        await ws.close(code=4404, reason=str(exc)[:120])
        return
    await ws.accept()
    sub = AsyncQueueSubscriber(svc.bus, asyncio.get_running_loop(), maxsize=svc.settings.event_queue, session_id=sid)
    hello = {
        "kind": "hello", "session_id": sid, "run_id": svc.live_run_id(sid),
        "payload": {"session": session.model_dump(mode="json"), "live_run_id": svc.live_run_id(sid)},
    }
    with contextlib.suppress(WebSocketDisconnect):
        await _pump_events(ws, sub, hello)


@router.websocket("/events")
async def all_events(ws: WebSocket) -> None:
    """Events of all sessions (uploads in progress, new sessions, runs)."""
    svc = ws_services(ws)
    await ws.accept()
    sub = AsyncQueueSubscriber(svc.bus, asyncio.get_running_loop(), maxsize=svc.settings.event_queue)
    hello: dict[str, Any] = {"kind": "hello", "session_id": None, "run_id": None, "payload": {}}
    with contextlib.suppress(WebSocketDisconnect):
        await _pump_events(ws, sub, hello)
