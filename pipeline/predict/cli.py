"""Prediction commands: ``train``, ``evaluate-prediction``, ``predict``, ``label-tracks``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from pipeline.predict.params import LOSSES, SELECT, PredictorParams


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "train",
        help="train the +1 s LSTM on a trajectory dataset CSV",
        description="Train (or with --init fine-tune) the displacement LSTM; seeded, early "
        "stopping on --val, checkpoint with metadata.",
    )
    p.add_argument("--train", required=True, help="training CSV (t,id,x,y[,vx,vy][,x_1s,y_1s,...])")
    p.add_argument("--val", required=True, help="validation CSV (early stopping, metrics)")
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
        help="RMSE and hit rate of an LSTM checkpoint beside cv and kalman",
    )
    e.add_argument("--model", default="lstm", help="checkpoint path, or lstm (= shipped default)")
    e.add_argument("--data", required=True, help="labelled CSV (x_1s,y_1s columns, or self-labelled)")
    e.add_argument("--label", choices=("auto", "columns", "self"), default="auto")
    e.add_argument("--json", action="store_true", help="print one JSON object")
    e.set_defaults(func=_evaluate)

    q = sub.add_parser(
        "predict",
        help="add causal +1 s forecasts x_pred_1s,y_pred_1s to every row of a tracks CSV",
    )
    q.add_argument("tracks", help="CSV with t,id,x,y (vx,vy optional)")
    q.add_argument("--out", required=True, help="output CSV")
    q.add_argument(
        "--model", default=None,
        help="lstm | cv | kalman | checkpoint path (default: the pipeline's default predictor)",
    )
    q.set_defaults(func=_predict)

    lab = sub.add_parser(
        "label-tracks",
        help="label pipeline-extracted tracks with ground-truth +1 s / +0.25 s positions",
    )
    lab.add_argument("tracks", help="tracks.csv from `python -m pipeline track`")
    lab.add_argument("--ground-truth", required=True, help="ground_truth.csv of the session")
    lab.add_argument("--out", required=True, help="trajectory dataset CSV to write")
    lab.add_argument("--radius", type=float, default=0.5, help="match radius (m)")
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


def _train(args: argparse.Namespace) -> int:
    from pipeline.predict.evaluate import format_table, train_and_save
    from pipeline.predict.lstm import Arch
    from pipeline.predict.train import TrainConfig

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


def _evaluate(args: argparse.Namespace) -> int:
    from pipeline.predict.api import predictor_from_name
    from pipeline.predict.evaluate import baselines, evaluate_data, format_table

    preds = {"lstm": predictor_from_name(args.model), **baselines()}
    ev = evaluate_data(args.data, preds, label=args.label)
    ev["model"] = args.model
    if args.json:
        print(json.dumps(ev, sort_keys=True))
    else:
        print(f"model: {args.model}")
        print(format_table(ev))
    return 0


def _predict(args: argparse.Namespace) -> int:
    from pipeline.predict.api import predict_table, predictor_from_name
    from pipeline.predict.dataset import read_tracks_csv, write_rows

    name = args.model or PredictorParams().kind
    if name == "none":
        name = "kalman"
    predictor = predictor_from_name(name)
    table = read_tracks_csv(args.tracks)
    pred = predict_table(predictor, table)
    header = list(table.header)
    cols = []
    for c in ("x_pred_1s", "y_pred_1s"):
        if c not in header:
            header.append(c)
        cols.append(header.index(c))
    n = len(table)
    rows_out: list[list[str]] = [[] for _ in range(n)]
    for k in range(n):
        cells = list(table.raw[k]) + [""] * (len(header) - len(table.raw[k]))
        cells[cols[0]] = f"{pred[k, 0]:.4f}"
        cells[cols[1]] = f"{pred[k, 1]:.4f}"
        rows_out[int(table.row[k])] = cells
    write_rows(args.out, [header, *rows_out])
    ok = int(np.isfinite(pred).all(axis=1).sum())
    print(f"{args.out}: {n} rows, {ok} forecasts by {predictor.name} ({name})", file=sys.stderr)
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
