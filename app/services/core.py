"""The state and helpers shared by every part of `Services` (see app/services/__init__.py)."""

from __future__ import annotations

import json
import threading
import warnings
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from app.cache import FrameCache
from app.events import EventBus
from app.jobs import JobManager
from app.live import LiveSession
from app.schemas import RunOut, SessionOut
from app.services.errors import BadInput, TooLarge
from app.settings import Settings
from app.store import Store
from pipeline.config import Params, SensorConfig
from pipeline.frames import Frame, FrameConversionWarning, FrameError, decode_png

PipelineFactory = Callable[[SensorConfig, Params], Any]


def default_sensor() -> SensorConfig:
    """The default sensor profile (Table I)."""
    return SensorConfig.model_validate({})


def _default_pipeline_factory(sensor: SensorConfig, params: Params) -> Any:
    from pipeline.runner import Pipeline

    return Pipeline(sensor, params)


class _LayerCursor:
    """A pipeline positioned after some frame of a run, to serve pixel layers in order."""

    def __init__(self, pipeline: Any, first_index: int, session_id: int):
        self.pipeline = pipeline
        self.session_id = session_id
        self.next_index = first_index
        self.last: Any = None
        self.lock = threading.Lock()


class ServicesCore:
    """What every part of `Services` shares: settings, the store, the bus, jobs, the frame cache,
    the pipeline factory and the in-process state (live sessions, layer cursors, memos); the
    row -> model helpers, frame decoding, and `get_session` / `get_run`."""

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

    def _start_default_run(self, sid: int) -> RunOut | None:
        """Hook: queue the run with the default settings of a new session (`SamplesMixin`)."""
        return None

    def _on_run_done(self, sid: int, rid: int) -> None:
        """Hook: batch run ``rid`` of session ``sid`` finished with status done (before its
        ``run_done`` event). Parts of `Services` extend it (labels: carry them to the run)."""

    def get_session(self, sid: int) -> SessionOut:
        return self._session_out(self.store.session_row(sid))

    def get_run(self, rid: int) -> RunOut:
        out = self._run_out(self.store.run_row(rid))
        job = self.jobs.get(rid)
        if job is not None and out.status == "running" and job.done > out.done:
            out = out.model_copy(update={"done": job.done, "progress": job.done / max(1, job.total)})
        return out
