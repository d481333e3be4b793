"""viser 1.1.1 prints through rich, whatever ``verbose=False`` says: a banner with its own
internal URL (``http://127.0.0.1:<random port>``, a bare viser client, not the dashboard) when a
server starts, and ``(viser) Server stopped`` when it stops. The dashboard's URL is the app's,
so those lines only mislead; `viser_quiet` mutes rich's console while a server starts or stops.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import rich


class _Mute:
    """Reference-counted mute of rich's global console: the lock guards only the count, never
    a viser call, so viewers start and stop in parallel and nesting cannot deadlock."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.depth = 0
        self.before = False

    def enter(self) -> None:
        with self.lock:
            console = rich.get_console()
            if self.depth == 0:
                self.before = console.quiet
                console.quiet = True
            self.depth += 1

    def exit(self) -> None:
        with self.lock:
            self.depth -= 1
            if self.depth == 0:
                rich.get_console().quiet = self.before


_MUTE = _Mute()


@contextmanager
def viser_quiet() -> Iterator[None]:
    """Mute rich's global console meanwhile (the app prints nothing else through rich)."""
    _MUTE.enter()
    try:
        yield
    finally:
        _MUTE.exit()
