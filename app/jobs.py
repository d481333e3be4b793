"""Background jobs: a worker thread pool, one job per run, with progress and cancellation.

A job is a callable ``fn(job)`` run on a worker thread; it reports progress with
``job.progress(done, total)`` and polls ``job.cancelled`` between frames. `JobManager.cancel`
only sets the flag: the job stops at its next check (or before it starts).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

log = logging.getLogger(__name__)


@dataclass
class Job:
    """One background job (keyed by run id)."""

    run_id: int
    cancel_event: threading.Event = field(default_factory=threading.Event)
    done: int = 0
    total: int = 0
    future: Future[None] | None = None

    @property
    def cancelled(self) -> bool:
        return self.cancel_event.is_set()

    def progress(self, done: int, total: int) -> None:
        self.done, self.total = done, total


class JobManager:
    """Runs jobs on ``workers`` threads; `shutdown` cancels what is left and waits."""

    def __init__(self, workers: int = 2):
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="echotrack-job")
        self._jobs: dict[int, Job] = {}
        self._lock = threading.Lock()
        self._closed = False

    def submit(self, run_id: int, fn: Callable[[Job], None]) -> Job:
        job = Job(run_id=run_id)
        with self._lock:
            if self._closed:
                raise RuntimeError("job manager is shut down")
            self._jobs[run_id] = job

        def _run() -> None:
            try:
                fn(job)
            except Exception:  # noqa: BLE001 - the job itself records failures; log leftovers
                log.exception("job for run %d crashed", run_id)
            finally:
                with self._lock:
                    self._jobs.pop(run_id, None)

        job.future = self._pool.submit(_run)
        return job

    def get(self, run_id: int) -> Job | None:
        with self._lock:
            return self._jobs.get(run_id)

    def cancel(self, run_id: int) -> bool:
        """Ask a job to stop; False when no such job is queued or running."""
        job = self.get(run_id)
        if job is None:
            return False
        job.cancel_event.set()
        return True

    def active(self) -> list[int]:
        with self._lock:
            return sorted(self._jobs)

    def wait(self, run_id: int, timeout: float | None = None) -> None:
        """Block until the job for ``run_id`` has finished (no-op when none)."""
        job = self.get(run_id)
        if job is not None and job.future is not None:
            job.future.result(timeout=timeout)

    def shutdown(self, timeout: float = 10.0) -> None:
        with self._lock:
            self._closed = True
            jobs = list(self._jobs.values())
        for j in jobs:
            j.cancel_event.set()
        for j in jobs:
            if j.future is not None:
                try:
                    j.future.result(timeout=timeout)
                except Exception:  # noqa: BLE001 - best effort on shutdown
                    log.warning("job for run %d did not stop cleanly", j.run_id)
        self._pool.shutdown(wait=True, cancel_futures=True)
