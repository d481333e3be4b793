"""Uploads: a session from one zip of PNGs or several PNG files, validated before anything is
stored; zip reading (member limits, paths), ``session.json`` sensor and ``ground_truth.csv``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import uuid
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime
from pathlib import PurePosixPath

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from app.schemas import UploadOut
from app.services.core import default_sensor
from app.services.errors import BadInput, TooLarge
from app.services.sessions import SessionsMixin
from app.store import Conflict
from pipeline.config import SensorConfig, describe_validation
from pipeline.frames import Frame, FrameError, encode_png, frame_times

GT_COLUMNS = ("frame", "t", "id", "x", "y", "vx", "vy", "visible")
HIT_RADIUS_M = 0.30
ZIP_MAGIC = b"PK\x03\x04"  # a zip's first local file header
# what a zip file starts with: a local file header, or (a zip with no members) the end of the
# central directory, or a spanned-archive marker
ZIP_STARTS = (ZIP_MAGIC, b"PK\x05\x06", b"PK\x07\x08")


@dataclass(frozen=True)
class UploadFile:
    """One uploaded file: its client-side name (metadata only, never a path) and contents."""

    filename: str
    data: bytes


class UploadsMixin(SessionsMixin):
    """Sessions created from uploaded files."""

    def import_upload(
        self,
        name: str,
        files: Sequence[UploadFile],
        sensor: SensorConfig | None = None,
        upload_id: str | None = None,
        default_run: bool = False,
    ) -> UploadOut:
        """Create a session from one zip of PNGs or several PNG files.

        Everything is validated before anything is stored (a bad file -> `BadInput` naming it,
        no session created). A zip may also hold ``session.json`` (with "sensor") and
        ``ground_truth.csv``. Progress: ``upload_progress`` events {upload_id, stage, done,
        total} on the bus. With ``default_run`` (the REST upload's default) a batch run with the default settings (the
        sample sessions' `sample_run_params`, named ``default``) is queued once the frames are
        stored (``run`` of the answer; its progress in `get_run` and ``run_progress`` events).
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
        run = self._start_default_run(sid) if default_run else None
        if run is not None:
            out = self.get_session(sid)
        return UploadOut(upload_id=upload_id, session=out, warnings=notes[:100], run=run)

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
