"""Process memory of the server: glibc malloc settings and a periodic trim.

A server that decodes a ~200 kB frame per streamed frame on several threads makes glibc keep
freed memory in per-thread arenas and raise its mmap threshold, so the resident size creeps up
although nothing is kept (`docs/reliability.md`, Load). `tune_malloc` caps the arenas at 2 and
`MallocTrimmer` hands free heap pages back every ``interval_s`` seconds. Both do nothing where
glibc is not the C library. Called by ``python -m app`` (`app.cli.serve`), never at import.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import threading

log = logging.getLogger(__name__)

M_ARENA_MAX = -8  # glibc mallopt parameter


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        return None
    return lib if hasattr(lib, "mallopt") and hasattr(lib, "malloc_trim") else None


def tune_malloc(arena_max: int = 2) -> bool:
    """At most ``arena_max`` malloc arenas (call before the server's threads start); True if set."""
    lib = _libc()
    return bool(lib is not None and lib.mallopt(M_ARENA_MAX, int(arena_max)) == 1)


class MallocTrimmer:
    """A daemon thread calling ``malloc_trim(0)`` every ``interval_s`` seconds until `stop`."""

    def __init__(self, interval_s: float = 20.0):
        self.interval_s = float(interval_s)
        self._lib = _libc()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="echotrack-malloc-trim", daemon=True)
        if self._lib is not None:
            self._thread.start()

    def _loop(self) -> None:
        assert self._lib is not None
        while not self._stop.wait(self.interval_s):
            self._lib.malloc_trim(0)

    def stop(self) -> None:
        self._stop.set()
