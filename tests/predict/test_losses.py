"""Training losses (``--loss``): known values, the minimisers they stand for, the checkpoint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.cli import main
from pipeline.predict import cli as predict_cli
from pipeline.predict.lstm import load_checkpoint
from pipeline.predict.train import LOSSES, SELECT, masked_loss, masked_mse, row_loss
from tests.predict.synth import curved_table, write_csv


def test_distance_loss_known_value() -> None:
    # errors (3, 4) and (0, 0) normalised; eps = 0.01 m / 2.5 m = 0.004
    pred = torch.tensor([[[3.0, 4.0], [0.0, 0.0], [9.0, 9.0]]])
    target = torch.zeros(1, 3, 2)
    mask = torch.tensor([[True, True, False]])
    eps = 0.004
    want = (math.sqrt(25.0 + eps**2) + eps) / 2.0
    got = float(masked_loss(pred, target, mask, "distance", disp_scale=2.5))
    assert got == pytest.approx(want, rel=1e-6)
    # with half the MSE added: + 0.5 * (25 + 0) / 2
    got2 = float(masked_loss(pred, target, mask, "distance", mse_weight=0.5, disp_scale=2.5))
    assert got2 == pytest.approx(want + 0.5 * 12.5, rel=1e-6)
    assert float(masked_loss(pred, target, mask, "mse")) == float(masked_mse(pred, target, mask)) == 12.5


def test_softhit_loss_known_values() -> None:
    # sigma = 0.15 m; an error of 0.30 m (2 sigma) costs 1 - exp(-2); errors in metres at scale 1
    se = torch.tensor([0.0, 0.30**2, 10.0**2], dtype=torch.float64)
    got = row_loss(se, "softhit", disp_scale=1.0).numpy()
    np.testing.assert_allclose(got, [0.0, 1.0 - math.exp(-2.0), 1.0], atol=1e-12)
    with pytest.raises(ValueError, match="unknown loss"):
        row_loss(se, "l1")


def test_distance_minimiser_is_the_median_mse_the_mean() -> None:
    # three futures on a line: 0, 0 and 3 -> mean 1 (misses all), median 0 (hits two)
    futures = torch.tensor([[0.0, 0.0], [0.0, 0.0], [3.0, 0.0]])
    mask = torch.ones(1, 3, dtype=torch.bool)
    xs = torch.linspace(-0.5, 3.5, 401)
    best = {}
    for loss in ("mse", "distance", "softhit"):
        vals = [float(masked_loss(torch.tensor([[x, 0.0]]).expand(3, 2)[None], futures[None], mask, loss, disp_scale=1.0)) for x in xs]
        best[loss] = float(xs[int(np.argmin(vals))])
    assert best["mse"] == pytest.approx(1.0, abs=0.01)
    assert best["distance"] == pytest.approx(0.0, abs=0.01)
    assert best["softhit"] == pytest.approx(0.0, abs=0.01)


def test_cli_choices_match_the_training_module() -> None:
    assert predict_cli.LOSSES == LOSSES and predict_cli.SELECT == SELECT


def test_loss_option_round_trips_through_checkpoint(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    write_csv(str(tmp_path / "tr.csv"), curved_table(rng, 6, 16, noise=0.02), with_targets=True)
    write_csv(str(tmp_path / "va.csv"), curved_table(rng, 3, 16, noise=0.02), with_targets=True)
    out = tmp_path / "m.pt"
    args = ["train", "--train", str(tmp_path / "tr.csv"), "--val", str(tmp_path / "va.csv"),
            "--out", str(out), "--epochs", "1", "--no-progress", "--loss", "distance",
            "--mse-weight", "0.25", "--select", "hit"]
    assert main(args) == 0
    _, _, meta = load_checkpoint(out)
    cfg = meta["training"]["config"]
    assert (cfg["loss"], cfg["mse_weight"], cfg["select"]) == ("distance", 0.25, "hit")


def test_mixture_nll_known_value_and_mode_readout(rng: np.random.Generator) -> None:
    from pipeline.predict.lstm import Arch, DisplacementLSTM
    from pipeline.predict.train import mixture_nll

    # one unit Gaussian at 0: NLL of 0 is log(2 pi); of (3, 4) log(2 pi) + 25 / 2
    mu = torch.zeros(2, 1, 2)
    ls = torch.zeros(2, 1)
    lg = torch.zeros(2, 1)
    got = mixture_nll(mu, ls, lg, torch.tensor([[0.0, 0.0], [3.0, 4.0]])).numpy()
    np.testing.assert_allclose(got, [math.log(2 * math.pi), math.log(2 * math.pi) + 12.5], rtol=1e-6)
    # two equal-weight components: the narrower one is the forecast
    model = DisplacementLSTM(Arch(hidden=4, layers=1, residual=False, mixture=2))
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.copy_(torch.tensor([1.0, 0.0, 0.0, 0.0, 0.0, 2.0, -1.0, 0.0]))
    x = torch.zeros(3, 4)
    np.testing.assert_allclose(model.readout(torch.zeros(3, 4), x).detach().numpy(), [[0.0, 2.0]] * 3)


def test_mixture_components_start_at_different_widths() -> None:
    """A fresh mixture head is not symmetric: with zero inputs its K components share the cv
    mean but start at widths 0.3 .. 0.03 (log-spaced, in units of disp_scale), so the
    likelihood's gradient differs between them from the first step; the readout (highest
    density peak) is then the narrowest one. Without the asymmetry every component got the
    same gradient and training sat on a plateau (docs/prediction.md)."""
    from pipeline.predict.lstm import Arch, DisplacementLSTM

    model = DisplacementLSTM(Arch(hidden=8, layers=1, mixture=3))
    with torch.no_grad():
        model.head.weight.zero_()
    x = torch.tensor([[0.0, 0.0, 0.4, -0.2]])
    mu, log_sig, logit = model.mixture_params(torch.zeros(1, 8), x)
    np.testing.assert_allclose(log_sig.exp().detach().numpy(), [[0.3, 0.3 * 0.1**0.5, 0.03]], rtol=1e-5)
    np.testing.assert_allclose(mu.detach().numpy(), [[[0.4, -0.2]] * 3], atol=1e-7)  # residual: the cv step
    assert logit.abs().max().item() == 0.0
    # gradients of the likelihood of one target differ between the components
    from pipeline.predict.train import mixture_nll

    model.zero_grad()
    mu, log_sig, logit = model.mixture_params(torch.zeros(1, 8), x)
    mixture_nll(mu, log_sig, logit, torch.tensor([[0.45, -0.2]])).sum().backward()
    grad = model.head.bias.grad
    assert grad is not None
    g = grad.view(3, 4)[:, 2]
    assert len({round(float(v), 6) for v in g}) == 3


def test_mixture_online_matches_whole_sequence(rng: np.random.Generator) -> None:
    from pipeline.predict.api import predict_table
    from pipeline.predict.lstm import Arch, DisplacementLSTM, LSTMPredictor, Norm

    torch.manual_seed(2)
    pred = LSTMPredictor(DisplacementLSTM(Arch(hidden=16, layers=2, mixture=3)), Norm())
    table = curved_table(rng, n_tracks=3, n=12, noise=0.03)
    offline = pred.predict_table(table)
    online = predict_table(pred, table)
    np.testing.assert_allclose(online, offline, atol=1e-5)


def test_mdn_training_runs_and_round_trips(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    write_csv(str(tmp_path / "tr.csv"), curved_table(rng, 6, 16, noise=0.02), with_targets=True)
    out = tmp_path / "m.pt"
    args = ["train", "--train", str(tmp_path / "tr.csv"), "--val", str(tmp_path / "tr.csv"),
            "--out", str(out), "--epochs", "2", "--no-progress", "--loss", "mdn", "--mixture", "3"]
    assert main(args) == 0
    model, _, meta = load_checkpoint(out)
    assert model.arch.mixture == 3 and meta["training"]["config"]["loss"] == "mdn"
    hist = meta["training"]["history"]
    assert len(hist) == 2 and all(np.isfinite(h["val_loss"]) for h in hist)
    assert main(args[:-2]) != 0  # mdn without a mixture head: an error, no model
    # fine-tuning it without --loss keeps the mixture head and its loss
    ft = tmp_path / "ft.pt"
    assert main([*args[:5], "--out", str(ft), "--epochs", "1", "--no-progress", "--init", str(out)]) == 0
    model2, _, meta2 = load_checkpoint(ft)
    assert model2.arch.mixture == 3 and meta2["training"]["config"]["loss"] == "mdn"
