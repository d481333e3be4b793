"""In-process event bus: thread-safe publish/subscribe of small frozen `Event` records.

Kinds published by the services (payloads are JSON-ready dicts; treat them as read-only):

- ``session_created`` {session}            - ``session_deleted`` {}
- ``upload_progress`` {upload_id, done, total}
- ``frame_stored`` {index, t, name}        - ``frame_processed`` {index, t, result, latency_ms}
- ``run_created`` {run}  - ``run_started`` {run}  - ``run_progress`` {done, total}
- ``run_done`` {run}     - ``run_failed`` {run, error}  - ``run_cancelled`` {run}
- ``label_changed`` {track_id, label, changed_at}  (one event per track)
- ``preset_changed`` {name, deleted}

Callbacks run synchronously in the publishing thread (a job worker or a request thread): keep
them short, hand work to your own thread/loop. An exception in a callback is logged and does not
reach the publisher. `AsyncQueueSubscriber` bridges to an asyncio loop (used by websockets).
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from typing import Any

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Event:
    """One thing that happened. ``session_id``/``run_id`` are None when not applicable."""

    kind: str
    session_id: int | None = None
    run_id: int | None = None
    payload: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "kind": self.kind,
            "session_id": self.session_id,
            "run_id": self.run_id,
            "payload": dict(self.payload),
        }


Callback = Callable[[Event], None]


class Subscription:
    """Handle returned by `EventBus.subscribe`; call `close()` to stop receiving."""

    def __init__(
        self,
        bus: EventBus,
        callback: Callback,
        kinds: Collection[str] | None,
        session_id: int | None,
    ):
        self._bus = bus
        self.callback = callback
        self.kinds = frozenset(kinds) if kinds is not None else None
        self.session_id = session_id

    def matches(self, event: Event) -> bool:
        if self.kinds is not None and event.kind not in self.kinds:
            return False
        return self.session_id is None or event.session_id == self.session_id

    def close(self) -> None:
        self._bus.unsubscribe(self)

    def __enter__(self) -> Subscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class EventBus:
    """Thread-safe publish/subscribe; ``subscribe(cb, kinds=..., session_id=...)``."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._subs: list[Subscription] = []

    def subscribe(
        self,
        callback: Callback,
        kinds: Collection[str] | None = None,
        session_id: int | None = None,
    ) -> Subscription:
        """Call ``callback(event)`` for each matching event (all kinds / sessions by default)."""
        sub = Subscription(self, callback, kinds, session_id)
        with self._lock:
            self._subs.append(sub)
        return sub

    def unsubscribe(self, sub: Subscription) -> None:
        with self._lock:
            if sub in self._subs:
                self._subs.remove(sub)

    def publish(self, event: Event) -> None:
        with self._lock:
            subs = [s for s in self._subs if s.matches(event)]
        for s in subs:
            try:
                s.callback(event)
            except Exception:  # noqa: BLE001 - a viewer's bug must not break the publisher
                log.exception("event subscriber failed on %s", event.kind)

    def emit(
        self,
        kind: str,
        session_id: int | None = None,
        run_id: int | None = None,
        **payload: Any,
    ) -> Event:
        """Build and publish an `Event`; returns it."""
        event = Event(kind=kind, session_id=session_id, run_id=run_id, payload=payload)
        self.publish(event)
        return event

    @property
    def subscriber_count(self) -> int:
        with self._lock:
            return len(self._subs)


class AsyncQueueSubscriber:
    """Deliver matching events into an ``asyncio.Queue`` on ``loop`` (bounded; counts drops).

    When the queue is full the event is dropped and ``dropped`` grows; the consumer can tell the
    viewer it lagged. Use as a context manager or call `close()`.
    """

    def __init__(
        self,
        bus: EventBus,
        loop: asyncio.AbstractEventLoop,
        maxsize: int = 1000,
        kinds: Collection[str] | None = None,
        session_id: int | None = None,
    ):
        self.queue: asyncio.Queue[Event] = asyncio.Queue(maxsize=maxsize)
        self.dropped = 0
        self._loop = loop
        self._sub = bus.subscribe(self._deliver, kinds=kinds, session_id=session_id)

    def _deliver(self, event: Event) -> None:
        try:
            self._loop.call_soon_threadsafe(self._put, event)
        except RuntimeError:  # loop closed
            self.close()

    def _put(self, event: Event) -> None:
        try:
            self.queue.put_nowait(event)
        except asyncio.QueueFull:
            self.dropped += 1

    async def get(self) -> Event:
        return await self.queue.get()

    def close(self) -> None:
        self._sub.close()

    def __enter__(self) -> AsyncQueueSubscriber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
