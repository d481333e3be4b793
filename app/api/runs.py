"""Runs, results, tracks, labels, metrics and exports."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, Query
from fastapi.responses import PlainTextResponse

from app.api.deps import ERRORS, MAX_ID, RunId, SessionId, TrackId, get_services, params_in_body
from app.schemas import (
    AcceptPut,
    CarryCounts,
    CarryOut,
    CarryPost,
    LabelOut,
    LabelPut,
    LabelsOut,
    LabelsPut,
    MetricsOut,
    ResultsOut,
    RunCreate,
    RunOut,
    SuggestionOut,
    TracksOut,
)
from app.services import Services

router = APIRouter(tags=["runs"])
Svc = Annotated[Services, Depends(get_services)]
CSV: dict[int | str, dict[str, Any]] = {200: {"content": {"text/csv": {}}, "description": "CSV"}}
TEXT: dict[int | str, dict[str, Any]] = {200: {"content": {"text/plain": {}}, "description": "text"}}
LabelFilter = Annotated[
    Literal["pedestrian", "noise", "unsure", "unlabelled"] | None,
    Query(description="only the tracks the user labelled so (unlabelled: no user label)"),
]


@router.post("/sessions/{sid}/runs", response_model=RunOut, status_code=202, responses=ERRORS)
def create_run(sid: SessionId, body: RunCreate, svc: Svc) -> RunOut:
    """Queue a batch run (progress in GET /api/runs/{rid} and run_progress events)."""
    with params_in_body("params"):
        return svc.create_run(sid, body.params, body.preset, body.name)


@router.get("/sessions/{sid}/runs", response_model=list[RunOut], responses=ERRORS)
def list_runs(sid: SessionId, svc: Svc) -> list[RunOut]:
    return svc.list_runs(sid)


@router.get("/runs/{rid}", response_model=RunOut, responses=ERRORS)
def get_run(rid: RunId, svc: Svc) -> RunOut:
    return svc.get_run(rid)


@router.post("/runs/{rid}/cancel", response_model=RunOut, responses=ERRORS)
def cancel_run(rid: RunId, svc: Svc) -> RunOut:
    return svc.cancel_run(rid)


@router.get("/runs/{rid}/results", response_model=ResultsOut, responses=ERRORS)
def results(
    rid: RunId,
    svc: Svc,
    start: Annotated[int, Query(ge=0, le=MAX_ID)] = 0,
    stop: Annotated[int | None, Query(ge=0, le=MAX_ID)] = None,
) -> ResultsOut:
    """Per-frame results of frames start <= index < stop (capped per request)."""
    return svc.results(rid, start, stop)


@router.get("/runs/{rid}/tracks", response_model=TracksOut, responses=ERRORS)
def tracks(rid: RunId, svc: Svc, points: bool = True) -> TracksOut:
    return svc.tracks(rid, points=points)


@router.get("/runs/{rid}/tracks.csv", response_class=PlainTextResponse, responses={**ERRORS, **CSV})
def tracks_csv(rid: RunId, svc: Svc) -> PlainTextResponse:
    """t,frame,id,x,y,vx,vy,v,status,x_pred_1s,y_pred_1s (the shared pipeline-tracks format),
    then label (user label, else a pending carried one, else empty) and label_source
    (user / carried / empty)."""
    return PlainTextResponse(
        svc.tracks_csv(rid), media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run-{rid}-tracks.csv"'},
    )


@router.get("/runs/{rid}/export.csv", response_class=PlainTextResponse, responses={**ERRORS, **CSV})
def export_csv(rid: RunId, svc: Svc, label: LabelFilter = None) -> PlainTextResponse:
    """The labelled dataset: every track row,
    t,frame,id,x,y,vx,vy,status,x_025s,y_025s,x_1s,y_1s,label,label_source (``?label=pedestrian``:
    the training set of ``pipeline train``)."""
    return PlainTextResponse(
        svc.export_csv(rid, label), media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="run-{rid}-dataset.csv"'},
    )


@router.get("/runs/{rid}/mot.txt", response_class=PlainTextResponse, responses={**ERRORS, **TEXT})
def mot_txt(rid: RunId, svc: Svc, label: LabelFilter = None) -> PlainTextResponse:
    """MOTChallenge text: frame,id,bb_left,bb_top,w,h,conf,x,y,z per track row; frame = index + 1,
    a 0.5 m box centred on the world position (m), conf 1 confirmed / 0.5 coasting, z = 0."""
    return PlainTextResponse(
        svc.mot_txt(rid, label), media_type="text/plain",
        headers={"Content-Disposition": f'attachment; filename="run-{rid}-mot.txt"'},
    )


@router.get("/runs/{rid}/labels", response_model=LabelsOut, responses=ERRORS)
def labels(rid: RunId, svc: Svc, history: bool = False) -> LabelsOut:
    return svc.labels(rid, history=history)


@router.put("/runs/{rid}/labels/{track_id}", response_model=LabelOut, responses=ERRORS)
def put_label(rid: RunId, track_id: TrackId, body: LabelPut, svc: Svc) -> LabelOut:
    return svc.set_label(rid, track_id, body.label)


@router.put("/runs/{rid}/labels", response_model=LabelsOut, responses=ERRORS)
def put_labels(rid: RunId, body: LabelsPut, svc: Svc) -> LabelsOut:
    return svc.set_labels(rid, body.labels)


@router.get("/runs/{rid}/metrics", response_model=MetricsOut, responses=ERRORS)
def metrics(rid: RunId, svc: Svc) -> MetricsOut:
    return svc.metrics(rid)


@router.get("/runs/{rid}/suggestions", response_model=list[SuggestionOut], responses=ERRORS)
def suggestions(rid: RunId, svc: Svc) -> list[SuggestionOut]:
    """Labels carried to this run from earlier labelled runs of its session (every status)."""
    return svc.suggestions(rid)


@router.get("/runs/{rid}/carried", response_model=CarryCounts, responses=ERRORS)
def carried(rid: RunId, svc: Svc) -> CarryCounts:
    """How many labels were carried to this run: carried, pending, accepted, changed."""
    return svc.carry_counts(rid)


@router.post("/runs/{rid}/carry", response_model=CarryOut, responses=ERRORS)
def carry(rid: RunId, body: CarryPost, svc: Svc) -> CarryOut:
    """Carry labels to this run again (done on its own when a batch run finishes)."""
    return svc.carry_labels(rid, body.source_run_ids)


@router.post("/runs/{rid}/suggestions/accept", response_model=LabelsOut, responses=ERRORS)
def accept(rid: RunId, body: AcceptPut, svc: Svc) -> LabelsOut:
    """Accept carried labels (the listed tracks, or all pending ones): they become labels."""
    return svc.accept_suggestions(rid, body.track_ids)
