"""Background jobs: worker threads, one job per run, with priorities, progress and cancellation.

A job is a callable ``fn(job)`` run on a worker thread; it reports progress with
``job.progress(done, total)`` and polls ``job.cancelled`` between frames. `JobManager.cancel`
only sets the flag: the job stops at its next check (or right when it starts). Jobs with a
lower ``priority`` number start first (user runs 0, background sample runs 10), FIFO within a
priority.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field

log = logging.getLogger(__name__)

USER_PRIORITY = 0
BACKGROUND_PRIORITY = 10


@dataclass
class Job:
    """One background job (keyed by run id)."""

    run_id: int
    priority: int = USER_PRIORITY
    cancel_event: threading.Event = field(default_factory=threading.Event)
    done: int = 0
    total: int = 0
    future: Future[None] = field(default_factory=Future)

    @property
    def cancelled(self) -> bool:
        return self.cancel_event.is_set()

    def progress(self, done: int, total: int) -> None:
        self.done, self.total = done, total


class JobManager:
    """Runs jobs on ``workers`` threads; `shutdown` cancels what is left and waits."""

    def __init__(self, workers: int = 2):
        self._jobs: dict[int, Job] = {}
        self._heap: list[tuple[int, int, Job, Callable[[Job], None]]] = []
        self._seq = itertools.count()
        self._cond = threading.Condition()
        self._closed = False
        self._threads = [
            threading.Thread(target=self._worker, name=f"echotrack-job-{i}", daemon=True)
            for i in range(workers)
        ]
        for t in self._threads:
            t.start()

    def submit(self, run_id: int, fn: Callable[[Job], None], priority: int = USER_PRIORITY) -> Job:
        job = Job(run_id=run_id, priority=priority)
        with self._cond:
            if self._closed:
                raise RuntimeError("job manager is shut down")
            self._jobs[run_id] = job
            heapq.heappush(self._heap, (priority, next(self._seq), job, fn))
            self._cond.notify()
        return job

    def _worker(self) -> None:
        while True:
            with self._cond:
                while not self._heap and not self._closed:
                    self._cond.wait()
                if not self._heap:
                    return
                _, _, job, fn = heapq.heappop(self._heap)
            try:
                fn(job)
            except Exception:  # noqa: BLE001 - the job records its own failure; log leftovers
                log.exception("job for run %d crashed", job.run_id)
            finally:
                with self._cond:
                    self._jobs.pop(job.run_id, None)
                job.future.set_result(None)

    def get(self, run_id: int) -> Job | None:
        with self._cond:
            return self._jobs.get(run_id)

    def discard(self, run_id: int) -> bool:
        """Take a job that has not started out of the queue (its future resolves at once);
        False when it is running or unknown. For runs that go away with their session."""
        with self._cond:
            for k, entry in enumerate(self._heap):
                if entry[2].run_id == run_id:
                    job = entry[2]
                    self._heap.pop(k)
                    heapq.heapify(self._heap)
                    self._jobs.pop(run_id, None)
                    break
            else:
                return False
        job.cancel_event.set()
        job.future.set_result(None)
        return True

    def cancel(self, run_id: int) -> bool:
        """Ask a job to stop; False when no such job is queued or running."""
        job = self.get(run_id)
        if job is None:
            return False
        job.cancel_event.set()
        return True

    def active(self) -> list[int]:
        with self._cond:
            return sorted(self._jobs)

    def wait(self, run_id: int, timeout: float | None = None) -> BaseException | None:
        """Block until the job for ``run_id`` has finished (no-op when none); returns the
        exception it ended with, if any (`concurrent.futures.TimeoutError` after ``timeout``)."""
        job = self.get(run_id)
        if job is None:
            return None
        return job.future.exception(timeout=timeout)

    def shutdown(self, timeout: float = 30.0) -> None:
        """Cancel every job; queued ones still run their (immediate) cancelled path."""
        with self._cond:
            self._closed = True
            jobs = list(self._jobs.values())
            self._cond.notify_all()
        for j in jobs:
            j.cancel_event.set()
        for t in self._threads:
            t.join(timeout=timeout)
            if t.is_alive():
                log.error("job thread %s still running %.0f s after cancel", t.name, timeout)
