"""Sample sessions: register ``samples/<name>/frames/`` folders once (hard-linked frames) and
keep their default run up to date with the shipped settings and model (`sample_run_fingerprint`).
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

from app.jobs import BACKGROUND_PRIORITY
from app.schemas import RunOut
from app.services.core import default_sensor
from app.services.errors import BadInput
from app.services.runs import RunsMixin
from app.services.uploads import UploadsMixin
from app.store import NotFound
from pipeline.config import Params
from pipeline.frames import FrameError, frame_times, png_dimensions

log = logging.getLogger("app.services")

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


class SamplesMixin(UploadsMixin, RunsMixin):
    """The bundled sample sessions."""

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

    def _start_default_run(self, sid: int) -> RunOut | None:
        """Queue a run of session ``sid`` with the default settings (`sample_run_params`, as a
        sample session gets), named ``default``, at user priority; None when it has no frames."""
        if not self.store.frame_count(sid):
            return None
        return self.create_run(sid, params=sample_run_params(), name="default")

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
