"""Objectives with known answers, and the Optuna study (best params, report, resume, pruning)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.config import Params
from pipeline.runner import run_session
from pipeline.track.cli import load_params
from pipeline.tune.objective import ObjectiveConfig, SessionTarget, evaluate_session, make_targets
from pipeline.tune.study import TuneJob, run_tuning

from .conftest import REPO, SAMPLES, true_params

TUNED = REPO / "pipeline" / "profiles" / "tracking_tuned.json"


def _with(params: Params, **values: float) -> str:
    from pipeline.tune.space import apply_values

    return apply_values(params, {k.replace("__", "."): v for k, v in values.items()}).model_dump_json()


def test_gt_objective_is_maximal_for_the_true_params(truth_session: Path) -> None:
    target = SessionTarget(str(truth_session))
    cfg = ObjectiveConfig()
    best = evaluate_session(true_params().model_dump_json(), target, cfg)
    assert (best.value, best.metric, best.noise_id_share) == (1.0, 1.0, 0.0)
    assert best.details["frames"] == 40
    for other in (
        _with(true_params(), tracker__kalman__confirm_hits=5),
        _with(true_params(), tracker__kalman__meas_sigma_m=0.3),
        _with(true_params(), detect__preprocess__blur_sigma_px=4.0),
    ):
        assert evaluate_session(other, target, cfg).value < 0.99
    # on a real simulated ground truth: params that never confirm a track score 0 (no noise)
    crowd = SessionTarget(str(SAMPLES / "crowd"))
    none = evaluate_session(_with(true_params(), tracker__kalman__confirm_hits=100, tracker__kalman__live_confirm_level=0.0), crowd, cfg, limit=40)
    assert (none.value, none.details["n_track_ids"]) == (0.0, 0)
    assert evaluate_session(true_params().model_dump_json(), crowd, cfg, limit=40).value > 0.2


def test_labels_objective_on_a_rerun(truth_session: Path, tmp_path: Path) -> None:
    run = pd.DataFrame(run_session(truth_session, true_params()).tracks)
    ids = sorted(run["id"].unique())
    run["id"] = run["id"] + 1000  # the labelled run's IDs are not the new run's
    labels = truth_session / "labels.csv"
    try:
        # every track labelled pedestrian: the params that made them score exactly 1
        labels.write_text(run.assign(label="pedestrian")[["t", "id", "x", "y", "label"]].to_csv(index=False))
        (target,) = make_targets([truth_session], "labels")
        assert target.labels == str(labels)
        s = evaluate_session(true_params().model_dump_json(), target, ObjectiveConfig(kind="labels"))
        assert (s.value, s.metric, s.noise_id_share) == (pytest.approx(1.0), pytest.approx(1.0), 0.0)
        # one of them labelled noise: it is a noise ID of the new run
        noisy = run.assign(label=["noise" if i == ids[-1] + 1000 else "pedestrian" for i in run["id"]])
        labels.write_text(noisy[["t", "id", "x", "y", "label"]].to_csv(index=False))
        (target,) = make_targets([truth_session], "labels")
        s = evaluate_session(true_params().model_dump_json(), target, ObjectiveConfig(kind="labels"))
        assert s.noise_id_share == pytest.approx(1 / len(ids))
        assert s.value == pytest.approx(s.metric - 0.5 / len(ids))
        cons = ObjectiveConfig(kind="labels", max_noise_share=0.0)
        assert cons.value(s.metric, s.noise_id_share) == s.metric
        assert cons.constraint(s.noise_id_share) == pytest.approx(1 / len(ids))
    finally:
        labels.unlink()
    with pytest.raises(ValueError, match="labels.csv not found"):
        make_targets([truth_session], "labels")
    with pytest.raises(ValueError, match="no ground_truth.csv"):
        make_targets([tmp_path], "gt")


def test_tune_writes_best_params_and_a_resumed_study_continues(truth_session: Path, tmp_path: Path) -> None:
    out = tmp_path / "tune"
    argv = ["tune", str(truth_session), "--trials", "2", "--out", str(out), "--params", str(TUNED),
            "--space", "tracker.kalman.confirm_hits"]
    assert main(argv) == 0
    assert [r["number"] for r in _trials(out)] == ["0", "1"]
    # the first trial is the base params (the truth), so it is the best, at exactly 1
    report = json.loads((out / "report.json").read_text())
    assert report["best"]["number"] == 0 and report["best"]["value"] == 1.0
    assert report["trials"] == {"complete": 2}
    assert (out / "objective.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| tracker.kalman.confirm_hits | 3 | 3 |" in (out / "report.md").read_text()
    best = load_params(out / "best_params.json")  # what track --params reads
    assert best.tracker == true_params().tracker and best.predictor == Params.load(TUNED).predictor

    # a second call continues the study: trial numbers go on, the best is kept
    job = TuneJob(sessions=(str(truth_session),), out_dir=str(out), trials=2, base_params=Params.load(TUNED),
                  include=("tracker.kalman.confirm_hits",))
    events: list[int] = []
    res = run_tuning(job, progress=lambda e: events.append(e.study_trials))
    assert [t.number for t in res.trials] == [0, 1, 2, 3] and events == [3, 4]
    assert (res.best_number, res.best_value) == (0, 1.0)
    assert len(_trials(out)) == 4
    # another job in the same folder is refused, naming what differs
    other = TuneJob(sessions=job.sessions, out_dir=str(out), trials=1, base_params=job.base_params,
                    include=job.include, objective=ObjectiveConfig(metric="idf1"))
    with pytest.raises(ValueError, match="another job .*objective"):
        run_tuning(other)


def _trials(out: Path) -> list[dict[str, str]]:
    return pd.read_csv(out / "trials.csv", dtype=str).to_dict("records")


def test_bad_trials_are_pruned_after_the_first_session(truth_session: Path, tmp_path: Path) -> None:
    job = TuneJob(
        sessions=(str(truth_session), str(truth_session)), out_dir=str(tmp_path / "t"), trials=3,
        base_params=true_params(), include=("tracker.kalman.meas_sigma_m",), prune_startup=1, seed=3,
    )
    res = run_tuning(job)
    assert [t.state for t in res.trials] == ["complete", "pruned", "pruned"]
    assert [len(t.sessions) for t in res.trials] == [2, 1, 1]
    assert all(t.value is not None and t.value < 1.0 for t in res.trials[1:])


def test_cli_errors_name_the_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["tune", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    assert "nope: no such session" in capsys.readouterr().err
    assert main(["tune", str(SAMPLES / "lab"), "--out", str(tmp_path / "o"), "--space", "x.*"]) == 2
    assert "'x.*' matches no tunable field" in capsys.readouterr().err
    assert main(["tune", "--ray", str(SAMPLES / "lab"), str(SAMPLES / "crowd"), "--out", str(tmp_path / "o")]) == 2
    assert "that is a path, not a Ray address" in capsys.readouterr().err


def test_cancel_stops_the_job_and_still_writes_outputs(truth_session: Path, tmp_path: Path) -> None:
    import threading

    cancel = threading.Event()
    job = TuneJob(sessions=(str(truth_session),), out_dir=str(tmp_path / "c"), trials=5,
                  base_params=true_params(), include=("tracker.kalman.confirm_hits",))
    res = run_tuning(job, progress=lambda e: cancel.set(), cancel=cancel)
    assert res.cancelled and [t.number for t in res.trials] == [0]
    assert (res.best_number, res.best_value) == (0, 1.0)
    assert (tmp_path / "c" / "best_params.json").is_file()
