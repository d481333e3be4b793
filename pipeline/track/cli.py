"""Sub-commands ``track`` (detect + track + predict over a session) and ``evaluate-tracking``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pipeline.argtypes import positive_int
from pipeline.config import Params, SensorConfig, check_file_fields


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
    p.add_argument(
        "--params", type=str, default=None,
        help="params JSON/YAML (the root Params: detect, tracker, predictor; or, as for detect, "
        "only DetectParams, read as the detect block), or a bundled profile name "
        "(dissertation, tracking_tuned, sim_tuned); default: the package defaults, the best "
        "measured settings",
    )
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
    p.add_argument("--limit", type=positive_int, default=None, help="process only the first N frames (N >= 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run_track)

    from pipeline.metrics.tracking import register as register_eval

    register_eval(sub)


def load_params(
    path: str | Path | None, tracker: str | None = None, predictor: str | None = None
) -> Params:
    """Params from a file or a bundled profile name (or the defaults) with optional kind
    overrides.

    The file holds the root `Params` or, like ``detect --params``, only `DetectParams` (read
    as the detect block); a name such as ``dissertation`` loads that bundled profile; see
    `pipeline.detect.profiles.load_params_arg`. A model or mask file the params name must
    exist (relative to the working directory).
    """
    from pipeline.detect.profiles import load_params_arg

    params = load_params_arg(path) if path is not None else Params()
    data = params.model_dump()
    if tracker is not None:
        data["tracker"]["kind"] = tracker
    if predictor is not None:
        data["predictor"]["kind"] = predictor
    params = Params.model_validate(data)
    return check_file_fields(params, path) if path is not None else params


def _run_track(args: argparse.Namespace) -> int:
    from pipeline.outputs import check_output_folder
    from pipeline.runner import run_session, write_session_outputs

    check_output_folder(args.out)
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
