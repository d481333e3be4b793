"""Sub-commands ``simulate-trajectories`` and ``simulate-session``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pipeline.argtypes import non_negative_int, positive_float
from pipeline.config import SensorConfig, load_mapping, validate_mapping
from pipeline.outputs import check_output_folder
from pipeline.sim.scenes import load_scene, scene_names
from pipeline.sim.session import frame_count, simulate_session
from pipeline.sim.trajectories import (
    TrajectoryParams,
    dataset_rows,
    simulate,
    summary,
    write_dataset,
)


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("simulate-trajectories", help="simulate pedestrian trajectories (dataset of Tables II/VI)")
    p.add_argument("--minutes", type=positive_float, default=90.0, help="simulated minutes (> 0)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", required=True, help="CSV file to write")
    p.add_argument("--params", default=None, help="JSON file with TrajectoryParams overrides")
    p.set_defaults(func=run_trajectories)

    q = sub.add_parser("simulate-session", help="render a simulated sensor session with ground truth")
    q.add_argument("--scene", required=True, help=f"scene name ({', '.join(scene_names())}) or a scene JSON path")
    q.add_argument(
        "--seconds", type=positive_float, default=60.0,
        help="session length in seconds (at least one frame interval: 0.25 s at 4 Hz)",
    )
    q.add_argument("--seed", type=int, default=1)
    q.add_argument("--out", required=True, help="session folder to write")
    q.add_argument("--sensor", default=None, help="sensor profile JSON/YAML (default: Table I)")
    q.add_argument("--label-masks", action="store_true", help="also write labels/*.png per-pixel masks")
    q.add_argument("--jitter-ms", type=non_negative_int, default=2, help="frame time jitter (integer ms, +-)")
    q.set_defaults(func=run_session)


def run_trajectories(args: argparse.Namespace) -> int:
    prm = TrajectoryParams.model_validate({})
    if args.params:
        prm = validate_mapping(TrajectoryParams, load_mapping(Path(args.params)), args.params)
    rng = np.random.default_rng(args.seed)
    trajs = simulate(prm, args.minutes * 60.0, rng)
    write_dataset(dataset_rows(trajs, prm), args.out)
    s = summary(trajs, prm)
    print(
        f"{args.out}: {int(s['sequences'])} pedestrian sequences, {int(s['rows'])} rows, "
        f"{int(s['labelled_rows_1s'])} with a +1 s label, {100 * s['paused_share']:.1f} % paused",
        file=sys.stderr,
    )
    return 0


def run_session(args: argparse.Namespace) -> int:
    check_output_folder(args.out)
    scene = load_scene(args.scene)
    sensor = SensorConfig.load(args.sensor) if args.sensor else SensorConfig.model_validate({})
    if args.seconds < sensor.frame_interval or frame_count(args.seconds, sensor) < 1:
        raise ValueError(
            f"--seconds {args.seconds:g}: shorter than one frame at {sensor.frame_rate_hz:g} Hz; "
            f"expected at least {sensor.frame_interval:g} s"
        )
    meta = simulate_session(
        scene, args.seconds, args.seed, args.out, sensor=sensor, label_masks=args.label_masks, jitter_ms=args.jitter_ms
    )
    print(
        f"{args.out}: {meta['frames']} frames of scene '{scene.name}', {meta['pedestrians']} pedestrians, "
        f"{100 * meta['visible_share']:.1f} % of pedestrian-frames visible",
        file=sys.stderr,
    )
    return 0
