"""Auto-tune jobs: start (per session), progress, cancel, apply best."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path

from app.api.deps import ERRORS, MAX_ID, SessionId, get_services
from app.schemas import AutotuneApplied, AutotuneApply, AutotuneCreate, AutotuneOptions, AutotuneOut
from app.services import Services

router = APIRouter(tags=["autotune"])
Svc = Annotated[Services, Depends(get_services)]
AutotuneId = Annotated[int, Path(ge=0, le=MAX_ID, description="auto-tune job id")]


@router.get("/sessions/{sid}/autotune/options", response_model=AutotuneOptions, responses=ERRORS)
def options(sid: SessionId, svc: Svc) -> AutotuneOptions:
    """What auto-tune can use on the session (ground truth, labelled runs, default objective)."""
    return svc.autotune_options(sid)


@router.post("/sessions/{sid}/autotune", response_model=AutotuneOut, status_code=202, responses=ERRORS)
def start(sid: SessionId, body: AutotuneCreate, svc: Svc) -> AutotuneOut:
    """Queue an auto-tune job (progress: GET /api/autotune/{id}, autotune_progress events)."""
    return svc.start_autotune(
        sid, body.objective, body.trials, body.metric, body.preset, body.limit, body.seed
    )


@router.get("/sessions/{sid}/autotune", response_model=list[AutotuneOut], responses=ERRORS)
def list_jobs(sid: SessionId, svc: Svc) -> list[AutotuneOut]:
    return svc.list_autotunes(sid)


@router.get("/autotune/{tid}", response_model=AutotuneOut, responses=ERRORS)
def get_job(tid: AutotuneId, svc: Svc) -> AutotuneOut:
    return svc.get_autotune(tid)


@router.post("/autotune/{tid}/cancel", response_model=AutotuneOut, responses=ERRORS)
def cancel(tid: AutotuneId, svc: Svc) -> AutotuneOut:
    return svc.cancel_autotune(tid)


@router.post(
    "/autotune/{tid}/apply", response_model=AutotuneApplied, status_code=202,
    responses={**ERRORS, 409: {"description": "Still running, or no complete trial"}},
)
def apply(tid: AutotuneId, body: AutotuneApply, svc: Svc) -> AutotuneApplied:
    """Save the best params as a preset and start a re-run of the session with it."""
    return svc.apply_autotune(tid, body.preset)
