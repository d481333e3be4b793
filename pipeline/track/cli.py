"""Sub-commands ``track`` (detect + track + predict over a session) and ``evaluate-tracking``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.config import Params, SensorConfig


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "track",
        help="run detection + tracking (+ prediction) over a session and write CSVs",
        description=(
            "Writes DIR/detections.csv, DIR/tracks.csv (t,frame,id,x,y,vx,vy,v,status,"
            "x_pred_1s,y_pred_1s) and DIR/summary.json."
        ),
    )
    p.add_argument("session", type=Path, help="session folder (frames/ + session.json), PNG folder or zip")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--params", type=Path, default=None, help="Params JSON/YAML (default: built-in)")
    p.add_argument("--sensor", type=Path, default=None, help="sensor profile overriding the session's")
    p.add_argument(
        "--tracker", choices=("nearest", "kalman"), default=None, help="override params.tracker.kind"
    )
    p.add_argument(
        "--predictor",
        choices=("lstm", "cv", "kalman", "none"),
        default=None,
        help="override params.predictor.kind",
    )
    p.add_argument("--limit", type=int, default=None, help="process only the first N frames")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_track)

    from pipeline.metrics.tracking import register as register_eval

    register_eval(sub)


def load_params(path: Path | None, tracker: str | None = None, predictor: str | None = None) -> Params:
    """Params from a file (or defaults) with optional kind overrides."""
    params = Params.load(path) if path is not None else Params()
    data = params.model_dump()
    if tracker is not None:
        data["tracker"]["kind"] = tracker
    if predictor is not None:
        data["predictor"]["kind"] = predictor
    return Params.model_validate(data)


def _run_track(args: argparse.Namespace) -> int:
    from pipeline.runner import run_session, write_session_outputs

    params = load_params(args.params, args.tracker, args.predictor)
    sensor = SensorConfig.load(args.sensor) if args.sensor is not None else None
    run = run_session(
        args.session, params, sensor=sensor, limit=args.limit, progress=not args.no_progress
    )
    summary = write_session_outputs(run, args.out, params, args.session)
    counts = summary["counts"]
    print(
        f"{args.out}: {json.dumps(counts)}; {summary['timings']['fps']} frames/s",  # type: ignore[index]
        file=sys.stderr,
    )
    return 0
