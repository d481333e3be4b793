"""Websockets: ``/api/sessions/{sid}/stream`` (frames in), ``/api/sessions/{sid}/events`` and
``/api/events`` (events out).

Stream protocol: send binary messages, each one PNG frame. To give a frame its time, send a
JSON text message just before it: ``{"t": 1.25}`` (s since the session's first frame) or
``{"name": "[2025-06-01 12-30-05-250].png"}`` or ``{"timestamp": "2025-06-01T12:30:05.250"}``;
it applies to the next binary message only. The server answers each frame with
``{"type": "stored", "seq", "index", "t", "name", "warnings"}`` once it is durably stored, then
``{"type": "processed", "index", "t", "run_id", "latency_ms", "result"}`` when its results are
in (``seq`` counts this socket's binary messages from 0). Problems answer
``{"type": "error", "status": 4xx, "seq", "detail": "..."}`` and the socket stays open.

The socket is read all the time: frames wait in a bounded per-socket queue
(`STREAM_INBOX_FRAMES` / `STREAM_INBOX_BYTES`) to be stored on a worker thread, in order, and
stored frames go to the session's live worker (`app.live`); nothing is decoded, stored or
processed on the event loop. A frame that arrives while that queue is full is refused at once
with ``{"type": "error", "status": 503, "seq", "backpressure": true, "detail"}`` (not stored;
send it again later; frames sent after it may be stored, so a client that must keep every
frame keeps fewer than `STREAM_INBOX_FRAMES` frames unacknowledged). Latency is counted from
the frame's arrival on the socket.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool

from app.api.deps import error_message, error_status, ws_close_not_found, ws_services
from app.api.sessions import parse_frame_meta
from app.events import AsyncQueueSubscriber, Event
from app.live import result_json
from app.security import require_free_space, storage_error
from app.services import BadInput, NotFound

router = APIRouter(tags=["streams"])
log = logging.getLogger(__name__)


# Frames read off a stream socket and waiting to be stored, per socket. The socket is always
# read (so the websocket keepalive's ping/pong keeps flowing even when storing is slower than
# the client sends); a frame that arrives when this backlog is full is answered with a 503
# ``backpressure`` error naming its ``seq`` and is not stored: the client resends it later.
STREAM_INBOX_FRAMES = 64
STREAM_INBOX_BYTES = 64 * 1024 * 1024

Outgoing = dict[str, Any] | str  # a dict is sent as JSON; a str is already-encoded JSON text


async def _sender(ws: WebSocket, out: asyncio.Queue[Outgoing | None]) -> None:
    while True:
        msg = await out.get()
        if msg is None:
            return
        if isinstance(msg, str):
            await ws.send_text(msg)
        else:
            await ws.send_json(msg)


def processed_text(ev: Event) -> str:
    """The ``processed`` stream message of a ``frame_processed`` event as JSON text, reusing the
    result's JSON encoded once by the live worker (no per-socket re-encoding on the event loop)."""
    p = ev.payload
    head = json.dumps(
        {"type": "processed", "index": p["index"], "t": p["t"], "run_id": ev.run_id,
         "latency_ms": p["latency_ms"]}
    )
    return f'{head[:-1]}, "result": {result_json(p["result"])}}}'


def event_text(ev: Event) -> str:
    """``ev.to_json()`` as JSON text; a live result inside is not encoded again."""
    payload = dict(ev.payload)
    res = payload.pop("result", None)
    head = json.dumps({"kind": ev.kind, "session_id": ev.session_id, "run_id": ev.run_id, "payload": payload})
    if res is None:
        return head
    body = head[:-2]  # drop the closing "}}" of payload and message
    sep = ", " if payload else ""
    return f'{body}{sep}"result": {result_json(res)}}}}}'


@router.websocket("/sessions/{sid}/stream")
async def stream(ws: WebSocket, sid: int) -> None:
    svc = ws_services(ws)
    try:
        await run_in_threadpool(svc.get_session, sid)
    except NotFound as exc:
        await ws_close_not_found(ws, error_message(exc))
        return
    await ws.accept()
    loop = asyncio.get_running_loop()
    out: asyncio.Queue[Outgoing | None] = asyncio.Queue()
    sender = asyncio.create_task(_sender(ws, out))
    sub = AsyncQueueSubscriber(
        svc.bus, loop, maxsize=svc.settings.event_queue, kinds={"frame_processed", "frame_failed"}, session_id=sid
    )

    async def forward() -> None:
        reported = 0
        while True:
            ev = await sub.get()
            if sub.dropped > reported:  # this client fell behind: say how many answers it lost
                n = sub.dropped - reported
                reported = sub.dropped
                await out.put({
                    "type": "lagged", "dropped": n,
                    "detail": f"{n} processed/failed answers dropped: this socket read too slowly "
                    f"(the results are stored; GET /api/runs/{ev.run_id}/results has them)",
                })
            if ev.kind == "frame_processed":
                await out.put(processed_text(ev))
            else:
                await out.put({"type": "failed", "index": ev.payload.get("index"), "detail": ev.payload.get("error")})

    # (seq, PNG bytes, frame meta, arrival time) read off the socket, stored in order by
    # `store`; a dict is a reply to send in its turn (answers keep the order of the messages)
    inbox: asyncio.Queue[tuple[int, bytes, dict[str, Any], float] | dict[str, Any] | None] = asyncio.Queue()
    inbox_bytes = 0
    unanswered = 0  # frames put in the inbox whose answer is not out yet

    def store_one(data: bytes, meta: dict[str, Any], arrived: float) -> Any:
        require_free_space(svc.settings, len(data))
        return svc.add_frame(
            sid, data, meta.get("t"), meta.get("name"), meta.get("timestamp"), arrived=arrived
        )

    async def store() -> None:
        nonlocal inbox_bytes, unanswered
        while True:
            item = await inbox.get()
            if item is None:
                return
            if isinstance(item, dict):
                await out.put(item)
                continue
            seq, data, meta, arrived = item
            try:
                stored = await run_in_threadpool(store_one, data, meta, arrived)
            except Exception as exc:  # noqa: BLE001 - report it to the client, keep the socket
                storage = storage_error(exc, svc.settings.data_dir)  # disk full / read-only
                status = storage.status if storage is not None else error_status(exc)
                if status == 500:
                    log.exception("storing a streamed frame of session %d failed", sid)
                detail = error_message(storage if storage is not None else exc)
                await out.put({"type": "error", "status": status, "seq": seq, "detail": detail})
            else:
                await out.put(
                    {"type": "stored", "seq": seq, "index": stored.index, "t": stored.t,
                     "name": stored.name, "warnings": stored.warnings}
                )
            finally:
                inbox_bytes -= len(data)
                unanswered -= 1

    forwarder = asyncio.create_task(forward())
    storer = asyncio.create_task(store())
    meta: dict[str, Any] = {}
    seq = -1
    try:
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                break
            if storer.done():  # storing failed unexpectedly: close rather than pile up frames
                break
            if msg.get("text") is not None:
                try:
                    meta = parse_frame_meta(msg["text"])
                except BadInput as exc:
                    reply = {"type": "error", "status": 422, "detail": str(exc)}
                    if unanswered == 0 or inbox.qsize() >= STREAM_INBOX_FRAMES:
                        await out.put(reply)
                    else:
                        inbox.put_nowait(reply)
                continue
            data = msg.get("bytes")
            if data is None:
                continue
            seq += 1
            arrived = time.perf_counter()
            waiting = inbox.qsize()
            if waiting >= STREAM_INBOX_FRAMES or inbox_bytes + len(data) > STREAM_INBOX_BYTES:
                await out.put(
                    {"type": "error", "status": 503, "seq": seq, "backpressure": True,
                     "detail": f"backpressure: {waiting} frames ({inbox_bytes} bytes) of this stream "
                     f"are waiting to be stored (limits {STREAM_INBOX_FRAMES} frames, "
                     f"{STREAM_INBOX_BYTES} bytes); frame seq {seq} was not stored, send it again "
                     "once earlier frames are acknowledged"}
                )
            else:
                inbox_bytes += len(data)
                unanswered += 1
                inbox.put_nowait((seq, data, meta, arrived))
            meta = {}
    except WebSocketDisconnect:
        pass
    finally:
        # frames already read are stored (not acknowledged if the socket is gone: a client
        # resending them gets 409 "not after the last frame" for those already stored)
        await inbox.put(None)
        try:
            await asyncio.wait_for(asyncio.shield(storer), timeout=60.0)
        except TimeoutError:
            log.warning(
                "session %d: frames read off a closed stream are still being stored after 60 s", sid
            )
        except Exception:  # noqa: BLE001 - the storer task crashed: say so with its traceback
            log.exception("session %d: storing the frames of a stream failed", sid)
        sub.close()
        forwarder.cancel()
        await out.put(None)
        try:
            await asyncio.wait_for(sender, timeout=2.0)
        except (TimeoutError, WebSocketDisconnect, RuntimeError, OSError) as exc:
            # the client is gone (or too slow to take the last answers): nothing left to tell it
            log.debug("session %d: last stream answers not sent (%s)", sid, type(exc).__name__)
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
            await ws.send_text(event_text(ev))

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
        session = await run_in_threadpool(svc.get_session, sid)
    except NotFound as exc:
        await ws_close_not_found(ws, error_message(exc))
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
