"""``python -m pipeline tune SESSION... --objective gt|labels --trials N --out DIR``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.argtypes import positive_int


def add_ray_argument(p: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]`` and ``--workers N`` (shared with ``batch``)."""
    p.add_argument(
        "--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
        help="run tasks on Ray: a local Ray with --workers CPUs when no ADDRESS is given, else "
        "the cluster at ADDRESS (ray://HEAD:10001 or HEAD:6379); default: in-process",
    )
    p.add_argument(
        "--workers", type=positive_int, default=None,
        help="CPUs of the local Ray (default: all cores); with an ADDRESS, at most this many tasks at once",
    )


def ray_target(args: argparse.Namespace) -> str | None:
    """``args.ray``, refused when it names an existing path (``--ray SESSION...`` took the
    first session as the address)."""
    if args.ray is not None and args.ray != "local" and Path(args.ray).exists():
        raise ValueError(
            f"--ray {args.ray}: that is a path, not a Ray address; put --ray after the sessions "
            "or write --ray local"
        )
    return str(args.ray) if args.ray is not None else None


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "tune",
        help="auto-tune detection and tracking params on sessions (Optuna; optionally on Ray)",
        description=(
            "Runs an Optuna study over the search space declared on the params fields. Writes "
            "DIR/study.sqlite3 (run again to continue it), DIR/best_params.json (for track "
            "--params), DIR/report.md, DIR/report.json, DIR/trials.csv and DIR/objective.png. "
            "See docs/tuning.md."
        ),
    )
    p.add_argument("sessions", nargs="+", type=Path, metavar="SESSION", help="sessions to score on (in this order)")
    p.add_argument("--objective", choices=("gt", "labels"), default="gt",
                   help="gt: against ground_truth.csv (simulated); labels: against a labels CSV (real)")
    p.add_argument("--metric", choices=("hota", "idf1"), default="hota")
    p.add_argument("--trials", type=int, default=20, help="trials to run in this call (>= 0)")
    p.add_argument("--out", required=True, type=Path, help="output folder (holds the resumable study)")
    p.add_argument("--params", type=Path, default=None, help="base params file (default: package defaults)")
    p.add_argument("--labels", nargs="+", type=Path, default=None, metavar="FILE",
                   help="labels CSV (t,id,x,y,label) per session, in order (default: SESSION/labels.csv)")
    p.add_argument("--space", nargs="+", default=[], metavar="PATTERN",
                   help="tune only these fields (dotted paths, shell patterns: 'tracker.*'); default: all")
    p.add_argument("--noise-penalty", type=float, default=0.5, help="objective = metric - this x noise-ID share")
    p.add_argument("--max-noise-share", type=float, default=None,
                   help="instead of the penalty: a constraint noise-ID share <= this")
    p.add_argument("--limit", type=positive_int, default=None, help="first N frames of each session only")
    p.add_argument("--seed", type=int, default=0, help="TPE sampler seed")
    p.add_argument("--prune-startup", type=int, default=4, help="complete trials before pruning starts")
    p.add_argument("--list-space", action="store_true", help="print the search space and exit")
    add_ray_argument(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pipeline.track.cli import load_params
    from pipeline.tune.objective import ObjectiveConfig
    from pipeline.tune.study import TrialEvent, TuneJob, run_tuning

    if args.trials < 0:
        raise ValueError(f"--trials {args.trials}: expected a number >= 0")
    job = TuneJob(
        sessions=tuple(str(s) for s in args.sessions),
        out_dir=str(args.out),
        objective=ObjectiveConfig(
            kind=args.objective, metric=args.metric, noise_penalty=args.noise_penalty,
            max_noise_share=args.max_noise_share,
        ),
        trials=args.trials,
        base_params=load_params(args.params),
        include=tuple(args.space),
        labels=tuple(str(s) for s in args.labels) if args.labels else None,
        limit=args.limit,
        seed=args.seed,
        ray=ray_target(args),
        workers=args.workers,
        prune_startup=args.prune_startup,
    )
    if args.list_space:
        for d in job.space():
            print(f"{d.path:45s} {d.kind:5s} {d.low:g}..{d.high:g}{' log' if d.log else ''}  (now {d.default:g})")
        return 0

    def show(ev: TrialEvent) -> None:
        t = ev.trial
        v = "" if t.value is None else f"{t.value:.4f}"
        best = "" if ev.best_value is None else f"best {ev.best_value:.4f} (trial {ev.best_number})"
        err = f" {t.error}" if t.error else ""
        print(f"trial {t.number:4d} {t.state:8s} {v:>8s}  [{ev.done}/{ev.budget}] {best}{err}", file=sys.stderr)

    res = run_tuning(job, progress=show)
    print(
        f"{args.out}: {len(res.trials)} trials in the study ({res.executor}); best "
        + ("none" if res.best_value is None else f"{res.best_value:.4f} (trial {res.best_number})")
        + f"; params {res.files['best_params']}; report {res.files['report_md']}",
        file=sys.stderr,
    )
    return 0
