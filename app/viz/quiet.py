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

_LOCK = threading.Lock()


@contextmanager
def viser_quiet() -> Iterator[None]:
    """Mute rich's global console meanwhile (the app prints nothing else through rich)."""
    with _LOCK:
        console = rich.get_console()
        before = console.quiet
        console.quiet = True
        try:
            yield
        finally:
            console.quiet = before
