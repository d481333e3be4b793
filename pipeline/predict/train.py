"""Training of the displacement LSTM (Table III recipe).

Adam (lr 1e-3, weight decay 1e-5), gradient clipping at 1.0, ReduceLROnPlateau on the validation
loss, early stopping with patience 5 (the best epoch's weights are kept), batch 32 whole
sequences (grouped by length to limit padding; sequences longer than ``max_len`` are cut into
chunks), masked MSE in normalised units: sum of dx^2 + dy^2 over labelled steps / their count.
Seeded: the same data, seed and thread count give the same model.

``TrainConfig.loss`` (CLI ``--loss``) replaces the masked MSE for the pipeline recipe: the MSE
makes the model forecast the *conditional mean* of the futures (a shortened forecast between
continuing, stopping and turning back) that is rarely within the 0.30 m hit radius of any one
of them; ``distance`` (the Euclidean error, not squared: its minimiser is the geometric median)
and ``softhit`` (a smooth count of misses) target the most likely future instead.
``mse_weight`` adds that much of the MSE to the chosen loss (keeps the RMSE in check).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm import tqdm

from pipeline.predict.dataset import TrackSequence
from pipeline.predict.lstm import (
    Arch,
    DisplacementLSTM,
    Norm,
    run_sequences,
    sequence_to_features,
    sequence_to_targets,
)
from pipeline.predict.params import LOSSES, SELECT


@dataclass(frozen=True)
class TrainConfig:
    """Training settings (Table III defaults; max epochs raised from 5, early stopping decides)."""

    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-5
    grad_clip: float = 1.0
    patience: int = 5
    lr_patience: int = 2
    lr_factor: float = 0.5
    max_len: int = 256
    seed: int = 0
    threads: int = 1
    time_budget_s: float | None = None
    mirror: bool = False
    loss: str = "mse"
    mse_weight: float = 0.0
    select: str = "loss"

    def __post_init__(self) -> None:
        checks: tuple[tuple[str, float | None, float, bool], ...] = (
            # (field, value, bound, bound allowed)
            ("epochs", self.epochs, 1, True),
            ("batch_size", self.batch_size, 1, True),
            ("lr", self.lr, 0.0, False),
            ("weight_decay", self.weight_decay, 0.0, True),
            ("grad_clip", self.grad_clip, 0.0, False),
            ("patience", self.patience, 1, True),
            ("lr_patience", self.lr_patience, 0, True),
            ("max_len", self.max_len, 1, True),
            ("threads", self.threads, 1, True),
            ("time_budget_s", self.time_budget_s, 0.0, False),
            ("mse_weight", self.mse_weight, 0.0, True),
        )
        for name, v, lo, closed in checks:
            if v is None:
                continue
            if not math.isfinite(v) or v < lo or (v == lo and not closed):
                flag = "--time-budget" if name == "time_budget_s" else "--" + name.replace("_", "-")
                raise ValueError(
                    f"training setting {name} ({flag}) = {v}: expected {'>=' if closed else '>'} {lo:g}"
                )
        if not 0.0 < self.lr_factor < 1.0:
            raise ValueError(f"training setting lr_factor = {self.lr_factor}: expected between 0 and 1")


DISTANCE_EPS_M = 0.01
SOFTHIT_SIGMA_M = 0.15


@dataclass
class TrainResult:
    """The best model and the per-epoch record."""

    model: DisplacementLSTM
    history: list[dict[str, float]] = field(default_factory=list)
    best_epoch: int = 0
    best_val_loss: float = float("inf")
    train_time_s: float = 0.0
    stop_reason: str = ""


Chunk = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]


def _chunks(
    seqs: Sequence[TrackSequence], norm: Norm, max_len: int, mirror: bool = False
) -> list[Chunk]:
    """Training chunks; ``mirror`` adds every chunk mirrored in x (x -> -x, a symmetry of the
    sensor geometry about its axis), doubling the data."""
    out: list[Chunk] = []
    for s in seqs:
        if not s.mask_1s.any():
            continue
        f = sequence_to_features(s, norm)
        d, m = sequence_to_targets(s, norm)
        for a in range(0, len(s), max_len):
            if m[a : a + max_len].any():
                fc, dc, mc = f[a : a + max_len], d[a : a + max_len], m[a : a + max_len]
                out.append((fc, dc, mc))
                if mirror:
                    fm = fc.copy()
                    fm[:, 0] *= -1.0
                    fm[:, 2] *= -1.0
                    dm = dc.copy()
                    dm[:, 0] *= -1.0
                    out.append((fm, dm, mc))
    return out


def _batches(
    chunks: Sequence[Chunk], batch_size: int, rng: np.random.Generator
) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    lens = np.array([c[0].shape[0] for c in chunks], dtype=np.float64)
    order = np.argsort(lens * rng.uniform(0.9, 1.1, size=lens.shape[0]), kind="stable")
    groups = [order[a : a + batch_size] for a in range(0, order.shape[0], batch_size)]
    perm = rng.permutation(len(groups))
    out = []
    for gi in perm:
        g = groups[gi]
        lmax = int(max(chunks[i][0].shape[0] for i in g))
        nf = chunks[g[0]][0].shape[1]
        xb = np.zeros((len(g), lmax, nf), np.float32)
        yb = np.zeros((len(g), lmax, 2), np.float32)
        mb = np.zeros((len(g), lmax), bool)
        for j, i in enumerate(g):
            f, d, m = chunks[i]
            xb[j, : f.shape[0]] = f
            yb[j, : f.shape[0]] = d
            mb[j, : f.shape[0]] = m
        out.append((torch.from_numpy(xb), torch.from_numpy(yb), torch.from_numpy(mb)))
    return out


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum of ``values`` over the masked steps / number of masked steps (0 when none)."""
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp_min(1.0)


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum of dx^2 + dy^2 over masked steps / number of masked steps (normalised units)."""
    return masked_mean(((pred - target) ** 2).sum(-1), mask)


def row_loss(
    se: torch.Tensor, loss: str = "mse", mse_weight: float = 0.0, disp_scale: float = 2.5
) -> torch.Tensor:
    """Per-row loss of squared Euclidean errors ``se`` (any shape, normalised units).

    - ``mse``: se (dx^2 + dy^2).
    - ``distance``: sqrt(se + eps^2), the Euclidean error (eps = 1 cm keeps the gradient
      finite at 0); its minimiser over the possible futures is their geometric median.
    - ``softhit``: 1 - exp(-se / (2 sigma^2)), sigma = 0.15 m (the 0.30 m hit radius is 2 sigma):
      a smooth miss count, ~0 inside the radius, ~1 far outside (no pull from far futures).

    Plus ``mse_weight`` * se for the non-MSE losses. ``disp_scale``: metres per normalised unit.
    """
    if loss == "mse":
        return se
    if loss == "distance":
        eps = DISTANCE_EPS_M / disp_scale
        out = torch.sqrt(se + eps * eps)
    elif loss == "softhit":
        sig = SOFTHIT_SIGMA_M / disp_scale
        out = 1.0 - torch.exp(-se / (2.0 * sig * sig))
    else:
        raise ValueError(f"unknown loss {loss!r} (one of mse, distance, softhit)")
    return out + mse_weight * se if mse_weight else out


def mixture_nll(
    mu: torch.Tensor, log_sig: torch.Tensor, logit: torch.Tensor, target: torch.Tensor
) -> torch.Tensor:
    """Per-row negative log-likelihood of ``target`` (..., 2) under the isotropic 2-D Gaussian
    mixture (means (..., K, 2), log sigma (..., K), logits (..., K)), normalised units."""
    se = ((target[..., None, :] - mu) ** 2).sum(-1)
    logp = (
        torch.log_softmax(logit, -1)
        - 2.0 * log_sig
        - 0.5 * se * torch.exp(-2.0 * log_sig)
        - float(np.log(2.0 * np.pi))
    )
    return -torch.logsumexp(logp, -1)


def masked_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    loss: str = "mse",
    mse_weight: float = 0.0,
    disp_scale: float = 2.5,
) -> torch.Tensor:
    """Mean of :func:`row_loss` over the masked steps (``loss="mse"`` = :func:`masked_mse`)."""
    return masked_mean(row_loss(((pred - target) ** 2).sum(-1), loss, mse_weight, disp_scale), mask)


def evaluate_loss(
    model: DisplacementLSTM,
    seqs: Sequence[TrackSequence],
    norm: Norm,
    loss: str = "mse",
    mse_weight: float = 0.0,
) -> dict[str, float]:
    """Training loss (``loss``, normalised; default masked MSE), RMSE (m) and hit rate
    (<= 0.30 m) of whole-sequence forecasts."""
    feats = [sequence_to_features(s, norm) for s in seqs]
    outs = run_sequences(model, feats)
    nll = _mixture_val_nll(model, seqs, feats, norm) if loss == "mdn" else float("nan")
    se_all = []
    for s, o in zip(seqs, outs, strict=True):
        d, m = sequence_to_targets(s, norm)
        se_all.append(((o - d) ** 2).sum(-1)[m])
    se = np.concatenate(se_all) if se_all else np.zeros(0)
    if se.shape[0] == 0:
        return {"loss": float("nan"), "rmse_m": float("nan"), "hit_rate": float("nan"), "n": 0}
    err_m = np.sqrt(se) * norm.disp_scale
    if loss == "mse":
        lval = float(se.mean())
    elif loss == "mdn":
        lval = nll
    else:
        lval = float(row_loss(torch.from_numpy(se.astype(np.float64)), loss, mse_weight, norm.disp_scale).mean())
    return {
        "loss": lval,
        "rmse_m": float(np.sqrt(np.mean(err_m**2))),
        "hit_rate": float(np.mean(err_m <= 0.30)),
        "n": int(se.shape[0]),
    }


def _mixture_val_nll(
    model: DisplacementLSTM,
    seqs: Sequence[TrackSequence],
    feats: Sequence[NDArray[np.float32]],
    norm: Norm,
) -> float:
    """Mean mixture NLL over the labelled rows (one sequence at a time, no padding)."""
    tot = 0.0
    cnt = 0
    model.eval()
    with torch.no_grad():
        for s, f in zip(seqs, feats, strict=True):
            d, m = sequence_to_targets(s, norm)
            if not m.any():
                continue
            x = torch.from_numpy(f)[None]
            y, _ = model.lstm(x)
            mu, ls, lg = model.mixture_params(y, x)
            v = mixture_nll(mu, ls, lg, torch.from_numpy(d)[None])[0][torch.from_numpy(m)]
            tot += float(v.sum())
            cnt += int(m.sum())
    return tot / max(cnt, 1)


def train_model(
    train_seqs: Sequence[TrackSequence],
    val_seqs: Sequence[TrackSequence],
    cfg: TrainConfig | None = None,
    *,
    arch: Arch | None = None,
    norm: Norm | None = None,
    init: DisplacementLSTM | None = None,
    progress: bool = True,
    log: Callable[[str], Any] | None = None,
) -> TrainResult:
    """Train (or fine-tune ``init``) and return the best-validation-loss model.

    train_seqs / val_seqs: labelled sequences (rows without a +1 s target carry no loss).
    Seeded by ``cfg.seed``: torch's global generator (weight initialisation, dropout) is
    seeded inside a fork of it and torch's thread count set to ``cfg.threads``; both are
    restored on return, so the caller's torch state is untouched.
    """
    threads = torch.get_num_threads()
    try:
        with torch.random.fork_rng(devices=[]):
            return _train_model(
                train_seqs, val_seqs, cfg, arch=arch, norm=norm, init=init, progress=progress, log=log
            )
    finally:
        torch.set_num_threads(threads)


def _train_model(
    train_seqs: Sequence[TrackSequence],
    val_seqs: Sequence[TrackSequence],
    cfg: TrainConfig | None,
    *,
    arch: Arch | None,
    norm: Norm | None,
    init: DisplacementLSTM | None,
    progress: bool,
    log: Callable[[str], Any] | None,
) -> TrainResult:
    cfg = cfg or TrainConfig()
    if cfg.loss not in LOSSES:
        raise ValueError(f"unknown loss {cfg.loss!r} (one of {', '.join(LOSSES)})")
    if cfg.select not in SELECT:
        raise ValueError(f"unknown select {cfg.select!r} (one of {', '.join(SELECT)})")
    norm = norm or Norm()
    arch = arch or Arch()
    if (cfg.loss == "mdn") != bool((init.arch if init is not None else arch).mixture):
        raise ValueError("loss 'mdn' needs a mixture head (Arch.mixture > 0) and vice versa")
    emit = log if log is not None else (lambda s: print(s, file=sys.stderr))
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    model = DisplacementLSTM(init.arch if init is not None else arch)
    if init is not None:
        model.load_state_dict(init.state_dict())
    chunks = _chunks(train_seqs, norm, cfg.max_len, cfg.mirror)
    if not chunks:
        raise ValueError("training data has no labelled rows (+1 s targets)")
    if not any(s.mask_1s.any() for s in val_seqs):
        raise ValueError(
            "validation data has no labelled rows (+1 s targets); early stopping and the best "
            "epoch are chosen on them"
        )
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(
        opt, mode="min", factor=cfg.lr_factor, patience=cfg.lr_patience
    )
    res = TrainResult(model=model)
    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    def val_metrics() -> dict[str, float]:
        return evaluate_loss(model, val_seqs, norm, cfg.loss, cfg.mse_weight)

    def score(v: dict[str, float]) -> float:  # lower is better
        return -v["hit_rate"] if cfg.select == "hit" else v["loss"]

    v0 = val_metrics()
    res.best_val_loss = v0["loss"]
    best_score = score(v0)
    emit(f"epoch 0: val loss {v0['loss']:.5f} rmse {v0['rmse_m']:.3f} m hit {v0['hit_rate']:.3f}")
    bad = 0
    t0 = time.perf_counter()
    res.stop_reason = "max epochs"
    for epoch in range(1, cfg.epochs + 1):
        model.train()
        batches = _batches(chunks, cfg.batch_size, rng)
        tot = 0.0
        cnt = 0.0
        bar = tqdm(batches, desc=f"epoch {epoch}/{cfg.epochs}", disable=not progress, leave=False)
        for xb, yb, mb in bar:
            opt.zero_grad()
            if cfg.loss == "mdn":
                yl, _ = model.lstm(xb)
                loss = masked_mean(mixture_nll(*model.mixture_params(yl, xb), yb), mb)
            else:
                pred, _ = model(xb)
                loss = masked_loss(pred, yb, mb, cfg.loss, cfg.mse_weight, norm.disp_scale)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            k = float(mb.sum())
            tot += float(loss.detach()) * k
            cnt += k
            bar.set_postfix(loss=f"{tot / max(cnt, 1.0):.5f}")
        bar.close()
        v = val_metrics()
        sched.step(v["loss"])
        rec = {
            "epoch": epoch,
            "train_loss": tot / max(cnt, 1.0),
            "val_loss": v["loss"],
            "val_rmse_m": v["rmse_m"],
            "val_hit_rate": v["hit_rate"],
            "lr": float(opt.param_groups[0]["lr"]),
            "elapsed_s": time.perf_counter() - t0,
        }
        res.history.append(rec)
        improved = score(v) < best_score
        emit(
            f"epoch {epoch}: train loss {rec['train_loss']:.5f}  val loss {v['loss']:.5f}  "
            f"val rmse {v['rmse_m']:.3f} m  hit {v['hit_rate']:.3f}  lr {rec['lr']:.1e}  "
            f"{rec['elapsed_s']:.0f} s{'  *' if improved else ''}"
        )
        if improved:
            best_score = score(v)
            res.best_val_loss = v["loss"]
            res.best_epoch = epoch
            best_state = {k: t.detach().clone() for k, t in model.state_dict().items()}
            bad = 0
        else:
            bad += 1
            if bad >= cfg.patience:
                res.stop_reason = f"early stopping (no improvement for {cfg.patience} epochs)"
                break
        if cfg.time_budget_s is not None and time.perf_counter() - t0 > cfg.time_budget_s:
            res.stop_reason = f"time budget {cfg.time_budget_s:.0f} s"
            break
    res.train_time_s = time.perf_counter() - t0
    model.load_state_dict(best_state)
    model.eval()
    return res


def config_dict(cfg: TrainConfig) -> dict[str, Any]:
    return asdict(cfg)
