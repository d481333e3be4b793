"""Rebuild the shipped +1 s model from scratch: ``python -m pipeline.predict.retrain_default``.

Steps (each skipped when its output already exists in ``--workdir``, so a run can resume):

1. ``simulate-trajectories``: 90 min training / 30 min validation (the dissertation's recipe).
2. ``simulate-session`` + ``track`` (with ``--params``, default the tuned tracking profile) +
   ``label-tracks`` for every scene x seed of the training, validation and held-out seeds:
   pipeline-extracted tracks labelled with ground-truth futures (held-out rows are also
   labelled with ``--same-id-only`` for the secondary evaluation rule).
3. ``train`` three models: ``lstm_sim`` (simulated trajectories only, the dissertation's
   recipe: masked MSE, up to 30 epochs with early stopping), ``lstm_pipeline_mse`` (pipeline-
   extracted tracks of the training seeds, x-mirror augmentation, masked MSE, up to 100 epochs;
   early stopping on the validation seeds' sessions, which are separate renders) and
   ``lstm_pipeline`` (the same data with ``PIPELINE_RECIPE``: a 3-component Gaussian-mixture
   head trained by its likelihood, forecasting the most likely component's mean instead of
   the mean future; see docs/prediction.md "Training for hits"), trained with
   ``--pipeline-seeds`` training seeds (default 3: ``lstm_pipeline``, ``lstm_pipeline_seed1``,
   ``lstm_pipeline_seed2``) because its result depends on the seed (seed 0 and 1 ended 10
   validation points apart); the rule below picks among them on validation. Plus
   ``lstm_pipeline_softhit`` (``SOFTHIT_RECIPE``: soft hit count + MSE, seed-stable).
4. ``evaluate-prediction`` of each beside cv and kalman on the validation and held-out pipeline
   tracks and on the simulated validation set; ``report.json`` holds every figure.
5. The default is chosen on the *validation* pipeline tracks only (the held-out seeds are only
   reported, never used to choose): among the models whose RMSE is at least 10 % below the
   kalman baseline's (the issue's RMSE target), the one with the highest hit rate; when none
   qualifies, the one with the lowest RMSE. ``--install`` copies it to
   ``pipeline/predict/default_lstm.pt``. A run on a finished work folder reuses
   ``report.json``'s evaluations when its recorded ``inputs`` (sha256 of every model file and
   evaluation dataset) are unchanged, so ``--install`` afterwards takes seconds.

Everything is seeded; the same code and seeds give the same data and models (CPU, one thread),
so ``--install`` reproduces the shipped model.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

SCENES = ("lab", "corridor", "crowd", "stop_and_go")
TRAIN_SEEDS = tuple(range(211, 227))  # 16 seeds x 4 scenes: hits rose with every seed added
VAL_SEEDS = (201,)
HELDOUT_SEEDS = (901,)
DEFAULT_PARAMS = "pipeline/profiles/tracking_tuned.json"
SESSION_SECONDS = 60.0
# `train` options of the shipped pipeline model (after --train/--val/--out/--seed); see
# docs/prediction.md "Training for hits" for what was measured
# the mixture's likelihood has a long plateau (every component wide) before it learns narrow
# components for standing walkers; halving the learning rate after 2 flat epochs (the default)
# froze all 3 seeds on it with the faint-echo tracks, so this recipe waits longer
PIPELINE_RECIPE = (
    "--mirror", "--epochs", "100", "--loss", "mdn", "--mixture", "3",
    "--lr-patience", "6", "--patience", "12",
)
MSE_RECIPE = ("--mirror", "--epochs", "100")  # Table III loss on the same data, for comparison
# a second mode-seeking candidate: fewer hits than the best mixture seed, but the same result
# for every seed measured and a lower RMSE (the safety net if every mixture seed fails)
SOFTHIT_RECIPE = ("--mirror", "--epochs", "60", "--loss", "softhit", "--mse-weight", "1.0")
PIPELINE_SEEDS = 3  # the mixture's outcome varies with the training seed: train 3, pick on validation
RMSE_MARGIN = 0.9  # eligible default: RMSE <= 0.9 x kalman's on the validation tracks


def choose_default(val: dict[str, dict[str, Any]]) -> str:
    """Name of the default model from each model's ``evaluate-prediction`` results on the
    validation pipeline tracks (``{name: {"lstm": {...}, "kalman": {...}}}``): the highest hit
    rate among those with RMSE <= RMSE_MARGIN x kalman's, else the lowest RMSE."""
    ok = [k for k, r in val.items() if r["lstm"]["rmse_m"] <= RMSE_MARGIN * r["kalman"]["rmse_m"]]
    if ok:
        return max(ok, key=lambda k: (val[k]["lstm"]["hit_rate"], -val[k]["lstm"]["rmse_m"]))
    return min(val, key=lambda k: val[k]["lstm"]["rmse_m"])


def input_digests(files: list[Path]) -> dict[str, str]:
    """sha256 of each file (by file name): what a report's evaluations were computed from."""
    import hashlib

    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in files}


def reusable_evaluations(
    report_file: Path, models: list[tuple[str, Path]], data: list[Path]
) -> dict[str, Any] | None:
    """The ``models`` block of an earlier ``report.json`` when it can stand for a new
    evaluation (so ``--install`` on a finished work folder does not re-evaluate every model):
    it evaluates exactly these model names, and its ``inputs`` (`input_digests` of the model
    files and the datasets in ``data``) equal the files' digests now. None otherwise."""
    if not report_file.is_file():
        return None
    try:
        earlier = json.loads(report_file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    block = earlier.get("models") if isinstance(earlier, dict) else None
    if not isinstance(block, dict) or set(block) != {name for name, _ in models}:
        return None
    files = [m for _, m in models] + data
    if not all(p.is_file() for p in files) or earlier.get("inputs") != input_digests(files):
        return None
    return block


def _run(cmd: list[str], log: Path) -> None:
    print("+ " + " ".join(cmd), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    with open(log, "a", encoding="utf-8") as fh:
        fh.write("+ " + " ".join(cmd) + "\n")
        fh.flush()
        rc = subprocess.call(cmd, stdout=fh, stderr=fh)
    if rc != 0:
        raise SystemExit(f"command failed ({rc}): {' '.join(cmd)}; see {log}")
    print(f"  done in {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


def _pipe(*args: str) -> list[str]:
    return [sys.executable, "-m", "pipeline", *args]


def session_dataset(
    work: Path, scene: str, seed: int, seconds: float, log: Path, params: str | None = None,
    same_id_only: bool = False,
) -> Path:
    """Render, track and label one session; returns the labelled dataset CSV."""
    sess = work / "sessions" / f"{scene}_{seed}"
    trk = work / "tracks" / f"{scene}_{seed}"
    lab = work / ("labelled_same_id" if same_id_only else "labelled") / f"{scene}_{seed}.csv"
    if lab.exists():
        return lab
    if not (sess / "ground_truth.csv").exists():
        _run(
            _pipe("simulate-session", "--scene", scene, "--seed", str(seed),
                  "--seconds", f"{seconds:g}", "--out", str(sess)),
            log,
        )
    if not (trk / "tracks.csv").exists():
        extra = ["--params", params] if params else []  # '' = package defaults
        _run(_pipe("track", str(sess), "--out", str(trk), *extra, "--predictor", "none", "--no-progress"), log)
    _run(
        _pipe("label-tracks", str(trk / "tracks.csv"), "--ground-truth",
              str(sess / "ground_truth.csv"), "--out", str(lab), "--id-prefix", f"{scene}{seed}-",
              *(["--same-id-only"] if same_id_only else [])),
        log,
    )
    return lab


def _eval(model: Path | str, data: Path, log: Path) -> dict[str, Any]:
    out = subprocess.run(
        _pipe("evaluate-prediction", "--model", str(model), "--data", str(data), "--json"),
        check=True, capture_output=True, text=True,
    )
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(out.stderr)
    return dict(json.loads(out.stdout))


KF_ACCEL = (0.1, 0.3, 0.5, 1.0, 2.0, 4.0)
KF_MEAS = (0.05, 0.1, 0.2, 0.3, 0.5)


def tune_kalman(data: Path) -> dict[str, Any]:
    """Grid search of the kalman baseline's noise settings on ``data`` (training tracks only).

    Returns every grid point's RMSE and the best (accel_std, meas_std); the package defaults
    in ``PredictorParams`` are set from this on the pipeline training tracks, so the baseline
    every report shows is a tuned one, not a straw man.
    """
    from pipeline.metrics.prediction import euclidean_errors, summarize
    from pipeline.predict.dataset import read_tracks_csv, targets_of
    from pipeline.predict.kalman import KalmanPredictor

    table = read_tracks_csv(data, confirmed_only=True)
    t1, _ = targets_of(table)
    grid = []
    for a in KF_ACCEL:
        for m in KF_MEAS:
            r = summarize(euclidean_errors(KalmanPredictor(accel_std=a, meas_std=m).predict_table(table), t1))
            grid.append({"accel_std": a, "meas_std": m, "rmse_m": r["rmse_m"], "hit_rate": r["hit_rate"]})
    best = min(grid, key=lambda g: g["rmse_m"])
    return {"data": str(data), "grid": grid, "best": best}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.predict.retrain_default", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", default="build/retrain_default", help="data, models and report")
    ap.add_argument("--seed", type=int, default=0, help="training seed")
    ap.add_argument("--seconds", type=float, default=SESSION_SECONDS, help="seconds per session")
    ap.add_argument("--train-seeds", type=int, nargs="*", default=list(TRAIN_SEEDS))
    ap.add_argument("--val-seeds", type=int, nargs="*", default=list(VAL_SEEDS))
    ap.add_argument("--heldout-seeds", type=int, nargs="*", default=list(HELDOUT_SEEDS))
    ap.add_argument("--scenes", nargs="*", default=list(SCENES))
    ap.add_argument("--params", default=DEFAULT_PARAMS,
                    help=f"Params JSON for `track` (default {DEFAULT_PARAMS}; '' = package defaults)")
    ap.add_argument("--pipeline-seeds", type=int, default=PIPELINE_SEEDS,
                    help=f"training seeds of the recipe model (--seed, --seed + 1, ...; default {PIPELINE_SEEDS})")
    ap.add_argument("--data-only", action="store_true", help="stop after building the data")
    ap.add_argument("--install", action="store_true", help="copy the best model to the package")
    args = ap.parse_args(argv)

    from pipeline.predict.dataset import concat_csvs

    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    log = work / "log.txt"
    sim_train = work / "sim_train.csv"
    sim_val = work / "sim_val.csv"
    if not sim_train.exists():
        _run(_pipe("simulate-trajectories", "--minutes", "90", "--seed", "1", "--out", str(sim_train)), log)
    if not sim_val.exists():
        _run(_pipe("simulate-trajectories", "--minutes", "30", "--seed", "2", "--out", str(sim_val)), log)

    # held-out first: it is what every report needs
    sets: dict[str, list[Path]] = {"heldout": [], "val": [], "train": []}
    for name, seeds in (("heldout", args.heldout_seeds), ("val", args.val_seeds), ("train", args.train_seeds)):
        for seed in seeds:
            for scene in args.scenes:
                sets[name].append(session_dataset(work, scene, seed, args.seconds, log, args.params))
    for name, files in sets.items():
        concat_csvs(files, work / f"pipeline_{name}.csv")
    concat_csvs(
        [session_dataset(work, sc, seed, args.seconds, log, args.params, same_id_only=True)
         for seed in args.heldout_seeds for sc in args.scenes],
        work / "pipeline_heldout_same_id.csv",
    )
    tuning = tune_kalman(work / "pipeline_train.csv")
    (work / "kalman_tuning.json").write_text(json.dumps(tuning, indent=1))
    print(f"kalman tuned on pipeline_train.csv: {tuning['best']}", file=sys.stderr)
    if args.data_only:
        return 0

    models = work / "models"
    m_sim = models / "lstm_sim.pt"
    m_pipe = models / "lstm_pipeline.pt"
    m_mse = models / "lstm_pipeline_mse.pt"
    m_soft = models / "lstm_pipeline_softhit.pt"
    common = ["--threads", "1", "--no-progress"]
    recipe_models = [("lstm_pipeline", m_pipe, args.seed)] + [
        (f"lstm_pipeline_seed{k}", models / f"lstm_pipeline_seed{k}.pt", args.seed + k)
        for k in range(1, args.pipeline_seeds)
    ]
    if not m_sim.exists():
        _run(
            _pipe("train", "--train", str(sim_train), "--val", str(sim_val), "--out", str(m_sim),
                  "--epochs", "30", "--seed", str(args.seed), *common),
            log,
        )
    runs = [(m_mse, args.seed, MSE_RECIPE), (m_soft, args.seed, SOFTHIT_RECIPE)]
    runs += [(p, sd, PIPELINE_RECIPE) for _, p, sd in recipe_models]
    for out, seed, recipe in runs:
        if not out.exists():
            _run(
                _pipe("train", "--train", str(work / "pipeline_train.csv"), "--val",
                      str(work / "pipeline_val.csv"), "--out", str(out), "--seed", str(seed),
                      *common, *recipe),
                log,
            )
    report: dict[str, Any] = {
        "models": {}, "heldout_files": [str(p) for p in sets["heldout"]],
        "params": args.params, "train_seeds": args.train_seeds, "val_seeds": args.val_seeds,
        "heldout_seeds": args.heldout_seeds,
    }
    named = [("lstm_sim", m_sim), ("lstm_pipeline_mse", m_mse), ("lstm_pipeline_softhit", m_soft)]
    all_models = named + [(n, p) for n, p, _ in recipe_models]
    data_files = [work / f"pipeline_{k}.csv" for k in ("val", "heldout", "heldout_same_id")] + [sim_val]
    earlier = reusable_evaluations(work / "report.json", all_models, data_files)
    if earlier is not None:
        print("report.json evaluated these very models and datasets: its figures are reused", file=sys.stderr)
        report["models"] = earlier
    report["inputs"] = input_digests([m for _, m in all_models] + data_files)
    for name, path in all_models if earlier is None else []:
        report["models"][name] = {
            "pipeline_val": _eval(path, work / "pipeline_val.csv", log),
            "pipeline_heldout": _eval(path, work / "pipeline_heldout.csv", log),
            "pipeline_heldout_same_id": _eval(path, work / "pipeline_heldout_same_id.csv", log),
            "sim_val": _eval(path, sim_val, log),
        }
    best = choose_default({k: v["pipeline_val"]["results"] for k, v in report["models"].items()})
    report["default"] = best
    report["recipe"] = {
        "lstm_pipeline": list(PIPELINE_RECIPE), "lstm_pipeline_mse": list(MSE_RECIPE),
        "lstm_pipeline_softhit": list(SOFTHIT_RECIPE),
        "pipeline_seeds": [sd for _, _, sd in recipe_models],
    }
    (work / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True))
    print(json.dumps({k: {s: v[s]["results"] for s in v} for k, v in report["models"].items()}, indent=1))
    print(f"best on validation pipeline tracks: {best}")
    if args.install:
        from pipeline.predict.params import DEFAULT_MODEL_PATH

        shutil.copyfile(models / f"{best}.pt", DEFAULT_MODEL_PATH)
        print(f"installed {best} as {DEFAULT_MODEL_PATH}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
