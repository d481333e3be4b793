"""The held-out bench of docs/tuning.md on a bounded job: one scene, 4 s sessions, 2 trials."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pipeline.detect.profiles import PROFILE_DIR
from pipeline.sim.session import SIMULATOR_VERSION
from pipeline.tune import bench

SMALL = ["--only", "heldout", "--ray", "none", "--trials", "2", "--seconds", "4", "--scenes", "1", "--json"]


def _run(capsys: pytest.CaptureFixture[str], work: Path, *extra: str) -> dict:
    assert bench.main([*SMALL, "--work", str(work), *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_heldout_from_the_defaults_is_a_fresh_study_each_call(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first = _run(capsys, tmp_path)
    assert first["heldout_train"] == [f"corridor_s11_4s_v{SIMULATOR_VERSION}"]
    assert first["heldout_test"] == [f"corridor_s21_4s_v{SIMULATOR_VERSION}"]
    assert first["heldout_base"] == "defaults"
    # defaults are the base: no separate base row; the dissertation preset is always compared
    assert {k for k in first if k.startswith("heldout_") and isinstance(first[k], dict) and "train" in first[k]} == {
        "heldout_defaults", "heldout_dissertation", "heldout_auto_tuned"}
    # trial 0 is the base, so the best training objective is at least the defaults' own score
    base_train = first["heldout_defaults"]["train"]["objective"]
    assert first["heldout_best_train_objective"] >= base_train - 1e-4
    assert first["heldout_auto_tuned"]["train"]["objective"] == pytest.approx(first["heldout_best_train_objective"], abs=1e-4)
    # a second call re-runs the study instead of continuing the kept one (2 trials, not 4)
    second = _run(capsys, tmp_path)
    assert first["heldout_trials_in_study"] == second["heldout_trials_in_study"] == 2
    assert second["heldout_defaults"] == first["heldout_defaults"]  # re-used renders, same scores


def test_heldout_base_is_a_profile_name_or_a_params_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    by_name = _run(capsys, tmp_path, "--base", "dissertation", "--space", "tracker.*")
    assert by_name["heldout_base"] == "dissertation"
    assert "heldout_base" not in {k for k, v in by_name.items() if isinstance(v, dict) and "train" in v}
    # dissertation runs the nearest tracker: only its 4 dimensions are in 'tracker.*'
    assert by_name["heldout_dimensions"] == 4
    assert Path(by_name["heldout_best_params_file"]).parent.name == "heldout_study_dissertation_tracker-all"
    by_file = _run(capsys, tmp_path, "--base", str(PROFILE_DIR / "dissertation.json"), "--space", "tracker.*")
    assert by_file["heldout_base"].endswith("dissertation.json")
    # the file is not a bundled name, so it gets its own row, equal to the dissertation's
    assert by_file["heldout_base_params"] == by_file["heldout_dissertation"]
    assert by_file["heldout_dissertation"] == by_name["heldout_dissertation"]


def test_heldout_unknown_base_names_the_profiles(tmp_path: Path) -> None:
    from pipeline.detect.profiles import ConfigFileError

    with pytest.raises(ConfigFileError, match="dissertation"):
        bench.main([*SMALL, "--work", str(tmp_path), "--base", "no_such_profile"])
