"""``lstm_dissertation``: the published Table III LSTM, as described, for reproduction.

Model: LSTM(4 -> 80, 4 layers, dropout 0.1) + Linear(80 -> 2) at every time step, run over a
whole gap-free track sequence (causal: step k sees rows 0..k). Inputs per row: (x, y, vx, vy)
with the dissertation's physics-based normalisation x / 3, (y - 0.1) / 3.5, vx / 5, vy / 5
(vx, vy: the source's velocity, else the backward difference inside the sequence, 0 on its
first row); output: the +1 s *absolute* position in the same normalisation as x, y.
Training (:func:`train_dissertation`): masked MSE in the normalised space (sum of dx^2 + dy^2
over labelled steps / their count), Adam lr 1e-3, weight decay 1e-5, gradient clip 1.0,
ReduceLROnPlateau (factor 0.5, patience 2), early stopping patience 5, batch 32 sequences,
at most 5 epochs; the best-validation-loss epoch is kept. Data: the dissertation's simulated
trajectories (90 min training, 30 min validation; `pipeline.sim.trajectories`).

Not translation invariant (absolute positions in, absolute positions out): it is meant for
the dissertation's field of view (x -3..3 m, y 0.1..3.6 m), as published.
"""

from __future__ import annotations

import pickle
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from pipeline.predict.dataset import DEFAULT_MAX_GAP_S, TrackSequence, TrackTable, build_sequences
from pipeline.predict.types import History

CHECKPOINT_FORMAT = "echotrack-lstm-dissertation/1"
DISSERTATION_MODEL_PATH = Path(__file__).with_name("dissertation_lstm.pt")
X_SCALE = 3.0
Y_OFFSET = 0.1
Y_SCALE = 3.5
V_SCALE = 5.0


@dataclass(frozen=True)
class DissertationRecipe:
    """Table III: the training settings (units: lr per step, seconds)."""

    hidden: int = 80
    layers: int = 4
    dropout: float = 0.1
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-5
    grad_clip: float = 1.0
    patience: int = 5
    lr_patience: int = 2
    epochs: int = 5
    seed: int = 0
    threads: int = 1


class DissertationLSTM(nn.Module):
    """LSTM(4 -> hidden, layers, dropout) + Linear(hidden -> 2); (B, L, 4) -> (B, L, 2)."""

    def __init__(self, hidden: int = 80, layers: int = 4, dropout: float = 0.1) -> None:
        super().__init__()
        self.hidden = hidden
        self.layers = layers
        self.dropout = dropout
        self.lstm = nn.LSTM(4, hidden, num_layers=layers, dropout=dropout if layers > 1 else 0.0, batch_first=True)
        self.head = nn.Linear(hidden, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y, _ = self.lstm(x)
        return self.head(y)  # type: ignore[no-any-return]


def features(t: NDArray[np.float64], x: NDArray[np.float64], y: NDArray[np.float64],
             vx: NDArray[np.float64] | None, vy: NDArray[np.float64] | None) -> NDArray[np.float32]:
    """(L, 4) normalised inputs of one gap-free sequence (module docstring)."""
    if vx is None or vy is None:
        vx = np.zeros_like(x)
        vy = np.zeros_like(y)
        if x.shape[0] > 1:
            dt = np.diff(t)
            vx[1:] = np.diff(x) / dt
            vy[1:] = np.diff(y) / dt
    f = np.stack([x / X_SCALE, (y - Y_OFFSET) / Y_SCALE, vx / V_SCALE, vy / V_SCALE], axis=1)
    return f.astype(np.float32)


def denorm(out: NDArray[np.float32]) -> NDArray[np.float64]:
    """(L, 2) normalised positions -> metres."""
    o = out.astype(np.float64)
    return np.stack([o[:, 0] * X_SCALE, o[:, 1] * Y_SCALE + Y_OFFSET], axis=1)


def _seq_arrays(s: TrackSequence) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]:
    f = s.features
    m = s.mask_1s
    tgt = np.zeros((len(s), 2), np.float32)
    tgt[m, 0] = s.target_1s[m, 0] / X_SCALE
    tgt[m, 1] = (s.target_1s[m, 1] - Y_OFFSET) / Y_SCALE
    return features(s.t, f[:, 0], f[:, 1], f[:, 2], f[:, 3]), tgt, m


def _forward_many(model: DissertationLSTM, feats: Sequence[NDArray[np.float32]], batch: int = 256) -> list[NDArray[np.float32]]:
    out: list[NDArray[np.float32]] = [np.zeros((0, 2), np.float32)] * len(feats)
    order = np.argsort([f.shape[0] for f in feats], kind="stable")
    model.eval()
    with torch.inference_mode():
        for a in range(0, len(order), batch):
            idx = order[a : a + batch]
            lens = [feats[i].shape[0] for i in idx]
            xb = np.zeros((len(idx), max(lens), 4), np.float32)
            for j, i in enumerate(idx):
                xb[j, : lens[j]] = feats[i]
            yb = model(torch.from_numpy(xb)).numpy()
            for j, i in enumerate(idx):
                out[i] = yb[j, : lens[j]].copy()
    return out


def masked_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Sum of dx^2 + dy^2 over the masked steps / their count (normalised space)."""
    se = ((pred - target) ** 2).sum(-1)
    n = mask.sum()
    return (se * mask).sum() / n.clamp(min=1)


def _batches(items: Sequence[tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]],
             idx: NDArray[np.int64]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    lmax = max(items[i][0].shape[0] for i in idx)
    xb = np.zeros((len(idx), lmax, 4), np.float32)
    yb = np.zeros((len(idx), lmax, 2), np.float32)
    mb = np.zeros((len(idx), lmax), bool)
    for j, i in enumerate(idx):
        f, d, m = items[i]
        xb[j, : f.shape[0]] = f
        yb[j, : f.shape[0]] = d
        mb[j, : f.shape[0]] = m
    return torch.from_numpy(xb), torch.from_numpy(yb), torch.from_numpy(mb)


def _val_loss(model: DissertationLSTM, items: Sequence[tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]]) -> tuple[float, float]:
    """(masked MSE, RMSE in metres) on the validation sequences."""
    outs = _forward_many(model, [it[0] for it in items])
    se_n = 0.0
    se_m = 0.0
    n = 0
    for (_, d, m), o in zip(items, outs, strict=True):
        if not m.any():
            continue
        e = o[m] - d[m]
        se_n += float((e.astype(np.float64) ** 2).sum())
        em = e.astype(np.float64) * np.array([X_SCALE, Y_SCALE])
        se_m += float((em**2).sum())
        n += int(m.sum())
    return se_n / max(n, 1), float(np.sqrt(se_m / max(n, 1)))


def train_dissertation(
    train_seqs: Sequence[TrackSequence], val_seqs: Sequence[TrackSequence],
    recipe: DissertationRecipe | None = None, log: Any = None,
) -> tuple[DissertationLSTM, dict[str, Any]]:
    """Train with the Table III recipe; returns the best-validation-loss model and the record."""
    rc = recipe or DissertationRecipe()
    emit = log or (lambda s: print(s, file=sys.stderr))
    tr = [_seq_arrays(s) for s in train_seqs if s.mask_1s.any()]
    va = [_seq_arrays(s) for s in val_seqs if s.mask_1s.any()]
    if not tr or not va:
        raise ValueError("dissertation recipe: training and validation data need labelled rows (+1 s targets)")
    threads = torch.get_num_threads()
    t0 = time.perf_counter()
    try:
        with torch.random.fork_rng(devices=[]):
            torch.set_num_threads(rc.threads)
            torch.manual_seed(rc.seed)
            rng = np.random.default_rng(rc.seed)
            model = DissertationLSTM(rc.hidden, rc.layers, rc.dropout)
            opt = torch.optim.Adam(model.parameters(), lr=rc.lr, weight_decay=rc.weight_decay)
            sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="min", factor=0.5, patience=rc.lr_patience)
            best, best_ep = _val_loss(model, va)[0], 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            hist: list[dict[str, float]] = []
            bad = 0
            for ep in range(1, rc.epochs + 1):
                model.train()
                perm = rng.permutation(len(tr))
                tot = 0.0
                nb = 0
                for a in range(0, len(perm), rc.batch_size):
                    xb, yb, mb = _batches(tr, perm[a : a + rc.batch_size])
                    opt.zero_grad()
                    loss = masked_mse(model(xb), yb, mb)
                    loss.backward()  # type: ignore[no-untyped-call]
                    nn.utils.clip_grad_norm_(model.parameters(), rc.grad_clip)
                    opt.step()
                    tot += float(loss.detach())
                    nb += 1
                vl, vr = _val_loss(model, va)
                sched.step(vl)
                hist.append({"epoch": ep, "train_loss": tot / max(nb, 1), "val_loss": vl, "val_rmse_m": vr})
                emit(f"epoch {ep}: train {tot / max(nb, 1):.5f} val {vl:.5f} rmse {vr:.3f} m")
                if vl < best:
                    best, best_ep, bad = vl, ep, 0
                    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
                else:
                    bad += 1
                    if bad >= rc.patience:
                        break
            model.load_state_dict(best_state)
    finally:
        torch.set_num_threads(threads)
    rec = {
        "recipe": "dissertation (Table III)",
        "settings": rc.__dict__,
        "best_epoch": best_ep,
        "best_val_loss": best,
        "history": hist,
        "train_time_s": round(time.perf_counter() - t0, 1),
        "torch": str(torch.__version__),
    }
    return model.eval(), rec


def save(path: str | Path, model: DissertationLSTM, meta: dict[str, Any]) -> None:
    """Write the weights with the architecture and metadata (weights-only loadable)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "arch": {"hidden": model.hidden, "layers": model.layers, "dropout": model.dropout},
            "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
            "meta": meta,
        },
        str(path),
    )


def load(path: str | Path | None = None) -> tuple[DissertationLSTM, dict[str, Any]]:
    """Read a checkpoint written by :func:`save` (None: the shipped one)."""
    p = str(DISSERTATION_MODEL_PATH if path is None else path)
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ValueError(f"{p}: model file not found") from None
    except (RuntimeError, OSError, EOFError, pickle.UnpicklingError, IndexError, ValueError) as exc:
        raise ValueError(f"{p}: not a readable model checkpoint ({exc})") from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{p}: not a dissertation LSTM checkpoint (format {CHECKPOINT_FORMAT})")
    try:
        model = DissertationLSTM(**ck["arch"])
        model.load_state_dict(ck["state_dict"])
    except (KeyError, TypeError, RuntimeError) as exc:
        raise ValueError(f"{p}: damaged dissertation LSTM checkpoint ({exc})") from exc
    return model.eval(), dict(ck.get("meta", {}))


class DissertationLSTMPredictor:
    """Forecast = the model's output at a history's last row after a whole-sequence forward
    over the history's last gap-free run (at most ``max_rows`` rows; no state cache)."""

    name = "lstm_dissertation"

    def __init__(self, model: DissertationLSTM, meta: dict[str, Any] | None = None,
                 horizon_s: float = 1.0, max_gap_s: float = DEFAULT_MAX_GAP_S, max_rows: int = 64) -> None:
        self.model = model.eval()
        self.meta = meta or {}
        self.horizon_s = horizon_s
        self.max_gap_s = max_gap_s
        self.max_rows = max_rows

    @classmethod
    def load(cls, path: str | Path | None = None, **kw: Any) -> DissertationLSTMPredictor:
        model, meta = load(path)
        return cls(model, meta, **kw)

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]:
        """(N, 2) positions (m) at t_last + horizon."""
        feats = []
        for h in histories:
            n = h.t.shape[0]
            a = max(0, n - self.max_rows)
            gaps = np.flatnonzero(np.diff(h.t[a:]) > self.max_gap_s)
            if gaps.shape[0]:
                a += int(gaps[-1]) + 1  # the last gap-free run only
            s = slice(a, None)
            feats.append(features(h.t[s], h.x[s], h.y[s], None if h.vx is None else h.vx[s], None if h.vy is None else h.vy[s]))
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            outs = _forward_many(self.model, feats)
        finally:
            torch.set_num_threads(threads)
        out = np.empty((len(histories), 2))
        for i, o in enumerate(outs):
            out[i] = denorm(o[-1:])[0]
        return out

    def predict_table(self, table: TrackTable) -> NDArray[np.float64]:
        """(N, 2) causal forecast for every row (whole-sequence forward per gap-free run)."""
        seqs = build_sequences(table, label="self", max_gap_s=self.max_gap_s)
        feats = [features(s.t, s.features[:, 0], s.features[:, 1], s.features[:, 2], s.features[:, 3]) for s in seqs]
        res = np.empty((len(table), 2))
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            outs = _forward_many(self.model, feats)
        finally:
            torch.set_num_threads(threads)
        for s, o in zip(seqs, outs, strict=True):
            res[s.rows] = denorm(o)
        return res
