"""Sessions, uploads and stored frames."""

from __future__ import annotations

import json
import zipfile
import zlib
from datetime import datetime
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError
from starlette.datastructures import UploadFile as StarletteUpload

from app.api.deps import ERRORS, FrameIndex, SessionId, get_services
from app.schemas import FramesInfo, FrameStored, SessionCreate, SessionOut, UploadOut
from app.security import require_free_space
from app.services import BadInput, Services, TooLarge, UploadFile
from pipeline.config import SensorConfig, describe_validation

router = APIRouter(tags=["sessions"])
Svc = Annotated[Services, Depends(get_services)]

UPLOAD_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": ["files", "name"],
                    "properties": {
                        "files": {
                            "type": "array",
                            "items": {"type": "string", "format": "binary"},
                            "description": "one zip of PNGs, or several PNG files",
                        },
                        "name": {"type": "string", "description": "session name"},
                        "sensor": {"type": "string", "description": "optional SensorConfig JSON"},
                        "upload_id": {"type": "string", "description": "optional id for progress events"},
                        "default_run": {
                            "type": "boolean", "default": True,
                            "description": "start a run with the default settings (as sample sessions "
                            "get); progress in run_progress events. 'false' to skip",
                        },
                    },
                }
            }
        },
    }
}


@router.get("/sessions", response_model=list[SessionOut])
def list_sessions(svc: Svc) -> list[SessionOut]:
    return svc.list_sessions()


@router.post("/sessions", response_model=SessionOut, status_code=201, responses=ERRORS)
def create_session(body: SessionCreate, svc: Svc) -> SessionOut:
    return svc.create_session(body.name, body.sensor, source="api")


@router.post(
    "/sessions/upload",
    response_model=UploadOut,
    status_code=201,
    responses={
        **ERRORS, 409: {"description": "Session name taken"}, 413: {"description": "Above a size limit"},
        503: {"description": "Data dir not writable"}, 507: {"description": "Data dir full (min_free_bytes)"},
    },
    openapi_extra=UPLOAD_BODY,
)
async def upload_session(request: Request, svc: Svc) -> UploadOut:
    """Create a session from one zip of PNGs (may include session.json and ground_truth.csv)
    or several PNG files. Progress: ``upload_progress`` events (``upload_id`` in the answer).
    Unless ``default_run`` is false, a run with the default settings starts at once (``run`` in
    the answer; progress in GET /api/runs/{rid} and ``run_progress`` events)."""
    limit = svc.settings.max_upload_bytes
    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > limit:
        raise TooLarge(f"upload of {length} bytes exceeds max_upload_bytes={limit}")
    require_free_space(svc.settings, int(length) if length is not None and length.isdigit() else 0)
    ctype = request.headers.get("content-type", "")
    if not ctype.startswith("multipart/form-data"):
        raise BadInput("body: expected multipart/form-data with fields 'files' and 'name'")
    form = await request.form(
        max_files=svc.settings.max_zip_members, max_fields=50, max_part_size=svc.settings.max_frame_bytes
    )
    try:
        name = form.get("name")
        if not isinstance(name, str) or not name.strip():
            raise BadInput("name: form field 'name' is required")
        sensor = None
        raw_sensor = form.get("sensor")
        if isinstance(raw_sensor, str) and raw_sensor.strip():
            try:
                sensor = SensorConfig.model_validate_json(raw_sensor)
            except ArithmeticError as exc:
                raise BadInput(f"sensor: geometry out of range ({exc})") from exc
            except ValidationError as exc:
                raise BadInput(describe_validation(exc, "sensor")) from exc
        upload_id = form.get("upload_id")
        raw_run = form.get("default_run", "true")
        if not isinstance(raw_run, str) or raw_run.strip().lower() not in ("true", "false", "1", "0"):
            raise BadInput(f"default_run: expected true or false, got {raw_run!r}")
        default_run = raw_run.strip().lower() in ("true", "1")
        files: list[UploadFile] = []
        total = 0
        for item in form.getlist("files"):
            if not isinstance(item, StarletteUpload):
                raise BadInput("files: each 'files' part must be a file")
            data = await item.read()
            total += len(data)
            if total > limit:
                raise TooLarge(f"upload exceeds max_upload_bytes={limit}")
            files.append(UploadFile(filename=item.filename or "unnamed", data=data))
        try:
            return await run_in_threadpool(
                svc.import_upload, name, files, sensor, upload_id if isinstance(upload_id, str) else None,
                default_run,
            )
        except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as exc:
            # a member whose data is corrupt or larger than its header says (zip bomb) fails
            # while it is read; nothing was stored yet
            label = files[0].filename if files else "upload"
            raise BadInput(f"{label}: corrupt or inconsistent zip ({exc})") from exc
    finally:
        await form.close()


@router.get("/sessions/{sid}", response_model=SessionOut, responses=ERRORS)
def get_session(sid: SessionId, svc: Svc) -> SessionOut:
    return svc.get_session(sid)


@router.delete("/sessions/{sid}", status_code=204, responses=ERRORS)
def delete_session(sid: SessionId, svc: Svc) -> Response:
    svc.delete_session(sid)
    return Response(status_code=204)


@router.get("/sessions/{sid}/frames", response_model=FramesInfo, responses=ERRORS)
def frames_info(sid: SessionId, svc: Svc) -> FramesInfo:
    return svc.frames_info(sid)


@router.get(
    "/sessions/{sid}/frames/{index}",
    response_class=Response,
    responses={**ERRORS, 200: {"content": {"image/png": {}}, "description": "the stored PNG"}},
)
def get_frame(sid: SessionId, index: FrameIndex, svc: Svc) -> Response:
    return Response(content=svc.frame_png(sid, index), media_type="image/png")


@router.post(
    "/sessions/{sid}/frames",
    response_model=FrameStored,
    status_code=201,
    responses={**ERRORS, 409: {"description": "time not after the last frame"}, 413: {"description": "too large"}},
    openapi_extra={
        "requestBody": {"required": True, "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}}
    },
)
async def post_frame(
    sid: SessionId,
    request: Request,
    svc: Svc,
    t: Annotated[float | None, Query(description="seconds since the session's first frame")] = None,
    name: Annotated[str | None, Query(max_length=200, description="frame file name (sensor style gives the time)")] = None,
    timestamp: Annotated[datetime | None, Query(description="ISO wall-clock time of the frame")] = None,
    wait: Annotated[bool, Query(description="answer after processing, with the result")] = False,
    x_frame_name: Annotated[str | None, Header(max_length=200)] = None,
) -> FrameStored:
    """Store one PNG frame (body) and process it live. Time: ?t=, else ?timestamp= / a
    sensor-style ?name= (or X-Frame-Name header), else previous t + 1/frame_rate."""
    limit = svc.settings.max_frame_bytes
    require_free_space(svc.settings)
    body = bytearray()
    async for chunk in request.stream():
        body.extend(chunk)
        if len(body) > limit:
            raise TooLarge(f"frame exceeds max_frame_bytes={limit}")
    return await run_in_threadpool(
        svc.add_frame, sid, bytes(body), t, name or x_frame_name, timestamp, wait
    )


def parse_frame_meta(text: str) -> dict[str, Any]:
    """A stream text message: {"t": s} | {"name": "...png"} | {"timestamp": iso}."""
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BadInput(f"text message: not JSON ({exc.msg}); expected {{\"t\": seconds}}") from exc
    if not isinstance(meta, dict):
        raise BadInput("text message: expected a JSON object like {\"t\": 1.25}")
    out: dict[str, Any] = {}
    if meta.get("t") is not None:
        if not isinstance(meta["t"], int | float) or isinstance(meta["t"], bool):
            raise BadInput("t: expected a number of seconds")
        out["t"] = float(meta["t"])
    if meta.get("name") is not None:
        out["name"] = str(meta["name"])[:200]
    if meta.get("timestamp") is not None:
        try:
            out["timestamp"] = datetime.fromisoformat(str(meta["timestamp"]))
        except ValueError as exc:
            raise BadInput(f"timestamp: not an ISO date-time ({exc})") from exc
    return out
