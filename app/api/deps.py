"""Route dependencies and error mapping."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Annotated, Any

from fastapi import FastAPI, Path, Request, WebSocket
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.live import LiveQueueFull
from app.services import BadInput, Conflict, NotFound, ParamsInvalid, Services, TooLarge

MAX_ID = 2**62
SessionId = Annotated[int, Path(ge=0, le=MAX_ID, description="session id")]
RunId = Annotated[int, Path(ge=0, le=MAX_ID, description="run id")]
FrameIndex = Annotated[int, Path(ge=0, le=MAX_ID, description="frame index")]
TrackId = Annotated[int, Path(ge=0, le=MAX_ID, description="track id")]

ERRORS: dict[int | str, dict[str, Any]] = {
    404: {"description": "Unknown id (the message names it)"},
    422: {"description": "Invalid input (the message names the field or file)"},
}


def get_services(request: Request) -> Services:
    return request.app.state.services  # type: ignore[no-any-return]


def ws_services(ws: WebSocket) -> Services:
    return ws.app.state.services  # type: ignore[no-any-return]


async def ws_close_not_found(ws: WebSocket, reason: str, subprotocol: str | None = None) -> None:
    """Answer a websocket for an unknown id: accept the handshake, then close with code 4404
    and ``reason`` (e.g. ``session 9999 not found``). Closing before the accept would make the
    server answer the handshake with a bare HTTP 403, and the client would never see why."""
    await ws.accept(subprotocol=subprotocol)
    await ws.close(code=4404, reason=reason[:120])


def error_status(exc: BaseException) -> int:
    """HTTP status for a services exception (500 for anything unexpected)."""
    if isinstance(exc, NotFound):
        return 404
    if isinstance(exc, Conflict):
        return 409
    if isinstance(exc, TooLarge):
        return 413
    if isinstance(exc, BadInput | ParamsInvalid):
        return 422
    if isinstance(exc, LiveQueueFull):
        return 503
    return 500


def _field(loc: Any) -> str:
    parts = [str(p) for p in loc]
    if parts and parts[0] in ("body", "query", "path", "header", "form"):
        parts = parts[1:]
    return ".".join(parts)


@contextmanager
def params_in_body(*prefix: str) -> Iterator[None]:
    """Prefix the fields of a `ParamsInvalid` raised inside with where the params sit in the
    request body: a run body's ``{"params": {"predictor": {"model_path": ...}}}`` answers
    ``params.predictor.model_path``, like the body's validation errors (``params.detect...``)."""
    try:
        yield
    except ParamsInvalid as exc:
        raise ParamsInvalid(
            [
                {**e, "field": ".".join([*prefix, str(e["field"])]), "loc": [*prefix, *e.get("loc", [])]}
                for e in exc.errors
            ]
        ) from exc


def error_message(exc: BaseException) -> str:
    """The message of an exception for a ``detail`` field.

    ``str()`` of a `KeyError` is the repr of its key (``"'x'"``), so an exception built with one
    string argument gives that argument unchanged; anything else gives ``str(exc)``. Quotes
    inside the message (``... sensor config 'calyo-pulse-lab'``) are kept as written.
    """
    if len(exc.args) == 1 and isinstance(exc.args[0], str):
        return exc.args[0]
    return str(exc)


def install_error_handlers(app: FastAPI) -> None:
    async def simple(_: Request, exc: Exception) -> JSONResponse:
        return JSONResponse({"detail": error_message(exc)}, status_code=error_status(exc))

    async def params_invalid(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, ParamsInvalid)
        return JSONResponse(
            {"detail": exc.errors, "message": str(exc)}, status_code=422
        )

    async def validation(_: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, RequestValidationError)
        errs = []
        for e in exc.errors():
            e = dict(e)
            e.pop("ctx", None) if not isinstance(e.get("ctx"), dict) else None
            e["field"] = _field(e.get("loc", ()))
            errs.append(e)
        message = "; ".join(f"{e['field'] or 'body'}: {e.get('msg', '')}" for e in errs)
        return JSONResponse(
            jsonable_encoder({"detail": errs, "message": message}, custom_encoder={Exception: str}),
            status_code=422,
        )

    for cls in (NotFound, Conflict, TooLarge, BadInput, LiveQueueFull):
        app.add_exception_handler(cls, simple)
    app.add_exception_handler(ParamsInvalid, params_invalid)
    app.add_exception_handler(RequestValidationError, validation)
