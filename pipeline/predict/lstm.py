"""``lstm``: the dissertation's 4 x 80 LSTM (Table III), predicting the +1 s displacement.

Whole-sequence model as in the published results: it runs over a gap-free sequence of a track
and outputs a forecast at every step (causal: step k sees rows 0..k only). Changes from the
dissertation, both for robustness:

- Translation invariance: inputs carry no absolute position and the output is the displacement
  from the current row, so the model behaves the same anywhere in the sensor's range window
  (users configure other fields of view). Per row the 4 inputs (Table III's x, y, vx, vy made
  relative) are the backward-difference velocity (dx/dt, dy/dt) of the row against the previous
  row of the sequence (the sum of these encodes the relative positions of the whole history)
  and the source's velocity estimate (vx, vy) (the backward difference when the source has
  none). On the first row of a sequence the difference is replaced by (vx, vy).
- Physics-based normalisation: velocities / ``v_scale`` (2.5 m/s, a brisk walk), clipped to
  +-``clip`` to bound centroid teleports; the output displacement / ``v_scale * horizon``.

Online, the LSTM's (h, c) after each track's last row is cached (:mod:`pipeline.predict.cache`),
so a frame costs one LSTM step per track, batched over tracks.
"""

from __future__ import annotations

import pickle
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from pipeline.predict.cache import StateCache
from pipeline.predict.dataset import (
    DEFAULT_MAX_GAP_S,
    TrackSequence,
    TrackTable,
    build_sequences,
)
from pipeline.predict.types import History

CHECKPOINT_FORMAT = "echotrack-lstm-displacement/1"
DEFAULT_MODEL_PATH = Path(__file__).with_name("default_lstm.pt")


@dataclass(frozen=True)
class Arch:
    """LSTM architecture (Table III defaults)."""

    n_features: int = 4
    hidden: int = 80
    layers: int = 4
    dropout: float = 0.1
    n_out: int = 2
    residual: bool = True


@dataclass(frozen=True)
class Norm:
    """Physics-based normalisation: velocities / v_scale (m/s), displacement / (v_scale * h)."""

    v_scale: float = 2.5
    clip: float = 4.0
    horizon_s: float = 1.0
    max_gap_s: float = DEFAULT_MAX_GAP_S

    @property
    def disp_scale(self) -> float:
        return self.v_scale * self.horizon_s


class DisplacementLSTM(nn.Module):
    """LSTM(n_features -> hidden, layers, dropout) + Linear(hidden -> 2) at every step.

    With ``arch.residual`` the output is the constant-velocity displacement of the row's own
    velocity input (features 2:4, normalised so that it equals v * horizon / disp_scale) plus
    the learned correction; the head starts small, so an untrained model is close to the cv
    forecast.
    """

    def __init__(self, arch: Arch) -> None:
        super().__init__()
        self.arch = arch
        self.lstm = nn.LSTM(
            arch.n_features,
            arch.hidden,
            num_layers=arch.layers,
            dropout=arch.dropout if arch.layers > 1 else 0.0,
            batch_first=True,
        )
        self.head = nn.Linear(arch.hidden, arch.n_out)
        if arch.residual:
            with torch.no_grad():
                self.head.weight.mul_(0.1)
                self.head.bias.zero_()

    def readout(self, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """LSTM top-layer output y (..., H) and inputs x (..., F) -> (..., 2) displacement."""
        out = self.head(y)
        if self.arch.residual:
            out = out + x[..., 2:4]
        return out

    def forward(
        self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None
    ) -> tuple[torch.Tensor, tuple[torch.Tensor, torch.Tensor]]:
        """x: (B, L, F) normalised features -> (B, L, 2) normalised displacement, (h, c)."""
        y, st = self.lstm(x, state)
        return self.readout(y, x), st


def sequence_features(
    t: NDArray[np.float64],
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    vx: NDArray[np.float64] | None,
    vy: NDArray[np.float64] | None,
    norm: Norm,
    first_is_start: bool = True,
) -> NDArray[np.float32]:
    """(L, 4) normalised features of consecutive rows of one gap-free sequence.

    When ``first_is_start`` is False, row 0 is only context (the previous row of the sequence)
    and the result has L - 1 rows for rows 1..L-1.
    """
    n = t.shape[0]
    d = np.zeros((n, 2))
    if n > 1:
        dt = np.diff(t)
        d[1:, 0] = np.diff(x) / dt
        d[1:, 1] = np.diff(y) / dt
    if vx is not None and vy is not None:
        v = np.stack([vx, vy], axis=1).astype(np.float64)
    else:
        v = d.copy()
    if first_is_start:
        d[0] = v[0]
    f = np.concatenate([d, v], axis=1) / norm.v_scale
    np.clip(f, -norm.clip, norm.clip, out=f)
    f32 = f.astype(np.float32)
    return f32 if first_is_start else f32[1:]


def sequence_to_features(seq: TrackSequence, norm: Norm) -> NDArray[np.float32]:
    """(L, 4) normalised features of a :class:`TrackSequence`."""
    f = seq.features
    return sequence_features(seq.t, f[:, 0], f[:, 1], f[:, 2], f[:, 3], norm)


def sequence_to_targets(seq: TrackSequence, norm: Norm) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """(L, 2) normalised +1 s displacement targets (0 where unlabelled) and (L,) mask."""
    m = seq.mask_1s
    d = (seq.target_1s - seq.features[:, :2]) / norm.disp_scale
    d[~m] = 0.0
    return d.astype(np.float32), m


def run_sequences(
    model: DisplacementLSTM, feats: Sequence[NDArray[np.float32]], batch: int = 256
) -> list[NDArray[np.float32]]:
    """Whole-sequence forward of many sequences: per sequence (L, 2) normalised outputs."""
    out: list[NDArray[np.float32] | None] = [None] * len(feats)
    order = np.argsort([f.shape[0] for f in feats], kind="stable")
    model.eval()
    with torch.no_grad():
        for a in range(0, len(order), batch):
            idx = order[a : a + batch]
            lens = [feats[i].shape[0] for i in idx]
            lmax = max(lens)
            xb = np.zeros((len(idx), lmax, feats[idx[0]].shape[1]), dtype=np.float32)
            for j, i in enumerate(idx):
                xb[j, : lens[j]] = feats[i]
            yb, _ = model(torch.from_numpy(xb))
            ya = yb.numpy()
            for j, i in enumerate(idx):
                out[i] = ya[j, : lens[j]].copy()
    return [o if o is not None else np.zeros((0, 2), np.float32) for o in out]


# ---------------------------------------------------------------------------------------------
# Checkpoints


def save_checkpoint(
    path: str | Path, model: DisplacementLSTM, norm: Norm, meta: dict[str, Any]
) -> None:
    """Write model weights with their architecture, normalisation and metadata."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "format": CHECKPOINT_FORMAT,
            "arch": asdict(model.arch),
            "norm": asdict(norm),
            "state_dict": {k: v.detach().clone() for k, v in model.state_dict().items()},
            "meta": meta,
        },
        str(path),
    )


def load_checkpoint(path: str | Path) -> tuple[DisplacementLSTM, Norm, dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint` (weights only, no pickled code)."""
    p = str(path)
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ValueError(f"{p}: model file not found") from None
    except (RuntimeError, OSError, EOFError, pickle.UnpicklingError) as exc:
        raise ValueError(f"{p}: not a readable model checkpoint ({exc})") from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{p}: not an EchoTrack LSTM checkpoint (format {CHECKPOINT_FORMAT})")
    model = DisplacementLSTM(Arch(**ck["arch"]))
    model.load_state_dict(ck["state_dict"])
    model.eval()
    return model, Norm(**ck["norm"]), dict(ck.get("meta", {}))


# ---------------------------------------------------------------------------------------------
# Predictor

LState = tuple[torch.Tensor, torch.Tensor, float, float]  # h (layers, H), c, out dx, out dy


class LSTMPredictor:
    """Online / offline predictor around a trained :class:`DisplacementLSTM`.

    The forecast for a history is the model's output at its last row after running over the
    history's last gap-free sequence (rows after the last step > max_gap_s). Cold starts (no
    cached state) process at most ``max_cold_rows`` rows of that sequence.
    """

    name = "lstm"

    def __init__(
        self,
        model: DisplacementLSTM,
        norm: Norm,
        meta: dict[str, Any] | None = None,
        max_cold_rows: int = 64,
        threads: int | None = 1,
    ) -> None:
        self.model = model.eval()
        self.norm = norm
        self.meta = meta or {}
        self.horizon_s = norm.horizon_s
        self.max_gap_s = norm.max_gap_s
        self.max_cold_rows = max_cold_rows
        self._threads = threads
        self._cache: StateCache[LState] = StateCache()
        lstm = self.model.lstm
        with torch.no_grad():
            self._w = [
                torch.cat(
                    [getattr(lstm, f"weight_ih_l{k}"), getattr(lstm, f"weight_hh_l{k}")], 1
                ).t().contiguous()
                for k in range(lstm.num_layers)
            ]
            self._b = [
                (getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}")).detach().clone()
                for k in range(lstm.num_layers)
            ]

    def _step(
        self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One LSTM time step with fused [x, h] weights (same maths as nn.LSTM in eval mode).

        x: (B, F); h, c: (layers, B, H) -> top output (B, H), new h, new c.
        """
        inp = x
        hs = []
        cs = []
        for k in range(len(self._w)):
            g = torch.addmm(self._b[k], torch.cat([inp, h[k]], 1), self._w[k])
            gi, gf, gg, go = g.chunk(4, 1)
            ck = torch.sigmoid(gf) * c[k] + torch.sigmoid(gi) * torch.tanh(gg)
            inp = torch.sigmoid(go) * torch.tanh(ck)
            hs.append(inp)
            cs.append(ck)
        return inp, torch.stack(hs), torch.stack(cs)

    @classmethod
    def load(cls, path: str | Path | None = None, **kw: Any) -> LSTMPredictor:
        """Load a checkpoint (None = the shipped default model)."""
        model, norm, meta = load_checkpoint(DEFAULT_MODEL_PATH if path is None else path)
        return cls(model, norm, meta, **kw)

    def _set_threads(self) -> None:
        if self._threads is not None and torch.get_num_threads() != self._threads:
            torch.set_num_threads(self._threads)

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]:
        """(N, 2) positions (m) at t_last + horizon; one batched LSTM step per known track."""
        n = len(histories)
        out = np.empty((n, 2))
        if n == 0:
            return out
        self._set_threads()
        cache = self._cache
        vs = self.norm.v_scale
        clip = self.norm.clip
        warm_i: list[int] = []
        warm_f: list[list[float]] = []
        warm_h: list[torch.Tensor] = []
        warm_c: list[torch.Tensor] = []
        cold_i: list[int] = []
        cold_f: list[NDArray[np.float32]] = []
        for i, hist in enumerate(histories):
            t, x, y = hist.t, hist.x, hist.y
            m = t.shape[0]
            last = cache.get((float(t[-1]), float(x[-1]), float(y[-1])))
            if last is not None:
                out[i, 0] = last[2]
                out[i, 1] = last[3]
                continue
            if m >= 2:
                dt = float(t[-1] - t[-2])
                if 0.0 < dt <= self.max_gap_s:
                    prev = cache.get((float(t[-2]), float(x[-2]), float(y[-2])))
                    if prev is not None:
                        dx = (float(x[-1]) - float(x[-2])) / dt
                        dy = (float(y[-1]) - float(y[-2])) / dt
                        if hist.vx is not None and hist.vy is not None:
                            vx, vy = float(hist.vx[-1]), float(hist.vy[-1])
                        else:
                            vx, vy = dx, dy
                        warm_i.append(i)
                        warm_f.append(
                            [min(max(v / vs, -clip), clip) for v in (dx, dy, vx, vy)]
                        )
                        warm_h.append(prev[0])
                        warm_c.append(prev[1])
                        continue
            gaps = np.flatnonzero(np.diff(t) > self.max_gap_s)
            s0 = int(gaps[-1]) + 1 if gaps.shape[0] else 0
            s0 = max(s0, m - self.max_cold_rows)
            cold_i.append(i)
            cold_f.append(
                sequence_features(
                    t[s0:], x[s0:], y[s0:],
                    None if hist.vx is None else hist.vx[s0:],
                    None if hist.vy is None else hist.vy[s0:],
                    self.norm,
                )
            )
        with torch.no_grad():
            if warm_i:
                xw = torch.tensor(warm_f, dtype=torch.float32)
                h0 = torch.stack(warm_h, dim=1)
                c0 = torch.stack(warm_c, dim=1)
                yw, hn, cn = self._step(xw, h0, c0)
                d = self.model.readout(yw, xw).numpy()
                self._store(histories, warm_i, d, hn, cn, out)
            if cold_i:
                lens = [f.shape[0] for f in cold_f]
                b = len(cold_i)
                xb = np.zeros((b, max(lens), cold_f[0].shape[1]), dtype=np.float32)
                for k, f in enumerate(cold_f):
                    xb[k, : f.shape[0]] = f
                xt = torch.from_numpy(xb)
                ln = torch.tensor(lens)
                packed = nn.utils.rnn.pack_padded_sequence(
                    xt, ln, batch_first=True, enforce_sorted=False
                )
                yp, (hn, cn) = self.model.lstm(packed)
                yc, _ = nn.utils.rnn.pad_packed_sequence(yp, batch_first=True)
                idx = torch.arange(b)
                d = self.model.readout(yc[idx, ln - 1], xt[idx, ln - 1]).numpy()
                self._store(histories, cold_i, d, hn, cn, out)
        cache.tick()
        return out

    def _store(
        self,
        histories: Sequence[History],
        rows: list[int],
        d: NDArray[np.float32],
        hn: torch.Tensor,
        cn: torch.Tensor,
        out: NDArray[np.float64],
    ) -> None:
        scale = self.norm.disp_scale
        cache = self._cache
        dl = d.tolist()
        for k, i in enumerate(rows):
            hist = histories[i]
            lx, ly = float(hist.x[-1]), float(hist.y[-1])
            px = lx + dl[k][0] * scale
            py = ly + dl[k][1] * scale
            out[i, 0] = px
            out[i, 1] = py
            cache.put((float(hist.t[-1]), lx, ly), (hn[:, k], cn[:, k], px, py))

    def predict_sequences(self, seqs: Sequence[TrackSequence]) -> list[NDArray[np.float64]]:
        """Per sequence (L, 2) causal +1 s positions (m) from a whole-sequence forward."""
        self._set_threads()
        feats = [sequence_to_features(s, self.norm) for s in seqs]
        outs = run_sequences(self.model, feats)
        return [
            s.features[:, :2] + o.astype(np.float64) * self.norm.disp_scale
            for s, o in zip(seqs, outs, strict=True)
        ]

    def predict_table(self, table: TrackTable) -> NDArray[np.float64]:
        """(N, 2) causal forecast for every row of a table."""
        seqs = build_sequences(table, label="self", max_gap_s=self.max_gap_s)
        res = np.empty((len(table), 2))
        for s, p in zip(seqs, self.predict_sequences(seqs), strict=True):
            res[s.rows] = p
        return res


def count_parameters(model: nn.Module) -> int:
    return int(sum(p.numel() for p in model.parameters()))

