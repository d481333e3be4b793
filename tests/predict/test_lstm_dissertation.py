"""The dissertation's Table III LSTM (`lstm_dissertation`): inputs, recipe, checkpoint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.predict.api import make_predictor, predictor_from_name
from pipeline.predict.dataset import build_sequences, table_from_arrays
from pipeline.predict.lstm_dissertation import (
    DISSERTATION_MODEL_PATH,
    DissertationLSTMPredictor,
    DissertationRecipe,
    features,
    load,
    masked_mse,
    save,
    train_dissertation,
)
from pipeline.predict.params import PredictorParams
from pipeline.predict.types import History


def test_inputs_are_the_published_normalisation() -> None:
    f = features(np.array([0.0, 0.25]), np.array([3.0, 3.5]), np.array([0.1, 3.6]), None, None)
    # x / 3, (y - 0.1) / 3.5, backward-difference velocity / 5 (0 on the first row)
    assert np.allclose(f, [[1.0, 0.0, 0.0, 0.0], [3.5 / 3, 1.0, 2.0 / 5, 14.0 / 5]])
    g = features(np.array([0.0]), np.array([0.0]), np.array([0.1]), np.array([2.5]), np.array([-5.0]))
    assert np.allclose(g, [[0.0, 0.0, 0.5, -1.0]])


def test_masked_mse_counts_labelled_steps_only() -> None:
    p = torch.zeros(1, 3, 2)
    t = torch.tensor([[[1.0, 1.0], [3.0, 0.0], [9.0, 9.0]]])
    m = torch.tensor([[True, True, False]])
    assert float(masked_mse(p, t, m)) == pytest.approx((2.0 + 9.0) / 2)


def test_shipped_checkpoint_is_table_iii() -> None:
    model, meta = load()
    assert (model.hidden, model.layers, model.dropout) == (80, 4, 0.1)
    assert meta["training"]["settings"]["epochs"] == 5 and meta["training"]["settings"]["batch_size"] == 32
    assert DISSERTATION_MODEL_PATH.stat().st_size < 2_000_000
    pr = make_predictor(PredictorParams(kind="lstm_dissertation"))
    assert isinstance(pr, DissertationLSTMPredictor)
    assert predictor_from_name(str(DISSERTATION_MODEL_PATH)).name == "lstm_dissertation"


def test_online_equals_table_and_gaps_split() -> None:
    pr = make_predictor(PredictorParams(kind="lstm_dissertation"))
    assert isinstance(pr, DissertationLSTMPredictor)
    t = np.r_[np.arange(8) * 0.25, 5.0 + np.arange(6) * 0.25]  # a 3 s gap
    x = -2.0 + 0.3 * t
    y = 1.0 + 0.1 * t
    tab = table_from_arrays(t, [1] * t.shape[0], x, y)
    full = pr.predict_table(tab)
    for k in (3, 7, 9, 13):
        got = pr.predict([History(t=t[: k + 1], x=x[: k + 1], y=y[: k + 1])])[0]
        assert np.allclose(got, full[k], atol=1e-5)
    # after the gap only the new run counts: the same as a history starting there
    after = pr.predict([History(t=t[8:], x=x[8:], y=y[8:])])[0]
    assert np.allclose(after, full[-1], atol=1e-5)


def test_recipe_trains_and_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    t = np.arange(40) * 0.25
    rows = []
    for k in range(12):
        v = rng.uniform(-1, 1, 2)
        rows.append((t, [k] * 40, -1 + v[0] * t * 0.1, 1.5 + v[1] * t * 0.1))
    tab = table_from_arrays(*(np.concatenate([r[i] for r in rows]) for i in range(4)))
    seqs = build_sequences(tab, label="self")
    model, rec = train_dissertation(seqs[:8], seqs[8:], DissertationRecipe(epochs=2, hidden=8, layers=2), log=lambda s: None)
    assert len(rec["history"]) == 2 and rec["best_epoch"] in (0, 1, 2)
    save(tmp_path / "m.pt", model, {"training": rec})
    m2, meta = load(tmp_path / "m.pt")
    x = torch.zeros(1, 3, 4)
    assert torch.equal(m2(x), model(x)) and meta["training"]["best_epoch"] == rec["best_epoch"]
    with pytest.raises(ValueError, match="not found"):
        load(tmp_path / "none.pt")
