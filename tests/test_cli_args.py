"""Out-of-range command-line values are refused before any work, naming the option."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.config import Params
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
    assert (
        f"{p}: invalid parameters (a detection-only file, read as the detect block): pats: Value error, "
        "red_min (99) must be <= score_max" in capsys.readouterr().err
    )


# --------------------------------------------------------------- review defects (fix-cli)

LAB = Path(__file__).resolve().parents[1] / "sample_sessions" / "lab"


def _small_session(folder: Path, n: int = 4, bad_at: int | None = None) -> Path:
    """n copies of the lab session's first frames under their own names; frame ``bad_at`` cut."""
    folder.mkdir(parents=True)
    for i, src in enumerate(sorted((LAB / "frames").iterdir())[:n]):
        data = src.read_bytes()
        (folder / src.name).write_bytes(data[: len(data) // 2] if i == bad_at else data)
    return folder


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["track", "S", "--out", "o", "--limit", "0"], "argument --limit: '0': expected an integer >= 1"),
        (["track", "S", "--out", "o", "--limit", "-5"], "argument --limit: '-5': expected an integer >= 1"),
        (["detect-quality", "S", "--limit", "0"], "argument --limit: '0': expected an integer >= 1"),
        (["bench", "--only", "fronted"], "argument --only: invalid choice: 'fronted' (choose from 'frontend', "
         "'tracking', 'prediction', 'simulator', 'app')"),
        (["detect-quality", "S", "--profile", "sim_tuned", "--params", "p.json"],
         "argument --params: not allowed with argument --profile"),
    ],
)
def test_bad_arguments_are_refused_by_argparse(
    capsys: pytest.CaptureFixture[str], argv: list[str], needle: str
) -> None:
    with pytest.raises(SystemExit) as ex:
        main(argv)
    assert ex.value.code == 2 and needle in capsys.readouterr().err


def test_simulate_session_shorter_than_one_frame_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s"
    assert main(["simulate-session", "--scene", "lab", "--seconds", "0.1", "--out", str(out)]) == 2
    assert capsys.readouterr().err == "error: --seconds 0.1: shorter than one frame at 4 Hz; expected at least 0.25 s\n"
    assert not out.exists()
    assert main(["simulate-session", "--scene", "lab", "--seconds", "0.25", "--out", str(out), "--seed", "3"]) == 0
    assert len(list((out / "frames").iterdir())) == 1


@pytest.mark.parametrize(
    "argv",
    [
        ["track", str(LAB), "--no-progress"],
        ["detect", str(LAB)],
        ["simulate-session", "--scene", "lab", "--seconds", "1"],
    ],
)
def test_out_naming_a_file_is_refused_by_name(tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("keep me")
    assert main([*argv, "--out", str(afile)]) == 2
    assert capsys.readouterr().err == f"error: --out {afile}: exists and is not a folder (expected an output folder)\n"
    assert afile.read_text() == "keep me"


def test_detect_writes_nothing_when_a_frame_fails_part_way(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rec = _small_session(tmp_path / "rec", n=4, bad_at=2)
    out = tmp_path / "out"
    assert main(["detect", str(rec), "--out", str(out), "--overlays"]) == 2
    assert "PNG data could not be decoded" in capsys.readouterr().err
    assert not out.exists()  # created by this run, so removed again with nothing in it
    out.mkdir()
    (out / "detections.csv").write_text("older run\n")
    assert main(["detect", str(rec), "--out", str(out), "--overlays"]) == 2
    assert sorted(p.name for p in out.iterdir()) == ["detections.csv"]
    assert (out / "detections.csv").read_text() == "older run\n"
    good = _small_session(tmp_path / "good", n=3)
    assert main(["detect", str(good), "--out", str(out), "--overlays"]) == 0
    assert (out / "detections.csv").read_text().startswith("frame,t,band,")
    assert len(list((out / "overlays").iterdir())) == 3
    assert sorted(p.name for p in out.iterdir()) == ["detections.csv", "overlays"]


def test_params_typo_at_the_top_level_is_reported_there(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "toptypo.json"
    p.write_text(json.dumps({"detcet": {"pats": {"red_min": 4}}}))
    for cmd in (["detect", str(LAB)], ["track", str(LAB), "--no-progress"]):
        assert main([*cmd, "--out", str(tmp_path / "o"), "--params", str(p)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(
            f"error: {p}: invalid parameters: detcet: Extra inputs are not permitted; the top-level "
            "keys of a params file are detect, tracker, predictor (a detection-only file has "
            "DetectParams' keys: preprocess, pats,"
        ), err
        assert "detect.detcet" not in err
    assert not (tmp_path / "o").exists()


def test_track_accepts_a_detection_only_params_file_like_detect(tmp_path: Path) -> None:
    p = tmp_path / "detonly.json"
    p.write_text(json.dumps({"pats": {"red_min": 4}}))
    out = tmp_path / "o"
    assert main(["track", str(LAB), "--out", str(out), "--params", str(p), "--limit", "2",
                 "--no-progress", "--predictor", "none"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["params"]["detect"]["pats"]["red_min"] == 4 and summary["counts"]["frames"] == 2
    assert summary["params"]["tracker"] == json.loads(json.dumps(Params().tracker.model_dump(mode="json")))


@pytest.mark.parametrize(
    ("block", "field"),
    [
        ({"predictor": {"model_path": "site.pt"}}, "predictor.model_path"),
        ({"detect": {"exclusion": {"mask_path": "mask.png"}}}, "detect.exclusion.mask_path"),
    ],
)
def test_a_missing_file_named_in_params_names_the_params_file_and_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, block: dict[str, object],
    field: str,
) -> None:
    monkeypatch.chdir(tmp_path)
    p = tmp_path / "p.json"
    p.write_text(json.dumps(block))
    name = field.rsplit(".", 1)[0].split(".")[-1]
    missing = "site.pt" if name == "predictor" else "mask.png"
    for cmd in (["track", str(LAB), "--no-progress"], ["detect", str(LAB)]):
        assert main([*cmd, "--out", str(tmp_path / "o"), "--params", str(p)]) == 2
        assert capsys.readouterr().err == (
            f"error: {p}: {field}: file '{missing}' not found (relative paths are resolved from "
            f"the working directory, {tmp_path})\n"
        )
