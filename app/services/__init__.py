"""`Services`: the one facade over storage, jobs, live streams and the event bus.

The REST routes and the viser dashboard both call this object (``app.state.services``); every
method is thread-safe. Errors: `NotFound` (404), `Conflict` (409), `BadInput` (422/413 with a
message naming the problem), `ParamsInvalid` (422 with field paths). See docs/app.md.

Where each part lives (one mixin per module, combined here):

- sessions.py: sessions, their stored frames, one streamed frame (`add_frame`)
- uploads.py: a session from an uploaded zip / PNG files (zip reading, ground truth CSV)
- samples.py: the bundled sample sessions and their default runs
- live.py: the live pipeline of a streamed session
- params.py / presets.py: params validation; named presets
- runs.py: batch runs, their per-frame results and pixel layers
- tracks.py, labels.py, exports.py, metrics.py: a run's tracks, their labels (stored by
  `LabelsMixin.set_labels`; carried to new runs, matching in carry.py), CSV / MOTChallenge
  exports, scores
- autotune.py: auto-tune jobs (Optuna study of `pipeline.tune`), apply best
- core.py: the state and helpers they share; errors.py: the errors
"""

from __future__ import annotations

import functools
import logging
import time

import numpy as np

from app.db import Database
from app.events import EventBus
from app.jobs import BACKGROUND_PRIORITY
from app.services.autotune import AutotuneMixin
from app.services.core import (
    PipelineFactory,
    ServicesCore,
    _default_pipeline_factory,
    default_sensor,
)
from app.services.errors import (
    BadInput,
    Conflict,
    LiveUnavailable,
    NotFound,
    ParamsInvalid,
    TooLarge,
)
from app.services.exports import ExportsMixin
from app.services.labels import LABELS, LabelsMixin
from app.services.metrics import MetricsMixin
from app.services.params import ParamsMixin, check_api_params, params_errors
from app.services.presets import PresetsMixin
from app.services.samples import SamplesMixin, sample_run_fingerprint, sample_run_params
from app.services.uploads import UploadFile
from app.settings import Settings
from app.store import Store
from pipeline.config import Params
from pipeline.frames import Frame

log = logging.getLogger("app.services")

__all__ = [
    "LABELS",
    "BadInput",
    "Conflict",
    "LiveUnavailable",
    "NotFound",
    "ParamsInvalid",
    "PipelineFactory",
    "Services",
    "TooLarge",
    "UploadFile",
    "check_api_params",
    "default_sensor",
    "params_errors",
    "sample_run_fingerprint",
    "sample_run_params",
]


class Services(AutotuneMixin, SamplesMixin, LabelsMixin, ExportsMixin, MetricsMixin, PresetsMixin, ParamsMixin, ServicesCore):
    """Facade over the store, the frame cache, background jobs, live streams and the bus.

    Build with `Services.open(settings)`; call `start()` once (registers sample sessions,
    marks runs left unfinished by a previous process as failed) and `close()` at the end.
    """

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
        self._interrupted_autotunes()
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

