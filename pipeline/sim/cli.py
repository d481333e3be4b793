"""Sub-commands ``simulate-trajectories``, ``simulate-session`` and ``cut-trajectories``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from pipeline.argtypes import non_negative_int, positive_float
from pipeline.config import SensorConfig, load_mapping, validate_mapping
from pipeline.outputs import check_output_folder
from pipeline.sim.realmotion import (
    FOV_CENTRE,
    cut_window,
    load_ucy,
    read_trajectories,
    write_trajectories,
)
from pipeline.sim.scenes import load_scene, scene_names
from pipeline.sim.session import frame_count, simulate_session
from pipeline.sim.social_trajectories import SocialTrajectoryParams, simulate_social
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
    p.add_argument(
        "--model", choices=("social", "dissertation"), default="social",
        help="social: the smooth social-force walkers of the scenes (default); dissertation: the "
        "text's random walk (III.D)",
    )
    p.add_argument(
        "--params", default=None,
        help="JSON file with overrides: SocialTrajectoryParams (social) or TrajectoryParams (dissertation)",
    )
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
    q.add_argument(
        "--trajectories", default=None,
        help="render recorded motion: a t,id,x,y CSV (seconds, sensor metres, any rate; people "
        "exist from their first to their last row) replaces the scene's walkers",
    )
    q.set_defaults(func=run_session)

    c = sub.add_parser(
        "cut-trajectories",
        help="cut a t,id,x,y trajectory file for simulate-session from a UCY recording",
        description="A time window of a UCY recording (frame id x y, 2.5 Hz), mirrored (--mirror), "
        "rotated about --centre by --rotate degrees and shifted so --centre lands at the field "
        "of view's centre (0, 1.85) m plus --shift, resampled to --rate Hz; only samples inside "
        "the field of view (x -3..3 m, y 0.1..3.6 m) are kept, ids renumbered 1..",
    )
    c.add_argument("recording", help="UCY split file, e.g. datasets/ucy/students001.txt")
    c.add_argument("--start", type=float, default=0.0, help="window start in the recording (s)")
    c.add_argument("--seconds", type=positive_float, default=60.0, help="window length (s)")
    c.add_argument("--centre", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="scene point (recording metres) put at the view's centre (default: the middle of the recorded area)")
    c.add_argument("--rotate", type=float, default=0.0, help="rotation (deg, counter-clockwise)")
    c.add_argument("--mirror", action="store_true", help="mirror x before rotating")
    c.add_argument("--shift", type=float, nargs=2, default=(0.0, 0.0), metavar=("DX", "DY"), help="extra shift (sensor m)")
    c.add_argument("--rate", type=positive_float, default=4.0, help="output rate (Hz)")
    c.add_argument("--out", required=True, help="CSV file to write (t,id,x,y)")
    c.set_defaults(func=run_cut)


def run_trajectories(args: argparse.Namespace) -> int:
    rng = np.random.default_rng(args.seed)
    prm = TrajectoryParams.model_validate({})
    if args.model == "dissertation":
        if args.params:
            prm = validate_mapping(TrajectoryParams, load_mapping(Path(args.params)), args.params)
        trajs = simulate(prm, args.minutes * 60.0, rng)
    else:
        sp = SocialTrajectoryParams.model_validate({})
        if args.params:
            sp = validate_mapping(SocialTrajectoryParams, load_mapping(Path(args.params)), args.params)
        prm = TrajectoryParams(x_range=sp.x_range, y_range=sp.y_range, rate_hz=sp.rate_hz)
        trajs = simulate_social(sp, args.minutes * 60.0, rng)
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
    if args.trajectories is not None:
        read_trajectories(args.trajectories)  # fail on a bad file before writing anything
    meta = simulate_session(
        scene, args.seconds, args.seed, args.out, sensor=sensor, label_masks=args.label_masks,
        jitter_ms=args.jitter_ms, trajectories=args.trajectories,
    )
    print(
        f"{args.out}: {meta['frames']} frames of scene '{scene.name}', {meta['pedestrians']} pedestrians, "
        f"{100 * meta['visible_share']:.1f} % of pedestrian-frames visible",
        file=sys.stderr,
    )
    return 0


def run_cut(args: argparse.Namespace) -> int:
    tracks = load_ucy(args.recording)
    if args.centre is None:
        allxy = np.concatenate([t.xy for t in tracks])
        centre = tuple(float(v) for v in 0.5 * (allxy.min(axis=0) + allxy.max(axis=0)))
    else:
        centre = (float(args.centre[0]), float(args.centre[1]))
    to = (FOV_CENTRE[0] + args.shift[0], FOV_CENTRE[1] + args.shift[1])
    cut = cut_window(tracks, args.start, args.seconds, (centre[0], centre[1]), args.rotate, args.mirror, args.rate, to)
    if not cut:
        raise ValueError(
            f"{args.recording}: nobody inside the field of view in {args.start:g}..{args.start + args.seconds:g} s "
            f"around ({centre[0]:.2f}, {centre[1]:.2f}) m; try another --start, --centre or --shift"
        )
    write_trajectories(cut, args.out)
    rows = sum(t.t.size for t in cut)
    print(f"{args.out}: {len(cut)} people, {rows} rows at {args.rate:g} Hz", file=sys.stderr)
    return 0
