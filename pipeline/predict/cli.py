"""Prediction commands: ``train``, ``evaluate-prediction``, ``predict``, ``label-tracks``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pipeline.predict.params import LOSSES, SELECT, PredictorParams

MODEL_CHOICES = "imm | lstm | lstm_dissertation | cv | kalman | stay | path of a checkpoint (.pt)"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "train",
        help="train the +1 s LSTM on a trajectory dataset CSV",
        description="Train (or with --init fine-tune) the displacement LSTM; seeded, early "
        "stopping on --val, checkpoint with metadata.",
    )
    p.add_argument(
        "--recipe", choices=("default", "dissertation"), default="default",
        help="dissertation: the published Table III model (absolute x, y, vx, vy inputs with "
        "x/3, (y-0.1)/3.5, v/5, 4 x 80 LSTM, masked MSE, at most 5 epochs) as the "
        "lstm_dissertation kind; --train/--val default to 90 / 30 min of simulate-trajectories "
        "(seeds 1 / 2); the other options are the recipe's (only --seed, --threads apply)",
    )
    p.add_argument("--train", default=None, help="training CSV (t,id,x,y[,vx,vy][,x_1s,y_1s,...])")
    p.add_argument("--val", default=None, help="validation CSV (early stopping, metrics)")
    p.add_argument("--out", required=True, help="checkpoint to write (.pt)")
    p.add_argument("--init", default=None, help="checkpoint to fine-tune from")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--epochs", type=int, default=30, help="maximum epochs (early stopping, --patience)")
    p.add_argument("--patience", type=int, default=5,
                   help="early stopping: epochs without a better validation score (Table III: 5)")
    p.add_argument("--lr-patience", type=int, default=2,
                   help="ReduceLROnPlateau: epochs without a better validation loss before the "
                   "learning rate is halved (default 2)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (1: fastest on a shared machine)")
    p.add_argument("--time-budget", type=float, default=None, help="stop after this many seconds")
    p.add_argument(
        "--label", choices=("auto", "columns", "self"), default="auto",
        help="targets from the x_1s,y_1s columns (auto: when present) or the track itself",
    )
    p.add_argument(
        "--mirror", action="store_true", help="augment with every sequence mirrored in x"
    )
    p.add_argument(
        "--loss", choices=LOSSES, default=None,
        help="training loss: mse (Table III, forecasts the mean future; the default), distance "
        "(Euclidean error: the geometric median), softhit (smooth miss count within 0.30 m), "
        "mdn (mixture negative log-likelihood, needs --mixture K); with --init the default is "
        "the init model's loss (and --mse-weight)",
    )
    p.add_argument(
        "--mixture", type=int, default=0,
        help="K > 0: Gaussian-mixture head of K components (use with --loss mdn; with --init "
        "the init model's head is kept)",
    )
    p.add_argument("--mse-weight", type=float, default=None, help="add this much MSE to --loss (default 0)")
    p.add_argument(
        "--select", choices=SELECT, default="loss",
        help="best epoch / early stopping by validation loss or by validation hit rate",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)

    e = sub.add_parser(
        "evaluate-prediction",
        help="the prediction table: every predictor on real-trajectory validation (5 conditions), "
        "simulated validation and held-out pipeline tracks; or, with --data, one CSV",
        description="Without --data: RMSE / hit (<= 0.30 m) of every predictor (1 s, causal) on "
        "the UCY validation people in five conditions, 30 min of simulated validation and, with "
        "--tracks or --heldout-work, pipeline tracks of held-out rendered sessions; prints the "
        "markdown table and the default the selection rule picks (docs/prediction.md). With "
        "--data: --model beside the cv and kalman baselines on one labelled CSV.",
    )
    e.add_argument(
        "--model", default=None,
        help=f"with --data: {MODEL_CHOICES} (default: the default kind, PredictorParams().kind)",
    )
    e.add_argument("--data", default=None, help="labelled CSV (x_1s,y_1s columns, or self-labelled)")
    e.add_argument("--tracks", nargs="*", default=(), help="labelled pipeline-track CSVs (label-tracks output) for the held-out row")
    e.add_argument(
        "--heldout-work", default=None,
        help="folder to render, track (--heldout-params) and label the held-out sessions in "
        "(lab, corridor, crowd, stop_and_go, seed 901, 60 s; reused when present)",
    )
    e.add_argument("--heldout-params", default="pipeline/profiles/tracking_tuned.json",
                   help="params of `track` for the held-out sessions ('' = package defaults)")
    e.add_argument("--sim-minutes", type=float, default=30.0, help="simulated validation minutes (0: skip)")
    e.add_argument("--predictors", default=None, help="comma-separated kinds (default: all)")
    e.add_argument("--plot", default=None, help="also write a PNG of the real-trajectory rows")
    e.add_argument("--label", choices=("auto", "columns", "self"), default="auto")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_evaluate)

    q = sub.add_parser(
        "predict",
        help="add causal +1 s forecasts x_pred_1s,y_pred_1s to the rows of a tracks CSV",
        description="Forecasts every row from its id's earlier rows. When the CSV has a status "
        "column (tracks.csv from `track`), only rows with status=confirmed are measured history "
        "and get a forecast; other rows (coasting: the tracker's own guesses) are written with "
        "empty x_pred_1s,y_pred_1s, as `track` writes them, and (with a frame column) an id's "
        "history restarts where the tracker stopped reporting it, as in `track`; so the "
        "forecasts match track's, up to the CSV's 0.1 mm rounding.",
    )
    q.add_argument("tracks", help="CSV with t,id,x,y (vx,vy and status optional)")
    q.add_argument("--out", required=True, help="output CSV")
    q.add_argument(
        "--model", default=None,
        help=f"{MODEL_CHOICES}; default: the --params file's predictor.kind (and model_path), "
        "else the default kind (PredictorParams().kind)",
    )
    q.add_argument(
        "--params", default=None,
        help="params JSON/YAML whose predictor block sets the predictor (kind, model_path, "
        "max_gap_s, kalman settings); default: built-in PredictorParams",
    )
    q.set_defaults(func=_predict)

    lab = sub.add_parser(
        "label-tracks",
        help="label pipeline-extracted tracks with ground-truth +1 s / +0.25 s positions",
    )
    lab.add_argument("tracks", help="tracks.csv from `python -m pipeline track`")
    lab.add_argument("--ground-truth", required=True, help="ground_truth.csv of the session")
    lab.add_argument("--out", required=True, help="trajectory dataset CSV to write")
    lab.add_argument("--radius", type=float, default=0.5, help="match radius (m, > 0)")
    lab.add_argument("--id-prefix", default="", help="prefix for ids (unique across sessions)")
    lab.add_argument(
        "--same-id-only", action="store_true",
        help="label a row only when the track's row 1 s later is matched to the same pedestrian",
    )
    lab.set_defaults(func=_label)


def init_loss(init: str | None, loss: str | None, mse_weight: float | None) -> tuple[str, float]:
    """The training loss and MSE weight: as given, else the ``init`` checkpoint's (so that
    fine-tuning a mixture model keeps its likelihood loss), else Table III's masked MSE."""
    if init is not None and (loss is None or mse_weight is None):
        from pipeline.predict.lstm import load_checkpoint

        _, _, meta = load_checkpoint(init)
        cfg = meta.get("training", {}).get("config", {})
        loss = loss if loss is not None else str(cfg.get("loss", "mse"))
        mse_weight = mse_weight if mse_weight is not None else float(cfg.get("mse_weight", 0.0))
    return (loss or "mse"), (mse_weight or 0.0)


def _train_dissertation(args: argparse.Namespace) -> int:
    from pipeline.predict.benchmark import sim_validation
    from pipeline.predict.dataset import build_sequences
    from pipeline.predict.lstm_dissertation import DissertationRecipe, save, train_dissertation

    def seqs(path: str | None, minutes: float, seed: int, role: str) -> tuple[list, str]:  # type: ignore[type-arg]
        if path is not None:
            from pipeline.predict.dataset import read_tracks_csv

            return build_sequences(read_tracks_csv(path, confirmed_only=True)), path
        return build_sequences(sim_validation(minutes, seed, velocities=True)), (
            f"simulate-trajectories --minutes {minutes:g} --seed {seed} ({role})"
        )

    tr, tr_src = seqs(args.train, 90.0, 1, "training")
    va, va_src = seqs(args.val, 30.0, 2, "validation")
    model, rec = train_dissertation(tr, va, DissertationRecipe(seed=args.seed, threads=args.threads))
    meta = {
        "command": "python -m pipeline " + " ".join(sys.argv[1:]),
        "data": {"train": tr_src, "val": va_src, "train_sequences": len(tr), "val_sequences": len(va)},
        "training": rec,
    }
    save(args.out, model, meta)
    print(f"saved {args.out}: best epoch {rec['best_epoch']} of {len(rec['history'])}, "
          f"{rec['train_time_s']:.0f} s, val RMSE {rec['history'][-1]['val_rmse_m']:.3f} m (last epoch)")
    return 0


def _train(args: argparse.Namespace) -> int:
    if args.recipe == "dissertation":
        return _train_dissertation(args)
    if args.train is None or args.val is None:
        raise ValueError("train: --train and --val are required (except with --recipe dissertation)")
    from pipeline.predict.evaluate import format_table, train_and_save
    from pipeline.predict.lstm import Arch
    from pipeline.predict.train import TrainConfig

    if args.mixture < 0:
        raise ValueError(f"--mixture {args.mixture}: expected K >= 1 components (with --loss mdn) or 0")
    if args.init is None and (args.mixture > 0) != (args.loss == "mdn"):
        raise ValueError("--mixture needs --loss mdn (and --loss mdn needs --mixture K)")
    loss, mse_weight = init_loss(args.init, args.loss, args.mse_weight)
    cfg = TrainConfig(
        epochs=args.epochs, lr=args.lr, seed=args.seed, threads=args.threads,
        time_budget_s=args.time_budget, mirror=args.mirror, loss=loss,
        mse_weight=mse_weight, select=args.select, patience=args.patience,
        lr_patience=args.lr_patience,
    )
    meta = train_and_save(
        args.train, args.val, args.out, cfg, init_path=args.init,
        progress=not args.no_progress, label=args.label,
        extra_meta={"command": "python -m pipeline " + " ".join(sys.argv[1:])},
        arch=Arch(mixture=args.mixture),
    )
    tr = meta["training"]
    print(
        f"saved {args.out}: best epoch {tr['best_epoch']} of {tr['epochs_run']} "
        f"({tr['stop_reason']}), {tr['train_time_s']:.0f} s"
    )
    print(format_table(meta["metrics"]["val"]))
    return 0


def _evaluate_all(args: argparse.Namespace) -> int:
    from pipeline.predict.benchmark import PREDICTORS, evaluate_all, heldout_tracks, markdown

    tracks = [str(t) for t in args.tracks]
    if args.heldout_work:
        tracks += [str(p) for p in heldout_tracks(args.heldout_work, args.heldout_params or None)]
    names = PREDICTORS if args.predictors is None else tuple(n.strip() for n in args.predictors.split(","))
    ev = evaluate_all(names, tracks=tracks, sim_minutes=args.sim_minutes)
    if args.plot:
        from pipeline.predict.benchmark import plot

        plot(ev, args.plot)
    if args.json:
        print(json.dumps(ev, sort_keys=True))
    else:
        print(markdown(ev))
        print(f"\ndefault by the rule (lowest mean real-trajectory RMSE, never above kalman): {ev['default']}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    if args.data is None:
        return _evaluate_all(args)
    from pipeline.predict.api import predictor_from_name
    from pipeline.predict.evaluate import baselines, evaluate_data, format_table

    model = predictor_from_name(args.model or PredictorParams().kind)
    preds = {model.name: model, **{k: v for k, v in baselines().items() if k != model.name}}
    ev = evaluate_data(args.data, preds, label=args.label)
    if ev["labelled_rows"] == 0:
        raise ValueError(
            f"{args.data}: no labelled rows (no confirmed row with a +1 s target, label={args.label}); "
            "expected x_1s,y_1s values or tracks long enough to label themselves"
        )
    ev["model"] = args.model or PredictorParams().kind
    if args.json:
        print(json.dumps(ev, sort_keys=True))
    else:
        print(f"model: {ev['model']}")
        print(format_table(ev))
    return 0


def _predict(args: argparse.Namespace) -> int:
    from pipeline.predict.api import predict_table, predictor_from_name, spread_table
    from pipeline.predict.dataset import read_tracks_csv, split_unreported, write_rows

    settings = PredictorParams()
    if args.params is not None:
        from pipeline.detect.profiles import load_params_file

        settings = load_params_file(args.params).predictor
    name = args.model
    if name is None:
        if settings.kind == "none":
            raise ValueError(
                f"{args.params}: predictor.kind: 'none' runs no predictor; predict needs one "
                f"(give --model {MODEL_CHOICES}, or another kind)"
            )
        lstm_kinds = ("lstm", "lstm_dissertation")
        name = settings.model_path if settings.kind in lstm_kinds and settings.model_path else settings.kind
    predictor = predictor_from_name(name, settings)
    full = read_tracks_csv(args.tracks)
    has_status = "status" in full.header
    table = split_unreported(full.confirmed(), full) if has_status else full
    pred = predict_table(predictor, table)
    sigma = spread_table(predictor, table)
    by_row = {int(r): k for k, r in enumerate(table.row)}
    header = list(full.header)
    cols = []
    names = ("x_pred_1s", "y_pred_1s") + (("sigma_pred_1s",) if sigma is not None else ())
    for c in names:
        if c not in header:
            header.append(c)
        cols.append(header.index(c))
    n = len(full)
    rows_out: list[list[str]] = [[] for _ in range(n)]
    for j in range(n):
        r = int(full.row[j])
        cells = list(full.raw[j]) + [""] * (len(header) - len(full.raw[j]))
        k = by_row.get(r)
        cells[cols[0]] = "" if k is None else f"{pred[k, 0]:.4f}"
        cells[cols[1]] = "" if k is None else f"{pred[k, 1]:.4f}"
        if sigma is not None:
            cells[cols[2]] = "" if k is None else f"{sigma[k]:.4f}"
        rows_out[r] = cells
    write_rows(args.out, [header, *rows_out])
    ok = int(np.isfinite(pred).all(axis=1).sum())
    skipped = f", {n - len(table)} not confirmed (no forecast)" if has_status else ""
    print(
        f"{args.out}: {n} rows{skipped}, {ok} forecasts by {predictor.name} ({name})", file=sys.stderr
    )
    return 0


def _label(args: argparse.Namespace) -> int:
    from pipeline.predict.dataset import label_tracks_from_ground_truth

    rows = label_tracks_from_ground_truth(
        args.tracks, args.ground_truth, args.out, match_radius_m=args.radius,
        id_prefix=args.id_prefix, same_id_only=args.same_id_only,
    )
    lab = sum(1 for r in rows[1:] if r[-1] != "")
    print(f"{Path(args.out)}: {len(rows) - 1} confirmed rows, {lab} labelled (+1 s)", file=sys.stderr)
    return 0
