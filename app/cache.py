"""Decoded frames of sessions kept in memory (LRU over sessions, bounded by bytes).

A re-run with new params reads its frames from here instead of the disk. A 480-frame session
of 600 x 350 px frames takes ~100 MB. Entries are lists of `pipeline.frames.Frame` in index
order; live streams append to a session's entry when it is loaded.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable

from pipeline.frames import Frame


class FrameCache:
    """``get(sid, loader)`` returns the session's frames, calling ``loader()`` on a miss."""

    def __init__(self, max_bytes: int):
        self.max_bytes = int(max_bytes)
        self._entries: OrderedDict[int, list[Frame]] = OrderedDict()
        self._sizes: dict[int, int] = {}
        self._lock = threading.Lock()
        self._load_locks: dict[int, threading.Lock] = {}
        # frames appended to a session while its frames load (merged into the load's result)
        self._during_load: dict[int, list[Frame]] = {}
        self.hits = 0
        self.misses = 0

    @staticmethod
    def _nbytes(frames: list[Frame]) -> int:
        return sum(int(f.image.nbytes) for f in frames)

    def get(self, sid: int, loader: Callable[[], list[Frame]]) -> list[Frame]:
        """A snapshot list of the session's frames (the list object is not shared)."""
        with self._lock:
            if sid in self._entries:
                self._entries.move_to_end(sid)
                self.hits += 1
                return list(self._entries[sid])
            load_lock = self._load_locks.setdefault(sid, threading.Lock())
        with load_lock:
            with self._lock:
                if sid in self._entries:
                    self.hits += 1
                    return list(self._entries[sid])
            self.misses += 1
            with self._lock:
                self._during_load[sid] = []
            try:
                frames = loader()
            finally:
                with self._lock:
                    late = self._during_load.pop(sid, [])
            # frames stored while loading: those the load did not see continue the list
            for f in sorted(late, key=lambda f: f.index):
                if f.index == len(frames):
                    frames.append(f)
            complete = not late or max(f.index for f in late) < len(frames)
            if complete:
                self.put(sid, frames)
            return list(frames)

    def put(self, sid: int, frames: list[Frame]) -> None:
        size = self._nbytes(frames)
        with self._lock:
            self._entries.pop(sid, None)
            if size > self.max_bytes:
                self._sizes.pop(sid, None)
                return
            self._entries[sid] = list(frames)
            self._sizes[sid] = size
            self._evict()

    def append(self, sid: int, frame: Frame) -> None:
        """Add a newly stored frame to a loaded entry (ignored if not loaded or out of order)."""
        with self._lock:
            frames = self._entries.get(sid)
            if frames is None and sid in self._during_load:
                self._during_load[sid].append(frame)
            if frames is None or len(frames) != frame.index:
                if frames is not None:
                    self._entries.pop(sid)  # out of step: drop it, next get reloads
                    self._sizes.pop(sid, None)
                return
            frames.append(frame)
            self._sizes[sid] += int(frame.image.nbytes)
            self._evict()

    def drop(self, sid: int) -> None:
        with self._lock:
            self._entries.pop(sid, None)
            self._sizes.pop(sid, None)
            self._load_locks.pop(sid, None)

    def _evict(self) -> None:
        while self._entries and sum(self._sizes.values()) > self.max_bytes:
            old, _ = self._entries.popitem(last=False)
            self._sizes.pop(old, None)

    @property
    def nbytes(self) -> int:
        with self._lock:
            return sum(self._sizes.values())

    def cached_sessions(self) -> list[int]:
        with self._lock:
            return list(self._entries)
