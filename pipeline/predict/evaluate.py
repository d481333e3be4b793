"""Evaluation of predictors on labelled data, and the train-and-save recipe used by the CLI."""

from __future__ import annotations

import platform
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.metrics.prediction import euclidean_errors, summarize
from pipeline.predict.api import predict_table
from pipeline.predict.dataset import (
    build_sequences,
    describe,
    read_tracks_csv,
    targets_of,
)
from pipeline.predict.lstm import (
    Arch,
    LSTMPredictor,
    Norm,
    count_parameters,
    load_checkpoint,
    save_checkpoint,
)
from pipeline.predict.params import PredictorParams
from pipeline.predict.train import TrainConfig, config_dict, train_model
from pipeline.predict.types import Predictor


def baselines(params: PredictorParams | None = None) -> dict[str, Predictor]:
    """The cv and kalman baselines with the given (default) settings."""
    from pipeline.predict.api import make_predictor

    p = params or PredictorParams()
    out: dict[str, Predictor] = {}
    for k in ("cv", "kalman"):
        pr = make_predictor(p.model_copy(update={"kind": k}))
        assert pr is not None
        out[k] = pr
    return out


def evaluate_data(
    data_path: str | Path, predictors: Mapping[str, Predictor], *, label: str = "auto"
) -> dict[str, Any]:
    """RMSE / hit rate of each predictor on the labelled rows of one data CSV.

    Every predictor sees the same rows: the confirmed rows of the file, each forecast causally
    from its id's history; metrics are over the rows with a +1 s target.
    """
    table = read_tracks_csv(data_path, confirmed_only=True)
    t1, _ = targets_of(table, label=label)
    res: dict[str, Any] = {}
    for name, pr in predictors.items():
        t0 = time.perf_counter()
        pred = predict_table(pr, table)
        err = euclidean_errors(pred, t1)
        res[name] = summarize(err)
        res[name]["seconds"] = round(time.perf_counter() - t0, 3)
    return {
        "data": str(data_path),
        "rows": len(table),
        "labelled_rows": int(np.isfinite(t1).all(axis=1).sum()),
        "results": res,
    }


def format_table(ev: Mapping[str, Any]) -> str:
    """Human-readable table of :func:`evaluate_data` output."""
    lines = [
        f"{ev['data']}: {ev['labelled_rows']} labelled rows of {ev['rows']}",
        f"{'predictor':<12}{'RMSE (m)':>10}{'hit <=0.30 m':>14}{'hits/n':>16}",
    ]
    for name, r in ev["results"].items():
        lines.append(
            f"{name:<12}{r['rmse_m']:>10.3f}{100 * r['hit_rate']:>13.1f}%"
            f"{str(r['hits']) + '/' + str(r['n']):>16}"
        )
    return "\n".join(lines)


def train_and_save(
    train_path: str | Path,
    val_path: str | Path,
    out_path: str | Path,
    cfg: TrainConfig,
    *,
    init_path: str | Path | None = None,
    progress: bool = True,
    label: str = "auto",
    extra_meta: Mapping[str, Any] | None = None,
    arch: Arch | None = None,
) -> dict[str, Any]:
    """Train on ``train_path``, early-stop on ``val_path``, save the checkpoint with metadata.

    Returns the metadata (also stored in the checkpoint): architecture, normalisation, data
    descriptions, training record and the validation metrics of lstm, cv and kalman.
    """
    train_seqs = build_sequences(read_tracks_csv(train_path, confirmed_only=True), label=label)
    val_seqs = build_sequences(read_tracks_csv(val_path, confirmed_only=True), label=label)
    for role, path, seqs in (("training", train_path, train_seqs), ("validation", val_path, val_seqs)):
        if not any(s.mask_1s.any() for s in seqs):
            raise ValueError(
                f"{path}: {role} data has no labelled rows (no confirmed row with a +1 s "
                f"target, label={label}); expected x_1s,y_1s values or tracks long enough to "
                "label themselves"
            )
    init = None
    norm = Norm()
    arch = arch or Arch()
    if init_path is not None:
        init, norm, _ = load_checkpoint(init_path)
        arch = init.arch
    print(
        f"train: {describe(train_path, train_seqs)}\nval: {describe(val_path, val_seqs)}",
        file=sys.stderr,
    )
    res = train_model(
        train_seqs, val_seqs, cfg, arch=arch, norm=norm, init=init, progress=progress
    )
    model = res.model
    meta: dict[str, Any] = {
        "architecture": {
            "type": "LSTM + Linear head, whole sequence, output at every step",
            "inputs": "backward-difference velocity (dx/dt, dy/dt) and source velocity (vx, vy), / v_scale",
            "output": "+1 s displacement from the current row / (v_scale * horizon)"
            + (
                f"; {arch.mixture}-component Gaussian mixture, forecast = mean of the "
                "component with the highest density peak"
                if arch.mixture
                else ""
            ),
            "parameters": count_parameters(model),
        },
        "data": {
            "train": describe(train_path, train_seqs),
            "val": describe(val_path, val_seqs),
            "label": label,
        },
        "training": {
            "config": config_dict(cfg),
            "init": None if init_path is None else str(init_path),
            "best_epoch": res.best_epoch,
            "best_val_loss": res.best_val_loss,
            "epochs_run": len(res.history),
            "stop_reason": res.stop_reason,
            "train_time_s": round(res.train_time_s, 1),
            "history": res.history,
            "torch": str(torch.__version__),
            "machine": f"{platform.machine()} {torch.get_num_threads()} threads",
        },
    }
    if extra_meta:
        meta.update(dict(extra_meta))
    predictor = LSTMPredictor(model, norm, meta)
    preds: dict[str, Predictor] = {"lstm": predictor, **baselines()}
    meta["metrics"] = {"val": evaluate_data(val_path, preds, label=label)}
    save_checkpoint(out_path, model, norm, meta)
    return meta
