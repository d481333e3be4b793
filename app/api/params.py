"""Params (defaults, schema, validation), presets, live params and health."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Body, Depends, Path, Response
from pydantic import BaseModel, ConfigDict

from app import app_version
from app.api.deps import ERRORS, SessionId, get_services, params_in_body
from app.schemas import Health, ParamsValid, PresetOut, PresetPut
from app.services import Services
from pipeline.config import Params

router = APIRouter()
Svc = Annotated[Services, Depends(get_services)]
PresetName = Annotated[str, Path(min_length=1, max_length=64)]


class LiveParamsPut(BaseModel):
    model_config = ConfigDict(extra="forbid")

    params: Params


@router.get("/health", response_model=Health, tags=["health"])
def health() -> Health:
    return Health(status="ok", version=app_version())


@router.get("/params/defaults", response_model=Params, tags=["params"])
def defaults(svc: Svc) -> Params:
    return svc.default_params()


@router.get("/params/schema", tags=["params"])
def schema(svc: Svc) -> dict[str, Any]:
    """JSON schema of the params (for building forms)."""
    return svc.params_schema()


@router.post("/params/validate", response_model=ParamsValid, tags=["params"], responses=ERRORS)
def validate(svc: Svc, body: Annotated[dict[str, Any], Body()]) -> ParamsValid:
    """Validate (possibly partial) params; 422 lists each bad field as e.g. detect.pats.red_min."""
    p = svc.validate_params(body)
    return ParamsValid(valid=True, params=p.model_dump(mode="json"))


@router.get("/presets", response_model=list[PresetOut], tags=["presets"])
def list_presets(svc: Svc) -> list[PresetOut]:
    return svc.list_presets()


@router.get("/presets/{name}", response_model=PresetOut, tags=["presets"], responses=ERRORS)
def get_preset(name: PresetName, svc: Svc) -> PresetOut:
    return svc.get_preset(name)


@router.put("/presets/{name}", response_model=PresetOut, tags=["presets"], responses=ERRORS)
def put_preset(name: PresetName, body: PresetPut, svc: Svc) -> PresetOut:
    with params_in_body("params"):
        return svc.put_preset(name, body.params)


@router.delete("/presets/{name}", status_code=204, tags=["presets"], responses=ERRORS)
def delete_preset(name: PresetName, svc: Svc) -> Response:
    svc.delete_preset(name)
    return Response(status_code=204)


@router.put("/sessions/{sid}/live", status_code=204, tags=["streams"], responses=ERRORS)
def put_live_params(sid: SessionId, body: LiveParamsPut, svc: Svc) -> Response:
    """Params of the session's live pipeline (the next streamed frame starts a new live run)."""
    svc.get_session(sid)
    with params_in_body("params"):
        svc.set_live_params(sid, body.params)
    return Response(status_code=204)
