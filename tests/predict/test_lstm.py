"""LSTM: training loop overfits, checkpoints round-trip, causality, translation invariance."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from pipeline.predict.api import predict_table
from pipeline.predict.cv import ConstantVelocityPredictor
from pipeline.predict.dataset import build_sequences, self_targets, table_from_arrays
from pipeline.predict.kalman import KalmanPredictor
from pipeline.predict.lstm import (
    Arch,
    DisplacementLSTM,
    LSTMPredictor,
    Norm,
    load_checkpoint,
    save_checkpoint,
)
from pipeline.predict.train import TrainConfig, evaluate_loss, train_model
from pipeline.predict.types import History
from tests.predict.synth import curved_table, straight


def _random_lstm(seed: int = 0) -> LSTMPredictor:
    torch.manual_seed(seed)
    return LSTMPredictor(DisplacementLSTM(Arch(hidden=16, layers=2, residual=False)), Norm())


def test_tiny_lstm_overfits_tiny_dataset(rng: np.random.Generator) -> None:
    table = curved_table(rng, n_tracks=6, n=24)
    seqs = build_sequences(table, label="self")
    torch.manual_seed(0)
    arch = Arch(hidden=32, layers=2, dropout=0.0, residual=False)
    before = evaluate_loss(DisplacementLSTM(arch), seqs, Norm())["loss"]
    cfg = TrainConfig(epochs=150, batch_size=8, lr=1e-2, patience=1000, seed=0, threads=1)
    res = train_model(seqs, seqs, cfg, arch=arch, progress=False, log=lambda s: None)
    after = evaluate_loss(res.model, seqs, Norm())["loss"]
    assert after < before / 10.0, (before, after)
    assert res.best_epoch > 0


def test_training_is_seeded_and_leaves_torch_global_state_alone(rng: np.random.Generator) -> None:
    seqs = build_sequences(curved_table(rng, n_tracks=3, n=12), label="self")
    arch = Arch(hidden=8, layers=1, dropout=0.1, residual=False)
    cfg = TrainConfig(epochs=2, batch_size=4, patience=10, seed=4, threads=1)
    torch.manual_seed(123)
    threads = torch.get_num_threads()
    state = torch.random.get_rng_state()
    a = train_model(seqs, seqs, cfg, arch=arch, progress=False, log=lambda s: None)
    assert torch.equal(torch.random.get_rng_state(), state) and torch.get_num_threads() == threads
    torch.manual_seed(999)  # another global state: the same seeded result
    b = train_model(seqs, seqs, cfg, arch=arch, progress=False, log=lambda s: None)
    for pa, pb in zip(a.model.parameters(), b.model.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_checkpoint_round_trip_reproduces_predictions(tmp_path: Path, rng: np.random.Generator) -> None:
    pred = _random_lstm()
    table = curved_table(rng, n_tracks=3, n=20, noise=0.02)
    a = pred.predict_table(table)
    meta = {"data": {"train": {"rows": 60}}, "metrics": {"val": {"rmse_m": 0.5}}}
    save_checkpoint(tmp_path / "m.pt", pred.model, pred.norm, meta)
    model, norm, meta2 = load_checkpoint(tmp_path / "m.pt")
    assert meta2 == meta and norm == pred.norm and model.arch == pred.model.arch
    b = LSTMPredictor(model, norm).predict_table(table)
    np.testing.assert_array_equal(a, b)


def test_online_cache_matches_whole_sequence(rng: np.random.Generator) -> None:
    pred = _random_lstm(1)
    table = curved_table(rng, n_tracks=4, n=16, noise=0.03)
    offline = pred.predict_table(table)
    online = np.empty_like(offline)
    ends = [int(np.flatnonzero(table.code == c)[0]) for c in range(4)]
    for step in range(16):  # one frame at a time, all tracks batched
        hs = [
            History(t=table.t[a : a + step + 1], x=table.x[a : a + step + 1], y=table.y[a : a + step + 1])
            for a in ends
        ]
        out = pred.predict(hs)
        for k, a in enumerate(ends):
            online[a + step] = out[k]
    np.testing.assert_allclose(online, offline, atol=1e-5)


def test_predictors_are_causal(rng: np.random.Generator) -> None:
    table = curved_table(rng, n_tracks=2, n=20, noise=0.02)
    x2 = table.x.copy()
    x2[12] += 3.0  # change a "future" row of track 0
    changed = table_from_arrays(table.t, list(table.ids), x2, table.y)
    for p in (ConstantVelocityPredictor(), KalmanPredictor(), _random_lstm(2)):
        a = predict_table(p, table)
        b = predict_table(p, changed)
        np.testing.assert_array_equal(a[:12], b[:12])  # earlier rows never change
        assert not np.allclose(a[12], b[12])
        np.testing.assert_array_equal(a[20:], b[20:])  # the other track is untouched


def test_default_lstm_sane_far_from_default_fov() -> None:
    pred = LSTMPredictor.load()
    t, x, y = straight(n=16, x0=-1.0, y0=2.0, vx=1.0, vy=0.2)
    shifted = straight(n=16, x0=7.0, y0=6.0, vx=1.0, vy=0.2)  # x ends at +8 m, y at 6.6 m
    v = (np.full(16, 1.0), np.full(16, 0.2))
    a = pred.predict([History(t=t, x=x, y=y, vx=v[0], vy=v[1])])[0]
    pred2 = LSTMPredictor.load()
    b = pred2.predict([History(t=shifted[0], x=shifted[1], y=shifted[2], vx=v[0], vy=v[1])])[0]
    np.testing.assert_allclose(b - a, [8.0, 4.0], atol=1e-4)  # translation invariant
    # sane: on a clean straight walk at (1.0, 0.2) m/s the +1 s position is known exactly,
    # (1.0, 0.2) m ahead of the last point; the shipped model must land within 0.25 m of it
    # (a quarter of the 1.02 m walked; a halved or doubled forecast misses by >= 0.5 m)
    disp = b - np.array([shifted[1][-1], shifted[2][-1]])
    err = float(np.hypot(*(disp - np.array([1.0, 0.2]))))
    assert err < 0.25, f"forecast displacement {disp.round(3).tolist()} m, {err:.3f} m from the true (1.0, 0.2) m"


def test_self_targets_used_for_training_data_have_no_gap_labels() -> None:
    t = np.r_[np.arange(0, 1.01, 0.25), np.arange(2.0, 3.01, 0.25)]
    table = table_from_arrays(t, [1] * len(t), t, np.zeros_like(t))
    tg = self_targets(table, 1.0)
    assert np.flatnonzero(~np.isnan(tg[:, 0])).tolist() == [0, 5]


def test_online_state_pool_grows_past_capacity(rng: np.random.Generator) -> None:
    """More tracks than the initial pool (256 slots) still match the whole-sequence forward."""
    pred = _random_lstm(3)
    n_tr, n = 300, 3
    table = curved_table(rng, n_tracks=n_tr, n=n, noise=0.03)
    offline = pred.predict_table(table)
    starts = [int(np.flatnonzero(table.code == c)[0]) for c in range(n_tr)]
    for step in range(n):
        hs = [History(t=table.t[a : a + step + 1], x=table.x[a : a + step + 1], y=table.y[a : a + step + 1])
              for a in starts]
        out = pred.predict(hs)
        np.testing.assert_allclose(out, offline[[a + step for a in starts]], atol=1e-5)
