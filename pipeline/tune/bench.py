"""Figures of docs/tuning.md: ``python -m pipeline.tune.bench [--only speed batch heldout]``.

- ``speed``: trials per minute of the same job in-process and on a local Ray of ``--workers``
  workers (no pruning, so every trial runs every session; the Ray start-up is timed apart).
- ``batch``: sessions per minute of ``batch`` over ``--batch-sessions`` sessions, the in-process
  serial loop vs a local Ray.
- ``heldout``: simulated sessions rendered into ``--work`` (kept and re-used per simulator
  version): a fresh study of ``--trials`` trials on the training seeds from the package
  defaults (or ``--base PROFILE|FILE``, optionally within ``--space``), then the defaults, the
  ``dissertation`` preset, the base and the tuned params scored on the training and the
  held-out seeds (objective, HOTA, IDF1, noise-ID share).

Prints one JSON object (``--json``) or a table; wall-clock figures depend on the machine's load.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path
from typing import Any

from pipeline.config import Params

SAMPLES = Path(__file__).resolve().parents[2] / "sample_sessions"
TRAIN = (("corridor", 11), ("crowd", 12), ("stop_and_go", 13), ("lab", 14))
HELDOUT = (("corridor", 21), ("crowd", 22), ("stop_and_go", 23), ("lab", 24))


def _samples() -> list[str]:
    return [str(p) for p in sorted(SAMPLES.iterdir()) if (p / "ground_truth.csv").is_file()]


def bench_speed(args: argparse.Namespace) -> dict[str, Any]:
    from pipeline.tune.executor import LocalExecutor, RayExecutor
    from pipeline.tune.study import TuneJob, run_tuning

    work = Path(args.work)
    res: dict[str, Any] = {"speed_sessions": len(_samples()), "speed_limit_frames": args.limit, "speed_trials": args.speed_trials}
    for name in ("in_process", f"ray_{args.workers}"):
        out = work / f"speed_{name}"
        if out.exists():
            import shutil

            shutil.rmtree(out)
        t0 = time.perf_counter()
        ex = LocalExecutor() if name == "in_process" else RayExecutor(None, args.workers)
        start = time.perf_counter() - t0
        job = TuneJob(sessions=tuple(_samples()), out_dir=str(out), trials=args.speed_trials, limit=args.limit,
                      prune_startup=10_000, seed=args.seed)
        t1 = time.perf_counter()
        run_tuning(job, executor=ex)
        wall = time.perf_counter() - t1
        ex.close()
        res[f"trials_per_min_{name}"] = round(60.0 * args.speed_trials / wall, 2)
        if name != "in_process":
            res[f"ray_{args.workers}_startup_s"] = round(start, 1)
    return res


def bench_batch(args: argparse.Namespace) -> dict[str, Any]:
    import shutil

    from pipeline.batch import run_batch
    from pipeline.tune.executor import LocalExecutor, RayExecutor

    samples = _samples()
    sessions = [samples[i % len(samples)] for i in range(args.batch_sessions)]
    params = Params.model_validate({"predictor": {"kind": "cv"}})
    res: dict[str, Any] = {"batch_sessions": len(sessions)}
    for name in ("serial", f"ray_{args.workers}"):
        out = Path(args.work) / f"batch_{name}"
        shutil.rmtree(out, ignore_errors=True)
        ex = LocalExecutor() if name == "serial" else RayExecutor(None, args.workers)
        t0 = time.perf_counter()
        rows = run_batch(sessions, params, out, ex)
        wall = time.perf_counter() - t0
        ex.close()
        if any(r.status != "ok" for r in rows):
            raise RuntimeError(f"batch bench: a session failed: {[r.error for r in rows if r.error]}")
        res[f"batch_sessions_per_min_{name}"] = round(60.0 * len(sessions) / wall, 2)
    return res


def _render(work: Path, sets: tuple[tuple[str, int], ...], seconds: float) -> list[str]:
    """Render (or re-use) one session per (scene, seed) under ``work/sim``; the folder name
    carries the simulator version, so sessions of another simulator are never re-used."""
    from pipeline.sim.scenes import load_scene
    from pipeline.sim.session import SIMULATOR_VERSION, simulate_session

    out = []
    for scene, seed in sets:
        d = work / "sim" / f"{scene}_s{seed}_{seconds:g}s_v{SIMULATOR_VERSION}"
        if not (d / "ground_truth.csv").is_file():
            simulate_session(load_scene(scene), seconds, seed, d)
        out.append(str(d))
    return out


def _score(params: Params, sessions: list[str]) -> dict[str, Any]:
    """Mean objective (the study's: HOTA - 0.5 x noise-ID share), HOTA, IDF1 and noise-ID
    share of ``params`` over ``sessions``, plus HOTA per session."""
    from pipeline.tune.objective import ObjectiveConfig, SessionTarget, evaluate_session

    cfg = ObjectiveConfig()
    per = [evaluate_session(params.model_dump_json(), SessionTarget(s), cfg) for s in sessions]
    n = len(per)
    return {
        "objective": round(sum(p.value for p in per) / n, 4),
        "hota": round(sum(p.details["hota"] for p in per) / n, 4),
        "idf1": round(sum(p.details["idf1"] for p in per) / n, 4),
        "noise_id_share": round(sum(p.noise_id_share for p in per) / n, 4),
        "per_session_hota": {Path(s).name: round(p.details["hota"], 4) for s, p in zip(sessions, per, strict=True)},
    }


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "-", text.replace("*", "all")).strip("-")


def bench_heldout(args: argparse.Namespace) -> dict[str, Any]:
    """A fresh study on the training seeds from ``--base`` (a bundled profile name or a params
    file, default the package defaults), then the defaults, the ``dissertation`` preset, the
    base (when it is neither) and the study's best params scored on the training and the
    held-out seeds."""
    import shutil

    from pipeline.detect.profiles import load_params_arg, load_profile
    from pipeline.tune.study import TuneJob, run_tuning

    work = Path(args.work)
    train = _render(work, TRAIN[: args.scenes], args.seconds)
    held = _render(work, HELDOUT[: args.scenes], args.seconds)
    base_name = "defaults" if args.base is None else str(args.base)
    base = Params() if args.base is None else load_params_arg(args.base)
    name = "heldout_study_" + _slug(Path(base_name).stem)
    if args.space:
        name += "_" + "_".join(_slug(s) for s in args.space)
    out_dir = work / name
    shutil.rmtree(out_dir, ignore_errors=True)  # a kept study would be continued, not re-run
    job = TuneJob(sessions=tuple(train), out_dir=str(out_dir), trials=args.trials, seed=args.seed,
                  ray=args.ray, workers=args.workers, base_params=base, include=tuple(args.space))
    t0 = time.perf_counter()
    res = run_tuning(job)
    wall = time.perf_counter() - t0
    compared: dict[str, Params] = {"defaults": Params(), "dissertation": load_profile("dissertation")}
    if base_name not in compared:
        compared["base_params"] = base
    compared["auto_tuned"] = res.best_params
    base_values = {d.path: d.default for d in res.dims}
    out: dict[str, Any] = {
        "heldout_train": [Path(s).name for s in train],
        "heldout_test": [Path(s).name for s in held],
        "heldout_base": base_name,
        "heldout_space": args.space or "all",
        "heldout_dimensions": len(res.dims),
        "heldout_trials_in_study": len(res.trials),
        "heldout_complete_trials": sum(t.state == "complete" for t in res.trials),
        "heldout_tune_minutes": round(wall / 60.0, 1),
        "heldout_best_trial": res.best_number,
        "heldout_best_train_objective": res.best_value,
        "heldout_best_params_file": res.files["best_params"],
        "heldout_changed": {
            k: [base_values.get(k), v] for k, v in sorted(res.best_values.items()) if base_values.get(k) != v
        },
    }
    for label, params in compared.items():
        out[f"heldout_{label}"] = {"train": _score(params, train), "heldout": _score(params, held)}
    return out


SECTIONS = {"speed": bench_speed, "batch": bench_batch, "heldout": bench_heldout}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pipeline.tune.bench", description=__doc__)
    p.add_argument("--only", nargs="+", choices=list(SECTIONS), default=list(SECTIONS))
    p.add_argument("--work", default="out/tune_bench", help="working folder (simulated sessions are kept here)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--limit", type=int, default=80, help="speed: frames of each sample session per trial")
    p.add_argument("--speed-trials", type=int, default=8)
    p.add_argument("--batch-sessions", type=int, default=8)
    p.add_argument("--trials", type=int, default=40, help="heldout: trials of the study")
    p.add_argument("--seconds", type=float, default=30.0, help="heldout: length of each simulated session")
    p.add_argument("--ray", default="local", help="heldout: where the study runs (local, an address, or 'none')")
    p.add_argument("--base", default=None,
                   help="heldout: params the study starts from, a bundled profile name (e.g. dissertation) or a "
                   "params file (default: the package defaults)")
    p.add_argument("--scenes", type=int, default=len(TRAIN), choices=range(1, len(TRAIN) + 1),
                   help="heldout: the first N scenes of corridor, crowd, stop_and_go, lab")
    p.add_argument("--space", nargs="+", default=[], help="heldout: search-space patterns (default: all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.ray == "none":
        args.ray = None
    Path(args.work).mkdir(parents=True, exist_ok=True)
    figures: dict[str, Any] = {}
    for name in args.only:
        r = SECTIONS[name](args)
        figures.update(r)
        if not args.json:
            print(f"== {name} ==", file=sys.stderr)
            for k, v in r.items():
                print(f"  {k}: {v}", file=sys.stderr)
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
