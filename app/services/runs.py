"""Batch runs: queue a run of a session's frames (params / preset), run it (blur prefetch ->
detect + track -> writer thread), cancel, wait; per-frame results and pixel layers of a run.
"""

from __future__ import annotations

import functools
import itertools
import json
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from app import results as R
from app.jobs import USER_PRIORITY, Job
from app.schemas import FrameResultOut, ResultsOut, RunOut
from app.services.core import ServicesCore, _LayerCursor
from app.services.errors import BadInput, ParamsInvalid
from app.services.params import _deep_merge, check_api_params, params_errors
from app.services.sessions import SessionsMixin
from app.store import NotFound
from pipeline.config import Params
from pipeline.frames import Frame

log = logging.getLogger("app.services")

class _RunWriter:
    """Second stage of a batch run, on its own thread: prediction (`Pipeline.finish`, when the
    pipeline splits), result dicts, JSON, and SQLite writes (one transaction per 100 frames or
    0.5 s, with the run's progress and a ``run_progress`` event).

    ``put`` hands over one frame's `detect_track` output (or a full `FrameResult` for
    pipelines without the split) in frame order; it blocks when `QUEUE` items wait, and raises
    the writer's error if it failed. ``close`` drains, flushes and joins (raising that error).
    """

    QUEUE = 6
    FLUSH_FRAMES = 100
    FLUSH_S = 0.5

    def __init__(self, svc: ServicesCore, job: Job, sid: int, rid: int, total: int, pipe: Any):
        self.svc, self.job, self.sid, self.rid, self.total, self.pipe = svc, job, sid, rid, total, pipe
        self.split = callable(getattr(pipe, "detect_track", None)) and callable(getattr(pipe, "finish", None))
        self.sums: dict[str, float] = {}
        self.done = 0
        self.cpu_s = 0.0
        self.error: BaseException | None = None
        self._q: queue.Queue[Any] = queue.Queue(maxsize=self.QUEUE)
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name=f"echotrack-run-{rid}-writer", daemon=True)
        self._thread.start()

    def put(self, item: Any) -> None:
        while True:
            if self.error is not None:
                raise self.error
            try:
                self._q.put(item, timeout=0.5)
                return
            except queue.Full:
                continue

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            while self._thread.is_alive():
                try:
                    self._q.put(None, timeout=0.5)
                    break
                except queue.Full:
                    continue
            self._thread.join()
        if self.error is not None:
            raise self.error

    def _loop(self) -> None:
        svc, rid, total = self.svc, self.rid, self.total
        batch: list[tuple[int, float, str]] = []
        last_flush = time.perf_counter()
        c0 = time.thread_time()
        try:
            while True:
                item = self._q.get()
                if item is None:
                    break
                if self.error is not None:
                    continue  # drain after a failure
                r = self.pipe.finish(item) if self.split else item
                for k, v in r.timings_ms.items():
                    self.sums[k] = self.sums.get(k, 0.0) + float(v)
                d = R.frame_result_dict(r)
                batch.append((d["index"], d["t"], json.dumps(d)))
                self.done += 1
                self.job.progress(self.done, total)
                now = time.perf_counter()
                if len(batch) >= self.FLUSH_FRAMES or now - last_flush > self.FLUSH_S:
                    svc.store.add_run_frames(rid, batch, done=self.done)
                    batch = []
                    last_flush = now
                    svc.bus.emit("run_progress", session_id=self.sid, run_id=rid, done=self.done, total=total)
            if self.error is None:
                if batch:
                    svc.store.add_run_frames(rid, batch, done=self.done)
                svc.bus.emit("run_progress", session_id=self.sid, run_id=rid, done=self.done, total=total)
        except Exception as exc:  # noqa: BLE001 - re-raised on the job thread by put / close
            self.error = exc
            while True:  # unblock a producer waiting in put
                try:
                    if self._q.get_nowait() is None:
                        break
                except queue.Empty:
                    break
        finally:
            self.cpu_s = time.thread_time() - c0


def _prefetch(
    frames: Sequence[Frame],
    fn: Callable[[Frame], NDArray[np.uint8]] | None,
    pool: ThreadPoolExecutor | None,
    ahead: int,
) -> Iterator[tuple[Frame, NDArray[np.uint8] | None]]:
    """``(frame, fn(frame))`` in frame order, ``fn`` running up to ``ahead`` frames ahead on
    ``pool``; ``(frame, None)`` for every frame when there is no ``fn`` or ``pool``."""
    if fn is None or pool is None:
        for fr in frames:
            yield fr, None
        return
    it = iter(frames)
    queued: deque[tuple[Frame, Future[NDArray[np.uint8]]]] = deque(
        (fr, pool.submit(fn, fr)) for fr in itertools.islice(it, max(1, ahead))
    )
    while queued:
        fr, fut = queued.popleft()
        nxt = next(it, None)
        if nxt is not None:
            queued.append((nxt, pool.submit(fn, nxt)))
        yield fr, fut.result()


class RunsMixin(SessionsMixin):
    """Batch runs and their per-frame results."""

    #: frames whose blur a batch run computes ahead, on its own thread
    BLUR_AHEAD = 4

    def create_run(
        self,
        sid: int,
        params: Params | None = None,
        preset: str | None = None,
        name: str | None = None,
        priority: int = USER_PRIORITY,
    ) -> RunOut:
        """Queue a batch run of the session's frames with ``params``, else the preset's params,
        else the defaults. With both, the fields set in ``params`` (a partial body: the fields
        the request gave, `pydantic.BaseModel.model_fields_set`) are laid over the preset's
        params (deep merge) and the run is named after the preset unless ``name`` is given.
        Lower ``priority`` numbers start first (sample default runs use BACKGROUND_PRIORITY)."""
        self.store.session_row(sid)
        if preset is not None:
            base = json.loads(self.store.preset_row(preset)["params"])
            if params is not None:
                merged = _deep_merge(base, params.model_dump(mode="json", exclude_unset=True))
                try:
                    params = Params.model_validate(merged)
                except ValidationError as exc:  # e.g. a combination the model refuses
                    raise ParamsInvalid(params_errors(exc)) from exc
            else:
                params = Params.model_validate(base)
        params = check_api_params(params or Params())
        total = self.store.frame_count(sid)
        rid = self.store.create_run(sid, "batch", params.model_dump_json(), total, name or preset)
        run = self.get_run(rid)
        self.bus.emit("run_created", session_id=sid, run_id=rid, run=run.model_dump(mode="json"))
        self.jobs.submit(rid, functools.partial(self._resume_job, sid=sid, params=params), priority)
        return run

    def _run_job(self, job: Job, sid: int, params: Params) -> None:
        rid = job.run_id
        if job.cancelled:
            self._stop_run(sid, rid, {})
            return
        started = time.time()
        self.store.update_run(rid, status="running", started_at=started)
        self.bus.emit("run_started", session_id=sid, run_id=rid)
        t_wall = time.perf_counter()
        try:
            sensor = self._sensor(sid)
            frames = self.session_frames(sid)
            total = len(frames)
            t_loaded = time.perf_counter()
            self.store.update_run(rid, total=total)
            pipe = self._pipeline_factory(sensor, params)
            writer = _RunWriter(self, job, sid, rid, total, pipe)
            split = writer.split
            c0 = time.thread_time()
            blur = getattr(pipe, "blur", None) if split else None
            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"run{rid}-blur") if blur else None
            try:
                # the blur (stateless; OpenCV releases the GIL) runs BLUR_AHEAD frames ahead on
                # a third thread; detection's stateful stages + tracking run here; prediction,
                # serialising and storing on the writer thread, overlapping the next frame
                for fr, blurred in _prefetch(frames, blur, pool, self.BLUR_AHEAD):
                    if job.cancelled:
                        break
                    if not split:
                        writer.put(pipe.process(fr))
                    elif blurred is None:
                        writer.put(pipe.detect_track(fr))
                    else:
                        writer.put(pipe.detect_track(fr, blurred))
            finally:
                front_cpu = time.thread_time() - c0
                if pool is not None:
                    pool.shutdown(wait=True, cancel_futures=True)
                writer.close()
            timings = self._timing_summary(writer.sums, writer.done, t_wall, t_loaded)
            # CPU seconds of the two stages (threads): the longer one bounds the wall time
            timings.update(cpu_s_front=front_cpu, cpu_s_writer=writer.cpu_s)
            if job.cancelled and writer.done < total:
                self._stop_run(sid, rid, timings)
                return
            self._finish_run(sid, rid, "done", None, timings)
        except Exception as exc:  # noqa: BLE001 - the run records why it failed
            log.exception("run %d failed", rid)
            self._finish_run(sid, rid, "failed", f"{type(exc).__name__}: {exc}", {})

    def _stop_run(self, sid: int, rid: int, timings: Mapping[str, float]) -> None:
        if self._closed:  # shutting down: leave it queued, it resumes on the next start
            self.store.update_run(rid, status="queued", error="interrupted by shutdown; resumes on start")
            return
        self._finish_run(sid, rid, "cancelled", None, timings)

    @staticmethod
    def _timing_summary(sums: Mapping[str, float], done: int, t_wall: float, t_loaded: float) -> dict[str, float]:
        wall = time.perf_counter() - t_wall
        out = {"wall_s": wall, "load_s": t_loaded - t_wall, "frames": float(done)}
        out["fps"] = done / (wall - (t_loaded - t_wall)) if done and wall > t_loaded - t_wall else 0.0
        for k, v in sums.items():
            out[f"mean_ms_{k}"] = v / done if done else 0.0
        return out

    def _finish_run(self, sid: int, rid: int, status: str, error: str | None, timings: Mapping[str, float]) -> None:
        try:
            self.store.update_run(
                rid, status=status, error=error, timings=json.dumps(dict(timings)), finished_at=time.time()
            )
        except Exception:  # noqa: BLE001 - e.g. the session deleted / the database closed meanwhile
            log.warning("could not record the end of run %d (%s)", rid, status, exc_info=True)
            return
        if status == "done":
            self._on_run_done(sid, rid)
        kind = {"done": "run_done", "failed": "run_failed", "cancelled": "run_cancelled"}[status]
        try:
            run = self.get_run(rid).model_dump(mode="json")
        except NotFound:
            return
        self.bus.emit(kind, session_id=sid, run_id=rid, run=run, error=error)

    def list_runs(self, sid: int) -> list[RunOut]:
        """All runs of a session, oldest first."""
        self.store.session_row(sid)
        return [self._run_out(r) for r in self.store.run_rows(sid)]

    def cancel_run(self, rid: int) -> RunOut:
        """Ask a queued/running batch run to stop, or end the live run receiving a stream (the
        frames already sent are processed first; the next streamed frame starts a new live
        run); returns the run (finished runs unchanged)."""
        row = self.store.run_row(rid)
        if row["kind"] == "live":
            sid = int(row["session_id"])
            with self.store.frame_lock(sid):
                live = self._stop_live(sid, drain=True, rid=rid)
            if live is not None:
                self._live_run_done(sid, rid)
            return self.get_run(rid)
        self.jobs.cancel(rid)
        return self.get_run(rid)

    def wait_run(self, rid: int, timeout: float | None = 60.0) -> RunOut:
        """Block until a batch run is no longer queued/running (for scripts and tests)."""
        self.store.run_row(rid)
        self.jobs.wait(rid, timeout=timeout)
        return self.get_run(rid)

    def results(self, rid: int, start: int = 0, stop: int | None = None) -> ResultsOut:
        """Per-frame results of frames ``start <= index < stop`` (at most
        ``max_results_per_request`` frames)."""
        self.store.run_row(rid)
        if start < 0 or (stop is not None and stop < start):
            raise BadInput(f"start={start}, stop={stop}: need 0 <= start <= stop")
        cap = self.settings.max_results_per_request
        stop_eff = start + cap if stop is None else min(stop, start + cap)
        frames = self.store.run_frames(rid, start, stop_eff)
        return ResultsOut(
            run_id=rid, start=start, stop=stop_eff,
            frames=[FrameResultOut.model_validate(f) for f in frames],
        )

    def frame_result(self, rid: int, index: int) -> FrameResultOut | None:
        """One frame's stored result, or None if the run has not produced it (yet)."""
        self.store.run_row(rid)
        got = self.store.run_frames(rid, index, index + 1)
        return FrameResultOut.model_validate(got[0]) if got else None

    def frame_layers(self, rid: int, index: int) -> Any:
        """The full `pipeline.types.FrameResult` (pixel layers included) of frame ``index`` of
        a run, recomputed with the run's params. Sequential calls (index, index+1, ...) cost
        one frame each; going backwards replays from the run's first frame."""
        row = self.store.run_row(rid)
        sid = int(row["session_id"])
        first_index = self.store.first_result_index(rid) or 0
        frames = self.session_frames(sid)
        if not first_index <= index < len(frames):
            raise NotFound(f"frame {index} of run {rid} not found")
        with self._cursors_lock:
            cur = self._cursors.get(rid)
            if cur is None or cur.next_index > index + 1 or (cur.next_index == index + 1 and cur.last is None):
                params = Params.model_validate_json(row["params"])
                cur = _LayerCursor(self._pipeline_factory(self._sensor(sid), params), first_index, sid)
                self._cursors[rid] = cur
            self._cursors.move_to_end(rid)
            while len(self._cursors) > 4:
                self._cursors.popitem(last=False)
        with cur.lock:
            if cur.next_index == index + 1 and cur.last is not None:
                return cur.last
            if cur.next_index > index:
                cur.pipeline = self._pipeline_factory(self._sensor(sid), Params.model_validate_json(row["params"]))
                cur.next_index = first_index
            while cur.next_index <= index:
                cur.last = cur.pipeline.process(frames[cur.next_index])
                cur.next_index += 1
            return cur.last

    def _resume_job(self, job: Job, sid: int, params: Params) -> None:
        self._run_job(job, sid, params)
