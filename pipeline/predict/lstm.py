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
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from pipeline.predict.cache import Key, tail_rows
from pipeline.predict.dataset import (
    DEFAULT_MAX_GAP_S,
    TrackSequence,
    TrackTable,
    build_sequences,
)
from pipeline.predict.params import DEFAULT_MODEL_PATH
from pipeline.predict.types import History

CHECKPOINT_FORMAT = "echotrack-lstm-displacement/1"
LOG_SIGMA_MIN = -5.0  # sigma >= 0.7 % of v_scale * horizon (1.7 cm at 2.5 m)
LOG_SIGMA_MAX = 2.0


@dataclass(frozen=True)
class Arch:
    """LSTM architecture (Table III defaults)."""

    n_features: int = 4
    hidden: int = 80
    layers: int = 4
    dropout: float = 0.1
    n_out: int = 2
    residual: bool = True
    mixture: int = 0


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

    With ``arch.mixture`` = K > 0 the head outputs an isotropic 2-D Gaussian mixture of K
    components (per component: displacement mean (2, residual as above), log sigma, logit;
    see :meth:`mixture_params`), trained by its negative log-likelihood; the forecast
    (:meth:`readout`) is the mean of the component with the highest density peak
    (argmax of logit - 2 log sigma), i.e. the most likely future rather than the mean one.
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
        self.head = nn.Linear(arch.hidden, 4 * arch.mixture if arch.mixture else arch.n_out)
        if arch.residual:
            with torch.no_grad():
                self.head.weight.mul_(0.1)
                self.head.bias.zero_()
        if arch.mixture:
            # break the components' symmetry: identical components get identical gradients
            # and train as one wide Gaussian for tens of epochs (the likelihood's plateau);
            # start them at different widths, from 0.3 down to 0.03 x disp_scale (0.75 m to
            # 7.5 cm at the default scale), so a narrow one can take the standing walkers
            with torch.no_grad():
                widths = torch.logspace(np.log10(0.3), np.log10(0.03), arch.mixture)
                self.head.bias.view(arch.mixture, 4)[:, 2] = torch.log(widths)

    def mixture_params(
        self, y: torch.Tensor, x: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Mixture head: y (..., H), x (..., F) -> means (..., K, 2) (normalised displacement),
        log sigma (..., K) (clamped to [LOG_SIGMA_MIN, LOG_SIGMA_MAX]) and logits (..., K)."""
        k = self.arch.mixture
        raw = self.head(y).reshape(*y.shape[:-1], k, 4)
        mu = raw[..., :2]
        if self.arch.residual:
            mu = mu + x[..., None, 2:4]
        log_sig = raw[..., 2].clamp(LOG_SIGMA_MIN, LOG_SIGMA_MAX)
        return mu, log_sig, raw[..., 3]

    def readout(self, y: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """LSTM top-layer output y (..., H) and inputs x (..., F) -> (..., 2) displacement."""
        if self.arch.mixture:
            mu, log_sig, logit = self.mixture_params(y, x)
            best = (logit - 2.0 * log_sig).argmax(-1, keepdim=True)
            return torch.gather(mu, -2, best[..., None].expand(*best.shape, 2)).squeeze(-2)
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
        with open(p, "rb") as fh:
            magic = fh.read(4)
    except FileNotFoundError:
        raise ValueError(f"{p}: model file not found") from None
    except OSError as exc:
        raise ValueError(f"{p}: cannot read ({exc.strerror or exc})") from exc
    if magic != b"PK\x03\x04":  # torch.save writes a zip archive
        raise ValueError(
            f"{p}: not a model checkpoint (expected a .pt file written by 'python -m pipeline "
            "train', which is a zip archive)"
        )
    try:
        ck = torch.load(p, map_location="cpu", weights_only=True)
    except (RuntimeError, OSError, EOFError, pickle.UnpicklingError, IndexError, ValueError) as exc:
        raise ValueError(f"{p}: not a readable model checkpoint ({exc})") from exc
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{p}: not an EchoTrack LSTM checkpoint (format {CHECKPOINT_FORMAT})")
    try:
        model = DisplacementLSTM(Arch(**ck["arch"]))
        model.load_state_dict(ck["state_dict"])
        norm = Norm(**ck["norm"])
    except (KeyError, TypeError, RuntimeError) as exc:
        raise ValueError(f"{p}: damaged EchoTrack LSTM checkpoint ({exc})") from exc
    model.eval()
    return model, norm, dict(ck.get("meta", {}))


# ---------------------------------------------------------------------------------------------
# Predictor

class _SlotCache:
    """Online LSTM states in preallocated pools, keyed by each history's last row.

    ``h``, ``c``: (layers, capacity, hidden) float32 pools; an entry is
    ``key -> [generation, slot, x_pred, y_pred]`` with key = `state_key` (the track's key and
    the row's exact (t, x, y), or the history's content). Entries
    unused for ``keep_calls`` calls are evicted (their slots reused), so memory stays bounded;
    the pools double when full. Gather/scatter of a frame's states is one ``index_select`` /
    ``index_copy_`` each, never a tensor per track.
    """

    def __init__(self, layers: int, hidden: int, capacity: int = 256, keep_calls: int = 16) -> None:
        self.h = torch.zeros(layers, capacity, hidden)
        self.c = torch.zeros(layers, capacity, hidden)
        self.free: list[int] = list(range(capacity - 1, -1, -1))
        self.d: dict[Key, list[Any]] = {}
        self.gen = 0
        self.keep = keep_calls

    def alloc(self, n: int) -> list[int]:
        """``n`` free slot indices (grows the pools when needed)."""
        if len(self.free) < n:
            cap = self.h.shape[1]
            new_cap = max(2 * cap, cap + n)
            self.h = torch.cat([self.h, self.h.new_zeros(self.h.shape[0], new_cap - cap, self.h.shape[2])], 1)
            self.c = torch.cat([self.c, self.c.new_zeros(self.c.shape[0], new_cap - cap, self.c.shape[2])], 1)
            self.free.extend(range(new_cap - 1, cap - 1, -1))
        out = self.free[-n:]
        del self.free[-n:]
        return out

    def tick(self) -> None:
        self.gen += 1
        if self.gen % self.keep == 0:
            old = self.gen - self.keep
            stale = [k for k, v in self.d.items() if v[0] < old]
            for k in stale:
                self.free.append(self.d.pop(k)[1])

    def clear(self) -> None:
        self.free.extend(v[1] for v in self.d.values())
        self.d.clear()

    def __len__(self) -> int:
        return len(self.d)


class LSTMPredictor:
    """Online / offline predictor around a trained :class:`DisplacementLSTM`.

    The forecast for a history is the model's output at its last row after running over the
    history's last gap-free sequence (rows after the last step > max_gap_s). Cold starts (no
    cached state) process at most ``max_cold_rows`` rows of that sequence. ``threads``: torch
    threads while it predicts (1: these are tiny batches, and more threads only contend with
    the rest of the pipeline); the process's setting is put back after each call (None =
    use whatever it is).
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
        lstm = self.model.lstm
        hid = lstm.hidden_size
        self._cache = _SlotCache(lstm.num_layers, hid)
        # gate columns reordered from PyTorch's (i, f, g, o) to (i, f, o, g): one sigmoid, one tanh
        perm = torch.cat([torch.arange(0, 2 * hid), torch.arange(3 * hid, 4 * hid), torch.arange(2 * hid, 3 * hid)])
        with torch.no_grad():
            self._w = [
                torch.cat(
                    [getattr(lstm, f"weight_ih_l{k}"), getattr(lstm, f"weight_hh_l{k}")], 1
                ).t()[:, perm].contiguous()
                for k in range(lstm.num_layers)
            ]
            self._b = [
                (getattr(lstm, f"bias_ih_l{k}") + getattr(lstm, f"bias_hh_l{k}"))[perm].detach().clone()
                for k in range(lstm.num_layers)
            ]

    def _step(
        self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One LSTM time step with fused [x, h] weights (same maths as nn.LSTM in eval mode).

        x: (B, F); h, c: (layers, B, H) -> top output (B, H), new h, new c (layers, B, H).
        """
        hid = h.shape[2]
        hn = torch.empty_like(h)
        cn = torch.empty_like(c)
        inp = x
        for k in range(len(self._w)):
            g = torch.addmm(self._b[k], torch.cat([inp, h[k]], 1), self._w[k])
            s = g[:, : 3 * hid].sigmoid_()
            gg = g[:, 3 * hid :].tanh_()
            ck = torch.mul(s[:, hid : 2 * hid], c[k], out=cn[k])
            ck.addcmul_(s[:, :hid], gg)
            inp = torch.mul(s[:, 2 * hid :], ck.tanh(), out=hn[k])
        return inp, hn, cn

    @classmethod
    def load(cls, path: str | Path | None = None, **kw: Any) -> LSTMPredictor:
        """Load a checkpoint (None = the shipped default model)."""
        model, norm, meta = load_checkpoint(DEFAULT_MODEL_PATH if path is None else path)
        return cls(model, norm, meta, **kw)

    @contextmanager
    def _torch_threads(self) -> Iterator[None]:
        """torch's (process-wide) thread count set to ``threads`` meanwhile, then put back, so
        other torch users in the process keep theirs (None: left alone)."""
        want = self._threads
        have = torch.get_num_threads()
        if want is None or want == have:
            yield
            return
        torch.set_num_threads(want)
        try:
            yield
        finally:
            torch.set_num_threads(have)

    def predict(self, histories: Sequence[History]) -> NDArray[np.float64]:
        """(N, 2) positions (m) at t_last + horizon; one batched LSTM step per known track.

        A history whose last row is cached returns its stored forecast; one that extends a
        cached row by one step (<= max_gap_s) is advanced by one batched LSTM step from the
        gathered states; the rest start cold over their last gap-free sequence.
        """
        n = len(histories)
        out = np.empty((n, 2))
        if n == 0:
            return out
        cache = self._cache
        d = cache.d
        gen = cache.gen
        max_gap = self.max_gap_s
        warm_i: list[int] = []
        warm_slot: list[int] = []
        warm_rows: list[list[float]] = []  # t1, x1, y1, t0, x0, y0, vx, vy
        cold_i: list[int] = []
        keys: list[Key] = []
        for i, hist in enumerate(histories):
            t2, x2, y2, key, prev_key = tail_rows(hist)
            keys.append(key)
            hit = d.get(key)
            if hit is not None:
                hit[0] = gen
                out[i, 0] = hit[2]
                out[i, 1] = hit[3]
                continue
            if len(t2) == 2:
                dt = t2[1] - t2[0]
                if 0.0 < dt <= max_gap:
                    prev = d.get(prev_key) if prev_key is not None else None
                    if prev is not None:
                        prev[0] = gen
                        if hist.vx is not None and hist.vy is not None:
                            vx, vy = float(hist.vx[-1]), float(hist.vy[-1])
                        else:
                            vx = (x2[1] - x2[0]) / dt
                            vy = (y2[1] - y2[0]) / dt
                        warm_i.append(i)
                        warm_slot.append(prev[1])
                        warm_rows.append([t2[1], x2[1], y2[1], t2[0], x2[0], y2[0], vx, vy])
                        continue
            cold_i.append(i)
        with self._torch_threads(), torch.inference_mode():
            if warm_i:
                r = np.array(warm_rows)
                dt_w = r[:, 0] - r[:, 3]
                f = np.empty((r.shape[0], 4))
                f[:, 0] = (r[:, 1] - r[:, 4]) / dt_w
                f[:, 1] = (r[:, 2] - r[:, 5]) / dt_w
                f[:, 2:4] = r[:, 6:8]
                f /= self.norm.v_scale
                np.clip(f, -self.norm.clip, self.norm.clip, out=f)
                xw = torch.from_numpy(f.astype(np.float32))
                idx = torch.tensor(warm_slot)
                yw, hn, cn = self._step(xw, cache.h.index_select(1, idx), cache.c.index_select(1, idx))
                dw = self.model.readout(yw, xw).numpy()
                self._store(warm_i, r[:, 1], r[:, 2], dw, hn, cn, keys, out)
            if cold_i:
                self._cold(histories, cold_i, keys, out)
        cache.tick()
        return out

    def _cold(
        self,
        histories: Sequence[History],
        rows: list[int],
        keys: list[Key],
        out: NDArray[np.float64],
    ) -> None:
        """Whole-sequence forward (packed) over the last gap-free sequence of each history."""
        cold_f: list[NDArray[np.float32]] = []
        lx = np.empty(len(rows))
        ly = np.empty(len(rows))
        for k, i in enumerate(rows):
            hist = histories[i]
            t, x, y = hist.t, hist.x, hist.y
            m = t.shape[0]
            gaps = np.flatnonzero(np.diff(t) > self.max_gap_s)
            s0 = int(gaps[-1]) + 1 if gaps.shape[0] else 0
            s0 = max(s0, m - self.max_cold_rows)
            cold_f.append(
                sequence_features(
                    t[s0:], x[s0:], y[s0:],
                    None if hist.vx is None else hist.vx[s0:],
                    None if hist.vy is None else hist.vy[s0:],
                    self.norm,
                )
            )
            lx[k] = float(x[-1])
            ly[k] = float(y[-1])
        lens = [f.shape[0] for f in cold_f]
        b = len(rows)
        xb = np.zeros((b, max(lens), cold_f[0].shape[1]), dtype=np.float32)
        for k, f in enumerate(cold_f):
            xb[k, : f.shape[0]] = f
        xt = torch.from_numpy(xb)
        ln = torch.tensor(lens)
        packed = nn.utils.rnn.pack_padded_sequence(xt, ln, batch_first=True, enforce_sorted=False)
        yp, (hn, cn) = self.model.lstm(packed)
        yc, _ = nn.utils.rnn.pad_packed_sequence(yp, batch_first=True)
        idx = torch.arange(b)
        dc = self.model.readout(yc[idx, ln - 1], xt[idx, ln - 1]).numpy()
        self._store(rows, lx, ly, dc, hn, cn, keys, out)

    def _store(
        self,
        rows: list[int],
        lx: NDArray[np.float64],
        ly: NDArray[np.float64],
        d: NDArray[np.float32],
        hn: torch.Tensor,
        cn: torch.Tensor,
        keys: list[Key],
        out: NDArray[np.float64],
    ) -> None:
        """Write forecasts to ``out[rows]`` and scatter the new states into fresh pool slots."""
        scale = self.norm.disp_scale
        cache = self._cache
        px = lx + d[:, 0].astype(np.float64) * scale
        py = ly + d[:, 1].astype(np.float64) * scale
        ri = np.asarray(rows)
        out[ri, 0] = px
        out[ri, 1] = py
        slots = cache.alloc(len(rows))
        st = torch.tensor(slots)
        cache.h.index_copy_(1, st, hn)
        cache.c.index_copy_(1, st, cn)
        gen = cache.gen
        dct = cache.d
        for i, s, a, b in zip(rows, slots, px.tolist(), py.tolist(), strict=True):
            old = dct.get(keys[i])
            if old is not None:  # the same history twice in one call: keep one slot
                cache.free.append(old[1])
            dct[keys[i]] = [gen, s, a, b]

    def predict_sequences(self, seqs: Sequence[TrackSequence]) -> list[NDArray[np.float64]]:
        """Per sequence (L, 2) causal +1 s positions (m) from a whole-sequence forward."""
        feats = [sequence_to_features(s, self.norm) for s in seqs]
        with self._torch_threads():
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

