"""The session viewer's Tune controls, Label-tab run note and presenter mode against a real
`Services` (SQLite, the real pipeline) and a real viser server."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.services import Services, UploadFile
from app.settings import Settings
from app.viz.hub import ServicesBackend
from app.viz.viewer import ClientView
from pipeline.config import Params
from tests.app.conftest import png_frames  # noqa: F401 - the fixture
from tests.viz.conftest import open_viewer

TUNED = {
    "detect": {
        "preprocess": {"faint_ratio": 0.6, "faint_min_pixels": 300},
        "split": {"enabled": True},
        "pats": {"red_min": 4},
    }
}


@pytest.fixture
def two_runs(tmp_path: Path, png_frames: list[bytes]) -> Iterator[tuple[Services, int, int, int]]:  # noqa: F811
    """A session with a run of the dissertation preset and a newer run of other params (detection + split)."""
    svc = Services.open(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))
    svc.start()
    try:
        sid = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
        # the dissertation's values (the package defaults are now the tuned settings)
        from pipeline.detect.profiles import load_profile

        plain = svc.wait_run(svc.create_run(sid, params=load_profile("dissertation")).id).id
        tuned = svc.wait_run(svc.create_run(sid, params=Params.model_validate(TUNED)).id).id
        yield svc, sid, plain, tuned
    finally:
        svc.close()


def control(viewer: ClientView, key: str) -> Any:
    return viewer.gui_params[key][1].value


def test_tune_controls_show_the_params_of_the_run_shown_without_rerunning(two_runs: tuple[Services, int, int, int]) -> None:
    svc, sid, plain, tuned = two_runs
    viewer = open_viewer(ServicesBackend(svc), sid)
    try:
        assert viewer.run_id == tuned  # the newest batch run
        # the controls used to show the defaults (0, 200, unticked, 5) for this run
        assert control(viewer, "detect.preprocess.faint_ratio") == pytest.approx(0.6)
        assert control(viewer, "detect.preprocess.faint_min_pixels") == 300
        assert control(viewer, "detect.split.enabled") is True
        assert control(viewer, "detect.pats.red_min") == 4
        viewer.show_run(plain)  # "Run shown": another run
        assert control(viewer, "detect.preprocess.faint_ratio") == 0.0
        assert control(viewer, "detect.preprocess.faint_min_pixels") == 200
        assert control(viewer, "detect.split.enabled") is False
        assert control(viewer, "detect.pats.red_min") == 5
        viewer.show_run(tuned)
        assert viewer.params == svc.get_run(tuned).params
        time.sleep(0.8)  # past the 0.6 s re-run timer: showing params started nothing
        assert viewer._param_timer is None and viewer.pending_run_id is None
        assert [r.id for r in svc.list_runs(sid)] == [plain, tuned]
    finally:
        viewer.close()


def test_label_tab_names_the_run_and_offers_the_run_with_labels(two_runs: tuple[Services, int, int, int]) -> None:
    svc, sid, plain, tuned = two_runs
    tid = svc.tracks(plain, points=False).tracks[0].id
    svc.set_label(plain, tid, "pedestrian")
    viewer = open_viewer(ServicesBackend(svc), sid)
    try:
        assert viewer.run_id == tuned and viewer.labels == {}
        note = viewer.gui_label_run.content
        assert note.startswith(f"**Labels of run {tuned}**: 0 tracks labelled.")
        assert f"**Run {plain} has 1 labelled track**" in note
        assert viewer.gui_show_labelled.visible and viewer.gui_show_labelled.label == f"Show run {plain} (its 1 label)"
        assert f"Export labelled dataset of run {tuned} (CSV)](/api/runs/{tuned}/export.csv)" in viewer.gui_export.content
        assert "the label column is empty" in viewer.gui_export.content
        assert f"[MOTChallenge (mot.txt)](/api/runs/{tuned}/mot.txt)" in viewer.gui_export.content
        viewer.show_run(plain)
        assert viewer.labels == {tid: "pedestrian"}
        assert viewer.gui_label_run.content.startswith(f"**Labels of run {plain}**: 1 tracks labelled.")
        assert not viewer.gui_show_labelled.visible
        assert viewer.gui_export.content.startswith(f"[Export labelled dataset of run {plain} (CSV)](/api/runs/{plain}/export.csv)")
        assert "the label column is empty" not in viewer.gui_export.content
    finally:
        viewer.close()


def test_presenter_mode_off_restores_playback_and_loop(two_runs: tuple[Services, int, int, int]) -> None:
    svc, sid, _, _ = two_runs
    viewer = open_viewer(ServicesBackend(svc), sid)
    try:
        viewer.playing = False
        viewer.gui_loop.value = False
        assert viewer.loop is False
        mine = sorted(viewer.gui_layers)[:2]  # a layer choice of one's own
        for k, cb in viewer.gui_layers.items():
            cb.value = k in mine
        viewer.set_presenter(True)
        assert viewer.playing and viewer.loop and viewer.gui_loop.value
        viewer.set_presenter(False)
        assert viewer.playing is False and viewer.loop is False and viewer.gui_loop.value is False
        assert sorted(k for k, cb in viewer.gui_layers.items() if cb.value) == mine  # layers as before
        viewer.playing = True  # playing before: still playing after
        viewer.set_presenter(True)
        viewer.set_presenter(False)
        assert viewer.playing is True
    finally:
        viewer.close()


def test_a_session_without_runs_says_how_to_make_one_and_runs_are_named_by_their_origin(
    tmp_path: Path, png_frames: list[bytes]  # noqa: F811
) -> None:
    """A fresh upload has no run: the Label and Tune panels say so (no "0 detections" result
    implied). A run from *Reset to defaults* is named "defaults", one from a preset after it."""
    svc = Services.open(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))
    svc.start()
    viewer: ClientView | None = None
    try:
        sid = svc.import_upload("fresh", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
        viewer = open_viewer(ServicesBackend(svc), sid)
        assert viewer.gui_label_run.content.startswith("_No run shown yet")
        assert viewer.gui_run_status.content.startswith("No run yet: press *Re-run now*")
        viewer.set_params(svc.default_params().model_dump(mode="json"), rerun=True, name="defaults")
        svc.put_preset("site", Params.model_validate(TUNED))
        viewer.set_params(svc.get_preset("site").params, rerun=True, name="preset site")
        names = [r.name for r in svc.list_runs(sid)]
        assert names == ["defaults", "preset site"], names
    finally:
        if viewer is not None:
            viewer.close()
        svc.close()


def test_a_viewer_prints_no_viser_banner(two_runs: tuple[Services, int, int, int], capsys: pytest.CaptureFixture[str]) -> None:
    """viser 1.1.1 prints its internal URL (a bare client on a random port, not the dashboard)
    when a server starts and "(viser) Server stopped" when it stops, whatever ``verbose``; the
    app's own URL is the only one a user should see."""
    svc, sid, _, _ = two_runs
    capsys.readouterr()
    viewer = open_viewer(ServicesBackend(svc), sid)
    viewer.close()
    out = capsys.readouterr()
    assert "viser" not in out.out and f"{viewer.port}" not in out.out, out.out
    assert "viser" not in out.err, out.err


def test_a_streamed_run_fills_the_track_list_and_label_panel(tmp_path: Path, png_frames: list[bytes]) -> None:  # noqa: F811
    """The Label and Metrics tabs of a streamed session stayed at "0 tracks" (the track list
    was built only when a run was loaded), so its tracks could not be labelled or selected."""
    svc = Services.open(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))
    svc.start()
    try:
        sid = svc.create_session("stream").id
        viewer = open_viewer(ServicesBackend(svc), sid)
        try:
            for i, data in enumerate(png_frames):
                svc.add_frame(sid, data, t=0.25 * i, wait=True)
            live = svc.get_session(sid).live_run_id
            assert live is not None

            def shown() -> bool:
                return (
                    viewer.run_id == live and {r.id for r in viewer.rows} == {1, 2}
                    and viewer.gui_counts.content.startswith("2 tracks")
                )

            deadline = time.monotonic() + 20
            while not shown() and time.monotonic() < deadline:
                time.sleep(0.1)
            assert viewer.run_id == live and {r.id for r in viewer.rows} == {1, 2}, viewer.rows
            assert viewer.gui_counts.content.startswith("2 tracks"), viewer.gui_counts.content
            svc.cancel_run(live)  # the stream ends: the panels hold the run's final tracks
            deadline = time.monotonic() + 20
            while svc.get_run(live).status == "running" and time.monotonic() < deadline:
                time.sleep(0.1)
            time.sleep(0.5)
            assert {r.id for r in viewer.rows} == {1, 2}
        finally:
            viewer.close()
    finally:
        svc.close()
