"""`Services`: the one facade over storage, jobs, live streams and the event bus.

The REST routes and the viser dashboard both call this object (``app.state.services``); every
method is thread-safe. Errors: `NotFound` (404), `Conflict` (409), `BadInput` (422/413 with a
message naming the problem), `ParamsInvalid` (422 with field paths). See docs/app.md.
"""

from __future__ import annotations

import concurrent.futures
import csv
import functools
import io
import itertools
import json
import logging
import math
import os
import queue
import re
import shutil
import threading
import time
import uuid
import warnings
import zipfile
import zlib
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from app import results as R
from app.cache import FrameCache
from app.db import Database
from app.events import EventBus
from app.jobs import BACKGROUND_PRIORITY, USER_PRIORITY, Job, JobManager
from app.live import LiveQueueFull, LiveSession, Pending
from app.schemas import (
    FrameResultOut,
    FramesInfo,
    FrameStored,
    LabelCounts,
    LabelOut,
    LabelsOut,
    MetricsOut,
    PredictionScore,
    PresetOut,
    ResultsOut,
    RunOut,
    SessionOut,
    TracksOut,
    UploadOut,
)
from app.settings import Settings
from app.store import Conflict, FrameRow, NotFound, Store
from pipeline.config import Params, SensorConfig, describe_validation
from pipeline.frames import (
    Frame,
    FrameConversionWarning,
    FrameError,
    decode_png,
    encode_png,
    frame_times,
    parse_sensor_timestamp,
    png_dimensions,
)

log = logging.getLogger(__name__)

__all__ = ["BadInput", "Conflict", "NotFound", "ParamsInvalid", "Services", "TooLarge"]

LABELS = ("pedestrian", "noise", "unsure")
PRESET_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9 _.\-]{0,63}$")
GT_COLUMNS = ("frame", "t", "id", "x", "y", "vx", "vy", "visible")
HIT_RADIUS_M = 0.30
ZIP_MAGIC = b"PK\x03\x04"  # a zip's first local file header
# what a zip file starts with: a local file header, or (a zip with no members) the end of the
# central directory, or a spanned-archive marker
ZIP_STARTS = (ZIP_MAGIC, b"PK\x05\x06", b"PK\x07\x08")

PipelineFactory = Callable[[SensorConfig, Params], Any]


class BadInput(ValueError):
    """Input that cannot be used; the message names the file / field and the problem (422)."""


class LiveUnavailable(RuntimeError):
    """The live pipeline of a session could not be built (frames are still stored)."""


class TooLarge(BadInput):
    """Input above a configured limit; the message names the limit setting (413)."""


class ParamsInvalid(ValueError):
    """Invalid params; ``errors`` is a list of {field, msg, type} with dotted field paths."""

    def __init__(self, errors: list[dict[str, Any]]):
        self.errors = errors
        super().__init__("; ".join(f"{e['field']}: {e['msg']}" for e in errors))


@dataclass(frozen=True)
class UploadFile:
    """One uploaded file: its client-side name (metadata only, never a path) and contents."""

    filename: str
    data: bytes


def default_sensor() -> SensorConfig:
    """The default sensor profile (Table I)."""
    return SensorConfig.model_validate({})


def _default_pipeline_factory(sensor: SensorConfig, params: Params) -> Any:
    from pipeline.runner import Pipeline

    return Pipeline(sensor, params)


def params_errors(exc: ValidationError, prefix: Sequence[str | int] = ()) -> list[dict[str, Any]]:
    """Pydantic errors as {field: 'detect.pats.red_min', msg, type}."""
    out = []
    for e in exc.errors():
        loc = [*prefix, *e.get("loc", ())]
        out.append(
            {
                "field": ".".join(str(p) for p in loc) or "params",
                "loc": list(loc),
                "msg": str(e.get("msg", "")),
                "type": str(e.get("type", "")),
            }
        )
    return out


@functools.lru_cache(maxsize=1)
def _shipped_lstm_settings() -> tuple[float, float]:
    """(horizon_s, max_gap_s) the shipped LSTM was trained with (read once, on first use)."""
    from pipeline.predict.lstm import LSTMPredictor

    pred = LSTMPredictor.load()
    return pred.horizon_s, pred.max_gap_s


def check_api_params(params: Params) -> Params:
    """Reject params fields that name server files (requests never choose paths), and
    predictor settings the shipped LSTM cannot run with (422, before any run starts)."""
    errs = []
    pp = params.predictor
    if pp.kind == "lstm":
        horizon, max_gap = _shipped_lstm_settings()
        for got, want, name in ((pp.horizon_s, horizon, "horizon_s"), (pp.max_gap_s, max_gap, "max_gap_s")):
            if abs(got - want) > 1e-9:
                errs.append(
                    {
                        "field": f"predictor.{name}",
                        "loc": ["predictor", name],
                        "msg": f"the shipped LSTM was trained with {name} = {want:g}; got {got:g} "
                        "(use that value, or predictor kind cv / kalman)",
                        "type": "value_error",
                    }
                )
    for value, loc, hint in (
        (params.detect.exclusion.mask_path, ["detect", "exclusion", "mask_path"], "use detect.exclusion.polygons_m"),
        (params.predictor.model_path, ["predictor", "model_path"], "leave null for the shipped model"),
    ):
        if value is not None:
            errs.append(
                {
                    "field": ".".join(loc),
                    "loc": loc,
                    "msg": f"file paths are not accepted over the API; {hint}",
                    "type": "value_error",
                }
            )
    if errs:
        raise ParamsInvalid(errs)
    return params


class _LayerCursor:
    """A pipeline positioned after some frame of a run, to serve pixel layers in order."""

    def __init__(self, pipeline: Any, first_index: int, session_id: int):
        self.pipeline = pipeline
        self.session_id = session_id
        self.next_index = first_index
        self.last: Any = None
        self.lock = threading.Lock()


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

    def __init__(self, svc: Services, job: Job, sid: int, rid: int, total: int, pipe: Any):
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


def sample_run_params() -> Params:
    """Params of a sample session's default run: the bundled ``tracking_tuned`` profile
    (simulator-tuned detection with blob splitting + the tuned kalman tracker,
    docs/tracking.md) with the package's default predictor."""
    from pipeline.detect.profiles import load_profile

    return load_profile("tracking_tuned")


def sample_run_fingerprint(params: Params | None = None) -> str:
    """What a sample's default run was made with: sha256 of its params (JSON; default
    `sample_run_params`) and of the shipped default model file. A data directory kept across an
    upgrade gets a new default run when this changes (the demo then shows the current settings
    and model)."""
    import hashlib

    from pipeline.predict.params import DEFAULT_MODEL_PATH

    p = sample_run_params() if params is None else params
    h = hashlib.sha256(p.model_dump_json().encode("utf-8"))
    if DEFAULT_MODEL_PATH.is_file():
        h.update(DEFAULT_MODEL_PATH.read_bytes())
    return h.hexdigest()


class Services:
    """Facade over the store, the frame cache, background jobs, live streams and the bus.

    Build with `Services.open(settings)`; call `start()` once (registers sample sessions,
    marks runs left unfinished by a previous process as failed) and `close()` at the end.
    """

    #: frames whose blur a batch run computes ahead, on its own thread
    BLUR_AHEAD = 4

    def __init__(
        self,
        settings: Settings,
        store: Store,
        bus: EventBus | None = None,
        pipeline_factory: PipelineFactory | None = None,
    ):
        self.settings = settings
        self.store = store
        self.bus = bus if bus is not None else EventBus()
        self.jobs = JobManager(settings.workers)
        self.cache = FrameCache(settings.cache_bytes)
        self._pipeline_factory = pipeline_factory or _default_pipeline_factory
        self._live: dict[int, LiveSession] = {}
        self._live_lock = threading.Lock()
        self._live_sinks: dict[int, list[Callable[[int, Frame, Any], None]]] = {}
        self._cursors: OrderedDict[int, _LayerCursor] = OrderedDict()
        self._cursors_lock = threading.Lock()
        self._closed = False
        self._memo_lock = threading.Lock()
        self._points_memo: OrderedDict[int, dict[int, list[dict[str, Any]]]] = OrderedDict()
        self._tracking_memo: dict[int, dict[str, Any]] = {}

    @classmethod
    def open(
        cls,
        settings: Settings,
        bus: EventBus | None = None,
        pipeline_factory: PipelineFactory | None = None,
    ) -> Services:
        """Open (creating and migrating) the database in ``settings.data_dir``."""
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        db = Database(settings.db_path())
        return cls(settings, Store(db, settings.data_dir), bus, pipeline_factory)

    def start(self) -> None:
        """Recover from the previous process, then register sample sessions.

        Batch runs left queued/running (crash or shutdown) are queued again under the same id
        when ``settings.resume_interrupted_runs`` (else marked failed); live runs left running
        are marked failed ("interrupted"): their stored results up to the stop are kept.
        """
        for row in self.store.unfinished_runs():
            rid, sid = int(row["id"]), int(row["session_id"])
            if row["kind"] == "batch" and self.settings.resume_interrupted_runs:
                self.store.reset_run(rid)
                params = Params.model_validate_json(row["params"])
                log.warning("resuming run %d interrupted by the last stop", rid)
                self.jobs.submit(rid, functools.partial(self._resume_job, sid=sid, params=params), BACKGROUND_PRIORITY)
            else:
                self.store.update_run(
                    rid, status="failed", error="interrupted: the server stopped during the run",
                    finished_at=time.time(),
                )
        if self.settings.register_samples and self.settings.samples_dir is not None:
            self.register_samples(self.settings.samples_dir, run=self.settings.sample_default_runs)
            self.register_profile_presets()
        if self._pipeline_factory is _default_pipeline_factory:
            # the first pipeline imports torch and loads the predictor, and the first frame pays
            # for lazy imports and first calls (~2-3 s in all): do it before the server accepts
            # anything. In the background, the first streamed frames of a fresh server waited
            # ~1.1 s for it (the only frames over 100 ms in a 4 x 4 Hz soak).
            self._warm_up()

    def _warm_up(self) -> None:
        t0 = time.perf_counter()
        try:
            sensor = default_sensor()
            pipe = self._pipeline_factory(sensor, Params())
            blank = np.zeros((sensor.height, sensor.width), dtype=np.uint8)
            for i in range(2):
                pipe.process(Frame(i, 0.25 * i, blank, "warm-up"))
        except Exception:  # noqa: BLE001 - the first real pipeline reports the problem
            log.warning("pipeline warm-up failed", exc_info=True)
        log.info("pipeline warm-up %.2f s", time.perf_counter() - t0)

    def _resume_job(self, job: Job, sid: int, params: Params) -> None:
        self._run_job(job, sid, params)

    def close(self) -> None:
        """Stop live sessions (their runs become 'done') and jobs (unfinished batch runs stay
        'queued' and resume on the next start), close the database."""
        if self._closed:
            return
        self._closed = True
        with self._live_lock:
            lives = list(self._live.values())
            self._live.clear()
        for live in lives:  # each returns once its worker has ended
            live.stop(drain=False)
            self.store.update_run(live.run_id, status="done", finished_at=time.time())
        self.jobs.shutdown()
        self.store.db.close()

    # ---- helpers ----------------------------------------------------------------------------
    def _sensor(self, sid: int) -> SensorConfig:
        return SensorConfig.model_validate_json(self.store.session_row(sid)["sensor"])

    def _session_out(self, row: Any) -> SessionOut:
        stats = self.store.session_stats(int(row["id"]))
        return SessionOut(
            id=int(row["id"]),
            name=str(row["name"]),
            source=str(row["source"]),
            sensor=SensorConfig.model_validate_json(row["sensor"]),
            created_at=float(row["created_at"]),
            **stats,
        )

    def _run_out(self, row: Any) -> RunOut:
        done, total = int(row["done"]), int(row["total"])
        return RunOut(
            id=int(row["id"]),
            session_id=int(row["session_id"]),
            kind=row["kind"],
            name=row["name"],
            status=row["status"],
            done=done,
            total=total,
            progress=(min(1.0, done / total) if total else (1.0 if row["status"] == "done" else 0.0)),
            params=json.loads(row["params"]),
            error=row["error"],
            timings=json.loads(row["timings"] or "{}"),
            created_at=float(row["created_at"]),
            started_at=row["started_at"],
            finished_at=row["finished_at"],
        )

    def _decode(self, data: bytes, label: str, sensor: SensorConfig) -> tuple[NDArray[np.uint8], list[str]]:
        if len(data) > self.settings.max_frame_bytes:
            raise TooLarge(
                f"{label}: {len(data)} bytes exceeds max_frame_bytes={self.settings.max_frame_bytes}"
            )
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", FrameConversionWarning)
            try:
                img = decode_png(data, label, sensor, self.settings.max_pixels)
            except FrameError as exc:
                raise BadInput(str(exc)) from exc
        notes = [str(w.message) for w in caught if issubclass(w.category, FrameConversionWarning)]
        return img, notes

    # ---- sessions ---------------------------------------------------------------------------
    def list_sessions(self) -> list[SessionOut]:
        """All sessions, oldest first."""
        return [self._session_out(r) for r in self.store.session_rows()]

    def get_session(self, sid: int) -> SessionOut:
        return self._session_out(self.store.session_row(sid))

    def find_session(self, name: str) -> SessionOut | None:
        """The session with this name, or None."""
        sid = self.store.session_id_by_name(name)
        return None if sid is None else self.get_session(sid)

    def create_session(
        self, name: str, sensor: SensorConfig | None = None, source: str = "api"
    ) -> SessionOut:
        """An empty session (frames come from the stream endpoints). 409 if the name is taken."""
        name = self._check_name(name)
        sensor = sensor or default_sensor()
        sid = self.store.create_session(name, sensor.model_dump_json(), source)
        out = self.get_session(sid)
        self.bus.emit("session_created", session_id=sid, session=out.model_dump(mode="json"))
        return out

    @staticmethod
    def _check_name(name: str) -> str:
        name = name.strip()
        if not name or len(name) > 200 or any(ord(c) < 32 for c in name):
            raise BadInput("name: 1-200 printable characters expected")
        return name

    def delete_session(self, sid: int, job_timeout_s: float = 30.0) -> None:
        """Delete a session, its frames (files), runs and labels.

        Holds the session's frame lock throughout, so no streamed frame is added and no live
        run is started meanwhile. Queued batch runs are dropped from the queue, running ones
        cancelled; if they have not all stopped within ``job_timeout_s`` (one deadline) ->
        `Conflict` and nothing is deleted. Then the live run is stopped.
        """
        self.store.session_row(sid)
        with self.store.frame_lock(sid):
            running = []
            for row in self.store.run_rows(sid):
                rid = int(row["id"])
                if not self.jobs.discard(rid) and self.jobs.cancel(rid):
                    running.append(rid)
            deadline = time.monotonic() + job_timeout_s
            for rid in running:
                try:  # a failure is the run's own record
                    self.jobs.wait(rid, timeout=max(0.0, deadline - time.monotonic()))
                except concurrent.futures.TimeoutError as exc:
                    raise Conflict(
                        f"session {sid}: run {rid} did not stop within {job_timeout_s:g} s "
                        "after cancel; nothing was deleted, try again"
                    ) from exc
            self._stop_live(sid, drain=False)
            with self._cursors_lock:
                for rid in [r for r, c in self._cursors.items() if c.session_id == sid]:
                    self._cursors.pop(rid, None)
            self.cache.drop(sid)
            self.store.delete_session(sid)
        self.bus.emit("session_deleted", session_id=sid)

    # ---- uploads ----------------------------------------------------------------------------
    def import_upload(
        self,
        name: str,
        files: Sequence[UploadFile],
        sensor: SensorConfig | None = None,
        upload_id: str | None = None,
    ) -> UploadOut:
        """Create a session from one zip of PNGs or several PNG files.

        Everything is validated before anything is stored (a bad file -> `BadInput` naming it,
        no session created). A zip may also hold ``session.json`` (with "sensor") and
        ``ground_truth.csv``. Progress: ``upload_progress`` events {upload_id, stage, done,
        total} on the bus.
        """
        upload_id = upload_id or uuid.uuid4().hex[:12]
        name = self._check_name(name)
        if self.store.session_id_by_name(name) is not None:
            raise Conflict(f"a session named {name!r} already exists")
        if not files:
            raise BadInput("files: no files uploaded; send one zip or PNG files in field 'files'")
        total_bytes = sum(len(f.data) for f in files)
        if total_bytes > self.settings.max_upload_bytes:
            raise TooLarge(
                f"upload of {total_bytes} bytes exceeds max_upload_bytes={self.settings.max_upload_bytes}"
            )
        # (frame name, bytes, label naming it in messages: the file, or "<zip>:<member path>")
        members: list[tuple[str, bytes, str]] = []
        gt_text: str | None = None
        gt_label = "ground_truth.csv"
        zip_sensor: SensorConfig | None = None
        zips = [f for f in files if f.data[:4] in ZIP_STARTS]
        fake = next(
            (f for f in files if f.filename.lower().endswith(".zip") and all(f is not z for z in zips)), None
        )
        if fake is not None:
            raise BadInput(
                f"{fake.filename}: not a zip file (it does not start with a zip header, first bytes "
                f"{fake.data[:8]!r}); upload a zip of PNG frames or the PNG files themselves"
            )
        if zips and len(files) > 1:
            raise BadInput(
                f"files: {zips[0].filename} is a zip; a zip must be uploaded alone "
                f"(send one zip, or PNG files, in field 'files'; this upload has {len(files)} files)"
            )
        if zips:
            members, gt_text, zip_sensor, gt_label = self._read_zip(files[0])
        else:
            for f in files:
                base = PurePosixPath(f.filename.replace("\\", "/")).name or "unnamed.png"
                members.append((base, f.data, base))
        if not members:
            if zips:
                raise BadInput(f"{files[0].filename}: the zip holds no .png frames (a session needs at least one)")
            raise BadInput(f"{files[0].filename}: no .png frames found")
        if len(members) > self.settings.max_frames_per_session:
            raise TooLarge(
                f"{len(members)} frames exceed max_frames_per_session={self.settings.max_frames_per_session}"
            )
        names = [m[0] for m in members]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise BadInput(f"duplicate frame names: {', '.join(dupes[:5])}")
        cfg = sensor or zip_sensor or default_sensor()
        try:  # refuses mixed names and two frames at one time (names differing in case only)
            ordered, times, stamps = frame_times(names, cfg)
        except FrameError as exc:
            raise BadInput(str(exc)) from exc
        by_name = {m[0]: m for m in members}
        decoded: list[tuple[str, float, datetime | None, bytes, NDArray[np.uint8]]] = []
        notes: list[str] = []
        n = len(ordered)
        for i, (fname, t, ts) in enumerate(zip(ordered, times, stamps, strict=True)):
            _, data, label = by_name[fname]
            img, w = self._decode(data, label, cfg)
            if w:
                notes.extend(w)
                data = encode_png(img)
            decoded.append((fname, t, ts, data, img))
            if i % 25 == 0 or i == n - 1:
                self.bus.emit("upload_progress", upload_id=upload_id, stage="validating", done=i + 1, total=n)
        gt_rows = self._parse_ground_truth(gt_text, gt_label) if gt_text is not None else []

        sid = self.store.create_session(name, cfg.model_dump_json(), "upload")
        lock = self.store.frame_lock(sid)
        lock.acquire()  # no streamed frame may take an index while the upload is stored
        try:
            rows = []
            frames = []
            for i, (fname, t, ts, data, img) in enumerate(decoded):
                self.store.write_frame_file(sid, i, data)
                rows.append((i, t, fname, ts.isoformat() if ts else None, len(data)))
                frames.append(Frame(index=i, t=t, image=img, name=fname, timestamp=ts))
                if i % 25 == 0 or i == n - 1:
                    self.bus.emit(
                        "upload_progress", session_id=sid, upload_id=upload_id, stage="storing",
                        done=i + 1, total=n,
                    )
            self.store.add_frames_bulk(sid, rows)
            if stamps and stamps[0] is not None:
                self.store.set_session_field(sid, "t0", stamps[0].isoformat())
            if gt_rows:
                self.store.add_ground_truth(sid, gt_rows)
        except BaseException:
            self.store.delete_session(sid)
            raise
        finally:
            lock.release()
        self.cache.put(sid, frames)
        out = self.get_session(sid)
        self.bus.emit("session_created", session_id=sid, session=out.model_dump(mode="json"))
        self.bus.emit("upload_progress", session_id=sid, upload_id=upload_id, stage="done", done=n, total=n)
        return UploadOut(upload_id=upload_id, session=out, warnings=notes[:100])

    def _read_zip(
        self, f: UploadFile
    ) -> tuple[list[tuple[str, bytes, str]], str | None, SensorConfig | None, str]:
        """PNG members as (base name, bytes, "<zip name>:<member path>" for messages, as the
        CLI's `ZipSource` names them), ``ground_truth.csv`` text, ``session.json``'s sensor and
        the ground truth's label for messages (``<zip name>:<member path>``)."""
        try:
            zf = zipfile.ZipFile(io.BytesIO(f.data))
        except zipfile.BadZipFile as exc:
            raise BadInput(f"{f.filename}: not a readable zip file ({exc})") from exc
        with zf:
            infos = [i for i in zf.infolist() if not i.is_dir()]
            if len(infos) > self.settings.max_zip_members:
                raise TooLarge(
                    f"{f.filename}: {len(infos)} members exceed max_zip_members={self.settings.max_zip_members}"
                )
            declared = sum(i.file_size for i in infos)
            if declared > self.settings.max_zip_uncompressed_bytes:
                raise TooLarge(
                    f"{f.filename}: {declared} bytes uncompressed exceed "
                    f"max_zip_uncompressed_bytes={self.settings.max_zip_uncompressed_bytes}"
                )
            members: list[tuple[str, bytes, str]] = []
            gt_text: str | None = None
            gt_label = f"{f.filename}:ground_truth.csv"
            sensor: SensorConfig | None = None
            budget = self.settings.max_zip_uncompressed_bytes
            for info in infos:
                raw = info.filename
                p = PurePosixPath(raw.replace("\\", "/"))
                if raw.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", raw) or ".." in p.parts:
                    raise BadInput(f"{f.filename}: member {raw!r} has an absolute or parent path")
                base = p.name
                if base.startswith(".") or "__MACOSX" in p.parts:
                    continue
                low = base.lower()
                if not (low.endswith(".png") or low in ("ground_truth.csv", "session.json")):
                    continue
                data = self._read_member(zf, info, budget, f.filename)
                budget -= len(data)
                if low.endswith(".png"):
                    members.append((base, data, f"{f.filename}:{raw}"))
                elif low == "ground_truth.csv":
                    gt_text = data.decode("utf-8", errors="replace")
                    gt_label = f"{f.filename}:{raw}"
                else:
                    sensor = self._sensor_from_json(data, f"{f.filename}:{raw}")
            return members, gt_text, sensor, gt_label

    def _read_member(self, zf: zipfile.ZipFile, info: zipfile.ZipInfo, budget: int, label: str) -> bytes:
        limit = min(budget, self.settings.max_frame_bytes * 4)
        try:
            with zf.open(info) as fh:
                data = fh.read(limit + 1)
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError) as exc:
            # corrupt data, a size that lies, an unsupported method or an encrypted member
            raise BadInput(f"{label}: member {info.filename!r} cannot be read ({exc})") from exc
        if len(data) > limit:
            raise TooLarge(
                f"{label}: member {info.filename!r} decompresses beyond the limits "
                f"(max_zip_uncompressed_bytes / max_frame_bytes)"
            )
        return data

    @staticmethod
    def _sensor_from_json(data: bytes, label: str) -> SensorConfig | None:
        try:
            meta = json.loads(data.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise BadInput(f"{label}: not valid JSON ({exc})") from exc
        s = meta.get("sensor") if isinstance(meta, dict) else None
        if s is None:
            return None
        try:
            return SensorConfig.model_validate(s)
        except ArithmeticError as exc:
            raise BadInput(f"{label}: invalid sensor: geometry out of range ({exc})") from exc
        except ValidationError as exc:
            raise BadInput(f"{label}: invalid {describe_validation(exc, 'sensor')}") from exc

    @staticmethod
    def _parse_ground_truth(
        text: str, label: str = "ground_truth.csv"
    ) -> list[tuple[int, float, int, float, float, float, float, int]]:
        """Rows of a ground-truth CSV; errors name ``label`` (the file: ``<zip>:<member>`` in an
        upload, the path of a sample's file) and the line."""
        reader = csv.DictReader(io.StringIO(text))
        missing = [c for c in GT_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise BadInput(f"{label}: missing columns {', '.join(missing)} (expected {','.join(GT_COLUMNS)})")
        rows = []
        for n, r in enumerate(reader, start=2):
            try:
                vals = (
                    int(r["frame"]), float(r["t"]), int(r["id"]), float(r["x"]), float(r["y"]),
                    float(r["vx"]), float(r["vy"]), int(float(r["visible"])),
                )
            except (TypeError, ValueError) as exc:
                raise BadInput(f"{label} line {n}: {exc}") from exc
            if not all(math.isfinite(v) for v in vals):
                raise BadInput(f"{label} line {n}: non-finite value")
            rows.append(vals)
        return rows

    # ---- sample sessions --------------------------------------------------------------------
    def register_samples(self, samples_dir: Path, run: bool = True) -> list[int]:
        """Register each ``<samples_dir>/<name>/frames/`` folder once (remembered by folder
        name, so a deleted sample stays deleted); frames are hard-linked or copied in. Starts a
        default run for each new one when ``run``, and a fresh one for an already registered
        sample whose default run was made with other settings or another default model
        (`sample_run_fingerprint`; the old runs are kept). Returns the new session ids."""
        root = Path(samples_dir)
        if not root.is_dir():
            return []
        new: list[int] = []
        params = sample_run_params() if run else None
        fingerprint = sample_run_fingerprint(params) if params is not None else ""
        for folder in sorted(p for p in root.iterdir() if (p / "frames").is_dir()):
            key = f"sample:{folder.name}"
            known = self.store.get_meta(key)
            if known is not None:
                if params is not None:
                    self._refresh_sample_run(folder.name, known, params, fingerprint)
                continue
            if not self._sample_complete(folder):
                continue
            try:
                sid = self._register_sample(folder)
            except (BadInput, FrameError, OSError, ValueError) as exc:
                log.warning("sample session %s not registered: %s", folder, exc)
                continue
            self.store.set_meta(key, str(sid))
            new.append(sid)
            if params is not None and self.store.frame_count(sid):
                self._queue_sample_run(sid, folder.name, params, fingerprint)
        return new

    def _queue_sample_run(self, sid: int, name: str, params: Params, fingerprint: str) -> None:
        """The sample's run named ``default`` (the demo shows the recommended settings: the
        tuned detection + tracker profile), and what it was made with (``fingerprint``)."""
        self.create_run(sid, params=params, name="default", priority=BACKGROUND_PRIORITY)
        self.store.set_meta(f"sample-run:{name}", fingerprint)

    def _refresh_sample_run(self, name: str, known: str, params: Params, fingerprint: str) -> None:
        """A new default run for a registered sample (session id ``known``) whose default run
        is out of date (its fingerprint differs from ``fingerprint``), or whose newest default
        run failed (one new attempt per start; a run the user cancelled is left alone)."""
        up_to_date = self.store.get_meta(f"sample-run:{name}") == fingerprint
        try:
            sid = int(known)
            self.store.session_row(sid)
        except (ValueError, NotFound):
            return  # the sample's session was deleted: it stays deleted
        if not self.store.frame_count(sid):
            return
        if up_to_date:
            defaults = [r for r in self.store.run_rows(sid) if r["name"] == "default"]
            if not defaults or str(defaults[-1]["status"]) != "failed":
                return
            log.info("sample %s: its default run failed (%s), trying again", name, defaults[-1]["error"])
        else:
            for row in self.store.unfinished_runs():
                # an out-of-date default run resumed by `start` is replaced, not run twice over
                if int(row["session_id"]) == sid and row["name"] == "default":
                    self.jobs.cancel(int(row["id"]))
            log.info("sample %s: default run out of date, starting a new one", name)
        self._queue_sample_run(sid, name, params, fingerprint)

    def register_profile_presets(self) -> list[str]:
        """Offer each bundled parameter profile (``pipeline/profiles/*.json``, e.g. the tuned
        tracking profile) as a preset of the same name, once (remembered, so a deleted or
        edited preset is left alone). Returns the names added."""
        from pipeline.detect.profiles import list_profiles, load_profile

        added: list[str] = []
        for name in list_profiles():
            key = f"profile-preset:{name}"
            if self.store.get_meta(key) is not None:
                continue
            self.store.put_preset(name, load_profile(name).model_dump_json())
            self.store.set_meta(key, name)
            self.bus.emit("preset_changed", name=name, deleted=False)
            added.append(name)
        return added

    @staticmethod
    def _sample_complete(folder: Path) -> bool:
        """False while a sample is still being written (fewer PNGs than session.json "frames")."""
        meta_file = folder / "session.json"
        try:
            meta = json.loads(meta_file.read_text(encoding="utf-8")) if meta_file.is_file() else {}
        except (OSError, ValueError):
            return False
        want = meta.get("frames") if isinstance(meta, dict) else None
        if not isinstance(want, int):
            return True
        have = sum(1 for p in (folder / "frames").iterdir() if p.suffix.lower() == ".png")
        if have < want:
            log.warning("sample %s has %d of %d frames; not registered yet", folder.name, have, want)
            return False
        return True

    def _register_sample(self, folder: Path) -> int:
        sensor = default_sensor()
        meta_file = folder / "session.json"
        if meta_file.is_file():
            sensor = self._sensor_from_json(meta_file.read_bytes(), str(meta_file)) or sensor
        names = [p.name for p in (folder / "frames").iterdir() if p.suffix.lower() == ".png"]
        if not names:
            raise BadInput(f"{folder}: no frames")
        ordered, times, stamps = frame_times(names, sensor)
        first = (folder / "frames" / ordered[0]).read_bytes()
        w, h, _, _ = png_dimensions(first, ordered[0])
        if (w, h) != (sensor.width, sensor.height):
            raise BadInput(f"{folder}: frames are {w} x {h}, sensor expects {sensor.width} x {sensor.height}")
        gt = folder / "ground_truth.csv"
        gt_rows = self._parse_ground_truth(gt.read_text(encoding="utf-8"), str(gt)) if gt.is_file() else []
        name = folder.name
        if self.store.session_id_by_name(name) is not None:
            name = f"{folder.name} (sample)"
        sid = self.store.create_session(name, sensor.model_dump_json(), f"sample:{folder.name}")
        rows = []
        for i, (fname, t, ts) in enumerate(zip(ordered, times, stamps, strict=True)):
            src = folder / "frames" / fname
            nbytes = src.stat().st_size
            self._link_frame(sid, i, src)
            rows.append((i, t, fname, ts.isoformat() if ts else None, nbytes))
        self.store.add_frames_bulk(sid, rows)
        if stamps and stamps[0] is not None:
            self.store.set_session_field(sid, "t0", stamps[0].isoformat())
        if gt_rows:
            self.store.add_ground_truth(sid, gt_rows)
        self.bus.emit("session_created", session_id=sid, session=self.get_session(sid).model_dump(mode="json"))
        return sid

    def _link_frame(self, sid: int, index: int, src: Path) -> None:
        dst = self.store.frame_path(sid, index)
        dst.parent.mkdir(parents=True, exist_ok=True)
        if dst.exists():
            dst.unlink()
        try:
            os.link(src, dst)
        except OSError:
            shutil.copyfile(src, dst)

    # ---- frames -----------------------------------------------------------------------------
    def frames_info(self, sid: int) -> FramesInfo:
        """Count, times (s) and stored file names of a session's frames."""
        self.store.session_row(sid)
        rows = self.store.frame_rows(sid)
        return FramesInfo(session_id=sid, count=len(rows), times=[r.t for r in rows], names=[r.name for r in rows])

    def ground_truth(self, sid: int) -> list[dict[str, Any]]:
        """The session's ground-truth rows {frame, t, id, x, y, vx, vy, visible} ([] if none)."""
        self.store.session_row(sid)
        return [dict(r) for r in self.store.ground_truth(sid)]

    def frame_png(self, sid: int, index: int) -> bytes:
        """The stored PNG bytes of one frame."""
        self.store.session_row(sid)
        return self.store.read_frame(sid, index)

    def session_frames(self, sid: int) -> list[Frame]:
        """All decoded frames of a session (from the in-memory cache; loads on a miss)."""
        sensor = self._sensor(sid)

        def one(r: FrameRow) -> Frame:
            data = self.store.read_frame(sid, r.index)
            img, _ = self._decode(data, f"session {sid} frame {r.index}", sensor)
            ts = datetime.fromisoformat(r.timestamp) if r.timestamp else None
            return Frame(index=r.index, t=r.t, image=img, name=r.name, timestamp=ts)

        def load() -> list[Frame]:
            # PNG decoding releases the GIL: decode on a few threads, keep index order
            with ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1)) as pool:
                return list(pool.map(one, self.store.frame_rows(sid)))

        return self.cache.get(sid, load)

    def frame_image(self, sid: int, index: int) -> NDArray[np.uint8]:
        """One decoded frame, (H, W) uint8."""
        frames = self.session_frames(sid)
        if not 0 <= index < len(frames):
            raise NotFound(f"frame {index} of session {sid} not found")
        return frames[index].image

    def add_frame(
        self,
        sid: int,
        data: bytes,
        t: float | None = None,
        name: str | None = None,
        timestamp: datetime | None = None,
        wait: bool = False,
        timeout: float = 30.0,
        arrived: float | None = None,
    ) -> FrameStored:
        """Store one streamed PNG frame durably, then queue it for the live pipeline.

        Time, in order of precedence: ``t`` (s since the session's first frame), ``timestamp``
        or a sensor-style ``name`` (``[YYYY-MM-DD HH-MM-SS-mmm].png``, relative to the
        session's first timestamp), else the previous frame's t + 1/frame_rate. Times must
        increase (`Conflict` otherwise). With ``wait`` the result is returned too. ``arrived``
        (`time.perf_counter`) is when the frame reached the server, if earlier than this call
        (the latency of its results is counted from there).
        """
        arrived = time.perf_counter() if arrived is None else arrived
        sensor = self._sensor(sid)
        label = name or "frame"
        img, notes = self._decode(data, label, sensor)
        if notes:
            data = encode_png(img)
        if t is not None and not math.isfinite(t):
            raise BadInput("t: must be a finite number of seconds")
        ts = timestamp or (parse_sensor_timestamp(name) if name else None)
        if ts is not None and ts.tzinfo is not None:  # compare as naive UTC
            ts = ts.astimezone(UTC).replace(tzinfo=None)
        with self.store.frame_lock(sid):
            row = self.store.session_row(sid)
            last = self.store.last_frame(sid)
            count = 0 if last is None else last.index + 1
            if count >= self.settings.max_frames_per_session:
                raise TooLarge(
                    f"session {sid} holds {count} frames: max_frames_per_session="
                    f"{self.settings.max_frames_per_session}"
                )
            if t is None and ts is not None:
                t0s = row["t0"]
                if t0s is None:
                    t0 = ts if last is None else ts - timedelta(seconds=last.t + sensor.frame_interval)
                    self.store.set_session_field(sid, "t0", t0.isoformat())
                else:
                    t0 = datetime.fromisoformat(t0s)
                t = (ts - t0).total_seconds()
            if t is None:
                t = 0.0 if last is None else last.t + sensor.frame_interval
            if last is not None and t <= last.t:
                raise Conflict(
                    f"frame time t={t:.6g} s is not after the last frame's t={last.t:.6g} s "
                    f"(frame {last.index}); times must increase"
                )
            if last is None and t < 0:
                raise BadInput(f"t: {t} s is negative")
            fname = PurePosixPath(name.replace("\\", "/")).name if name else f"{count}.png"
            index = self.store.add_frame(
                sid, data, t, fname[:200], ts.isoformat() if ts else None, index=count
            )
            frame = Frame(index=index, t=t, image=img, name=fname, timestamp=ts)
            self.cache.append(sid, frame)
            self.bus.emit("frame_stored", session_id=sid, index=index, t=t, name=fname)
            # queued under the frame lock, so two producers' frames reach the live pipeline in
            # index order
            pending: Pending | None = None
            try:
                pending = self._live_session(sid, sensor).submit(frame, arrived)
            except (LiveUnavailable, LiveQueueFull) as exc:  # stored; a batch run can process it later
                notes.append(str(exc))
        result = None
        if pending is not None:
            if wait:
                if not pending.done.wait(timeout):
                    notes.append(f"frame {index}: not processed within {timeout:g} s (live backlog)")
                elif pending.error is not None:
                    notes.append(f"frame {index}: processing failed: {pending.error}")
                else:
                    result = pending.result
        return FrameStored(
            session_id=sid, index=index, t=t, name=fname, warnings=notes,
            result=FrameResultOut.model_validate(result) if result is not None else None,
        )

    # ---- live -------------------------------------------------------------------------------
    def _live_params(self, sid: int) -> Params:
        raw = self.store.session_row(sid)["live_params"]
        return Params.model_validate_json(raw) if raw else Params()

    def _live_session(self, sid: int, sensor: SensorConfig) -> LiveSession:
        with self._live_lock:
            live = self._live.get(sid)
            if live is not None:
                return live
            params = self._live_params(sid)
            try:
                pipe = self._pipeline_factory(sensor, params)
            except Exception as exc:  # noqa: BLE001 - e.g. a predictor model that cannot load
                log.exception("live pipeline of session %d cannot start", sid)
                raise LiveUnavailable(
                    f"live processing unavailable ({type(exc).__name__}: {exc}); the frame is stored"
                ) from exc
            # total = frames this live run has received (it grows with the stream: the live
            # worker writes it with each commit), done = those processed
            rid = self.store.create_run(
                sid, "live", params.model_dump_json(), total=0, name="live", status="running"
            )
            self.store.update_run(rid, started_at=time.time())
            live = LiveSession(
                sid, rid, pipe, self.store, self.bus, self.settings.live_queue_frames,
                on_result=functools.partial(self._live_result, sid),
            )
            self._live[sid] = live
        self.bus.emit("run_created", session_id=sid, run_id=rid, run=self.get_run(rid).model_dump(mode="json"))
        return live

    def _live_result(self, sid: int, rid: int, frame: Frame, result: Any) -> None:
        with self._live_lock:
            sinks = list(self._live_sinks.get(sid, ()))
        for fn in sinks:
            fn(rid, frame, result)

    def subscribe_live_results(self, sid: int, fn: Callable[[int, Frame, Any], None]) -> Callable[[], None]:
        """Call ``fn(run_id, Frame, FrameResult)`` (decoded image; pixel layers) for each frame the session's
        live pipeline processes in this process, on the live worker's thread after the frame's
        ``frame_processed`` event: keep it short (queue it). Returns the unsubscribe function."""
        with self._live_lock:
            self._live_sinks.setdefault(sid, []).append(fn)

        def unsubscribe() -> None:
            with self._live_lock:
                sinks = self._live_sinks.get(sid, [])
                if fn in sinks:
                    sinks.remove(fn)
                if not sinks:
                    self._live_sinks.pop(sid, None)

        return unsubscribe

    def live_params(self, sid: int) -> Params:
        """Params of the session's live pipeline (defaults until set)."""
        return self._live_params(sid)

    def live_run_id(self, sid: int) -> int | None:
        """The run receiving this session's streamed results in this process, if any."""
        with self._live_lock:
            live = self._live.get(sid)
        return None if live is None else live.run_id

    def set_live_params(self, sid: int, params: Params) -> None:
        """Params for the session's live pipeline; the current live run (if any) is finished
        and the next streamed frame starts a new one."""
        check_api_params(params)
        # under the frame lock, so no frame is being queued to the old pipeline meanwhile
        with self.store.frame_lock(sid):
            self.store.set_session_field(sid, "live_params", params.model_dump_json())
            live = self._stop_live(sid, drain=False)  # queued frames get frame_failed (stored)
        if live is not None:
            self._live_run_done(sid, live.run_id)

    def _stop_live(self, sid: int, drain: bool, rid: int | None = None) -> LiveSession | None:
        """Take the session's live pipeline out (only if it runs ``rid``, when given) and stop
        it (`LiveSession.stop`); the caller holds the session's frame lock, so no frame is
        queued to it meanwhile. Returns the stopped session, or None when there was none."""
        with self._live_lock:
            live = self._live.get(sid)
            if live is None or (rid is not None and live.run_id != rid):
                return None
            self._live.pop(sid)
        live.stop(drain=drain)
        return live

    def _live_run_done(self, sid: int, rid: int) -> None:
        """Record a stopped live run as done and tell viewers (``run_done``)."""
        self.store.update_run(rid, status="done", finished_at=time.time())
        self.bus.emit("run_done", session_id=sid, run_id=rid, run=self.get_run(rid).model_dump(mode="json"))

    def live_backlog(self) -> int:
        """Streamed frames waiting for the live pipelines (all sessions; the dashboard's drawing
        waits while there are any)."""
        with self._live_lock:
            lives = list(self._live.values())
        return sum(live.backlog for live in lives)

    def live_cpu_ms(self, sid: int) -> list[float]:
        """CPU time (ms) the live worker spent per frame (pipeline + result row) in this process."""
        with self._live_lock:
            live = self._live.get(sid)
        return [] if live is None else list(live.cpu_ms)

    def live_latencies_ms(self, sid: int) -> list[float]:
        """Arrival-to-result latencies (ms) of the frames processed live in this process."""
        with self._live_lock:
            live = self._live.get(sid)
        return [] if live is None else list(live.latencies_ms)

    # ---- params & presets -------------------------------------------------------------------
    @staticmethod
    def default_params() -> Params:
        return Params()

    @staticmethod
    def params_schema() -> dict[str, Any]:
        return Params.model_json_schema()

    @staticmethod
    def validate_params(data: Any) -> Params:
        """Validate a (possibly partial) params mapping; `ParamsInvalid` names each bad field."""
        try:
            params = Params.model_validate(data)
        except ValidationError as exc:
            raise ParamsInvalid(params_errors(exc)) from exc
        return check_api_params(params)

    def _preset_out(self, row: Any) -> PresetOut:
        return PresetOut(
            name=row["name"], params=json.loads(row["params"]),
            created_at=row["created_at"], updated_at=row["updated_at"],
        )

    def list_presets(self) -> list[PresetOut]:
        return [self._preset_out(r) for r in self.store.preset_rows()]

    def get_preset(self, name: str) -> PresetOut:
        return self._preset_out(self.store.preset_row(name))

    def put_preset(self, name: str, params: Params) -> PresetOut:
        """Create or replace a named preset (names: letters, digits, space _ . -; <= 64)."""
        if not PRESET_NAME_RE.match(name):
            raise BadInput(f"preset name {name!r}: use 1-64 letters, digits, space, _ . - (starting with a letter or digit)")
        check_api_params(params)
        self.store.put_preset(name, params.model_dump_json())
        self.bus.emit("preset_changed", name=name, deleted=False)
        return self.get_preset(name)

    def delete_preset(self, name: str) -> None:
        self.store.delete_preset(name)
        self.bus.emit("preset_changed", name=name, deleted=True)

    # ---- runs -------------------------------------------------------------------------------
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

    def get_run(self, rid: int) -> RunOut:
        out = self._run_out(self.store.run_row(rid))
        job = self.jobs.get(rid)
        if job is not None and out.status == "running" and job.done > out.done:
            out = out.model_copy(update={"done": job.done, "progress": job.done / max(1, job.total)})
        return out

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

    # ---- tracks & exports -------------------------------------------------------------------
    def _finished(self, rid: int) -> bool:
        row = self.store.run_row(rid)
        return str(row["status"]) in ("done", "failed", "cancelled")

    def _points(self, rid: int) -> dict[int, list[dict[str, Any]]]:
        """Track rows of a run (cached once the run has finished: its results are final)."""
        with self._memo_lock:
            hit = self._points_memo.get(rid)
            if hit is not None:
                self._points_memo.move_to_end(rid)
                return hit
        finished = self._finished(rid)
        pts = R.track_points(self.store.run_frames(rid))
        if finished:
            with self._memo_lock:
                self._points_memo[rid] = pts
                while len(self._points_memo) > 16:
                    self._points_memo.popitem(last=False)
        return pts

    def _labels_map(self, rid: int) -> dict[int, str]:
        return {int(r["track_id"]): str(r["label"]) for r in self.store.current_labels(rid)}

    def tracks(self, rid: int, points: bool = True) -> TracksOut:
        """Every track of a run with its label and (optionally) its rows."""
        self.store.run_row(rid)
        summaries = R.track_summaries(self._points(rid), self._labels_map(rid), with_points=points)
        return TracksOut.model_validate({"run_id": rid, "tracks": summaries})

    def tracks_csv(self, rid: int) -> str:
        """All track rows: t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s."""
        self.store.run_row(rid)
        return R.tracks_csv(self._points(rid))

    def _dataset(self, rid: int, track_ids: Iterable[int] | None = None) -> list[dict[str, Any]]:
        row = self.store.run_row(rid)
        sensor = self._sensor(int(row["session_id"]))
        pts = self._points(rid)
        if track_ids is None:
            labels = self._labels_map(rid)
            track_ids = [t for t, lab in labels.items() if lab == "pedestrian" and t in pts]
        return R.dataset_rows(pts, track_ids, sensor.frame_interval)

    def export_csv(self, rid: int) -> str:
        """Pedestrian-labelled tracks as a trajectory dataset
        (t,id,x,y,vx,vy,x_025s,y_025s,x_1s,y_1s), for ``python -m pipeline train --init``."""
        return R.dataset_csv(self._dataset(rid))

    # ---- labels -----------------------------------------------------------------------------
    def _track_ids(self, rid: int) -> set[int]:
        return set(self._points(rid))

    def labelled_runs(self, sid: int) -> dict[int, int]:
        """Run id -> number of labelled tracks, for the runs of session ``sid`` that have labels
        (one query; raises `NotFound` for an unknown session)."""
        self.store.session_row(sid)
        return self.store.labelled_track_counts(sid)

    def labels(self, rid: int, history: bool = False) -> LabelsOut:
        self.store.run_row(rid)
        cur = [LabelOut(track_id=r["track_id"], label=r["label"], changed_at=r["changed_at"]) for r in self.store.current_labels(rid)]
        hist = (
            [LabelOut(track_id=r["track_id"], label=r["label"], changed_at=r["changed_at"]) for r in self.store.label_history(rid)]
            if history
            else None
        )
        return LabelsOut(run_id=rid, labels=cur, history=hist)

    def set_label(self, rid: int, track_id: int, label: str) -> LabelOut:
        """Label one track of a run (pedestrian / noise / unsure); history is kept."""
        out = self.set_labels(rid, {track_id: label})
        return next(lab for lab in out.labels if lab.track_id == track_id)

    def set_labels(self, rid: int, labels: Mapping[int, str]) -> LabelsOut:
        """Label several tracks at once (all or nothing)."""
        row = self.store.run_row(rid)
        known = self._track_ids(rid)
        for tid, lab in labels.items():
            if lab not in LABELS:
                raise BadInput(f"label {lab!r} for track {tid}: expected one of {', '.join(LABELS)}")
            if int(tid) not in known:
                raise NotFound(f"track {tid} not found in run {rid}")
        now = self.store.set_labels(rid, int(row["session_id"]), {int(k): v for k, v in labels.items()})
        for tid, lab in labels.items():
            self.bus.emit(
                "label_changed", session_id=int(row["session_id"]), run_id=rid,
                track_id=int(tid), label=lab, changed_at=now,
            )
        return self.labels(rid)

    # ---- metrics ----------------------------------------------------------------------------
    def metrics(self, rid: int) -> MetricsOut:
        """Label counts, tracking metrics vs ground truth (if any), prediction scores on
        pedestrian-labelled tracks (the run's online predictions and cv / kalman baselines)."""
        row = self.store.run_row(rid)
        sid = int(row["session_id"])
        sensor = self._sensor(sid)
        pts = self._points(rid)
        labels = {t: lab for t, lab in self._labels_map(rid).items() if t in pts}
        n = {k: sum(1 for v in labels.values() if v == k) for k in LABELS}
        pn = n["pedestrian"] + n["noise"]
        counts = LabelCounts(
            tracks=len(pts), labelled=len(labels), pedestrian=n["pedestrian"], noise=n["noise"],
            unsure=n["unsure"], unlabelled=len(pts) - len(labels),
            noise_id_share=(n["noise"] / pn) if pn else None,
        )
        tracking, tracking_note = self._tracking_metrics(sid, rid, sensor)
        prediction, prediction_note = self._prediction_metrics(rid, pts, labels, sensor)
        return MetricsOut(
            run_id=rid, counts=counts, tracking=tracking, tracking_note=tracking_note,
            prediction=prediction, prediction_note=prediction_note,
        )

    def _tracking_metrics(self, sid: int, rid: int, sensor: SensorConfig) -> tuple[dict[str, Any] | None, str | None]:
        gt = self.store.ground_truth(sid)
        if not gt:
            return None, "no ground truth for this session"
        try:
            from app.metrics import tracking_metrics
        except ImportError as exc:  # pragma: no cover - depends on pipeline.metrics landing
            return None, f"tracking metrics unavailable: {exc}"
        with self._memo_lock:
            if rid in self._tracking_memo:
                return self._tracking_memo[rid], None
        finished = self._finished(rid)
        try:
            scores = tracking_metrics([dict(r) for r in gt], self.store.run_frames(rid), sensor)
        except ImportError as exc:
            return None, f"tracking metrics unavailable: {exc}"
        if finished:
            with self._memo_lock:
                self._tracking_memo[rid] = scores
                if len(self._tracking_memo) > 64:
                    self._tracking_memo.pop(next(iter(self._tracking_memo)))
        return scores, None

    def _prediction_metrics(
        self,
        rid: int,
        pts: Mapping[int, list[dict[str, Any]]],
        labels: Mapping[int, str],
        sensor: SensorConfig,
    ) -> tuple[dict[str, PredictionScore] | None, str | None]:
        peds = [t for t, lab in labels.items() if lab == "pedestrian"]
        if not peds:
            return None, "label tracks as pedestrian to score predictions"
        rows = R.dataset_rows(pts, peds, sensor.frame_interval)
        target = [r for r in rows if r["x_1s"] is not None]
        if not target:
            return None, "no pedestrian rows with a +1 s position in the same gap-free track"
        out: dict[str, PredictionScore] = {}
        online = [
            math.hypot(r["x_pred_1s"] - r["x_1s"], r["y_pred_1s"] - r["y_1s"])
            for r in target
            if r["x_pred_1s"] is not None
        ]
        out["online"] = _score(online)
        try:
            from app.metrics import baseline_errors
        except ImportError:  # pragma: no cover
            return out, "baselines unavailable"
        note = None
        for kind in ("cv", "kalman"):
            try:
                out[kind] = _score(baseline_errors(kind, pts, peds, sensor.frame_interval))
            except ImportError as exc:
                note = f"baselines unavailable: {exc}"
        return out, note


def _deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``over`` laid on top: nested mappings merge key by key, anything else in
    ``over`` replaces ``base``'s value."""
    out = dict(base)
    for k, v in over.items():
        cur = out.get(k)
        out[k] = _deep_merge(cur, v) if isinstance(cur, Mapping) and isinstance(v, Mapping) else v
    return out


def _score(errors: Sequence[float]) -> PredictionScore:
    if not errors:
        return PredictionScore(rmse_m=None, hit_rate=None, n=0)
    e = np.asarray(errors, dtype=np.float64)
    return PredictionScore(
        rmse_m=float(np.sqrt(np.mean(e**2))), hit_rate=float(np.mean(e <= HIT_RADIUS_M)), n=int(e.size)
    )
