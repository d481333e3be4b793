"""Out-of-range command-line values are refused before any work, naming the option."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.predict.train import TrainConfig


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["simulate-session", "--scene", "lab", "--seconds", "-5"], "argument --seconds: '-5': expected a number > 0"),
        (["simulate-session", "--scene", "lab", "--jitter-ms", "-1"], "argument --jitter-ms: '-1': expected an integer >= 0"),
        (["simulate-trajectories", "--minutes", "0"], "argument --minutes: '0': expected a number > 0"),
        (["simulate-trajectories", "--minutes", "nan"], "argument --minutes: 'nan': expected a number > 0"),
    ],
)
def test_simulator_options(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], needle: str) -> None:
    with pytest.raises(SystemExit) as ex:
        main([*argv, "--out", str(tmp_path / "out")])
    assert ex.value.code == 2 and needle in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("flag", "value", "needle"),
    [
        ("--epochs", "0", "epochs (--epochs) = 0: expected >= 1"),
        ("--patience", "0", "patience (--patience) = 0: expected >= 1"),
        ("--lr", "-0.001", "lr (--lr) = -0.001: expected > 0"),
        ("--time-budget", "0", "time_budget_s (--time-budget) = 0.0: expected > 0"),
    ],
)
def test_train_settings(tmp_path: Path, capsys: pytest.CaptureFixture[str], flag: str, value: str, needle: str) -> None:
    out = tmp_path / "m.pt"
    argv = ["train", "--train", "a.csv", "--val", "b.csv", "--out", str(out), flag, value]
    assert main(argv) == 2
    assert needle in capsys.readouterr().err and not out.exists()


def test_train_config_checks_python_callers_too() -> None:
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(batch_size=0)
    assert TrainConfig().epochs == 30


def test_params_file_errors_name_the_file_and_field(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"detect": {"pats": {"red_minn": 3}}}))
    assert main(["track", str(tmp_path), "--out", str(tmp_path / "o"), "--params", str(p)]) == 2
    err = capsys.readouterr().err
    assert f"{p}: invalid parameters: detect.pats.red_minn: Extra inputs are not permitted (got 3)" in err
    assert "errors.pydantic.dev" not in err
    p.write_text(json.dumps({"pats": {"red_min": 99}}))  # a DetectParams-only file
    lab = Path(__file__).resolve().parents[1] / "sample_sessions" / "lab"
    assert main(["detect", str(lab), "--out", str(tmp_path / "o"), "--params", str(p)]) == 2
    assert f"{p}: invalid parameters: detect.pats: Value error, red_min (99) must be <= score_max" in capsys.readouterr().err
