"""Issue 23's smaller viewer items against a real `Services` and viser server: saving a preset
confirms, the "Mark as" buttons show the selected track's label, the Ground-truth layer only
with ground truth, a chart click seeks, Space / Escape / P, and two viewers of one session keep
their own view state while sharing labels."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from app.services import Services, UploadFile
from app.settings import Settings
from app.viz import tables
from app.viz.hub import ServicesBackend
from app.viz.viewer import SessionViewer
from app.viz.viewer.panels import COUNTS_TITLE
from tests.app.conftest import png_frames  # noqa: F401 - the fixture


@pytest.fixture
def one_run(tmp_path: Path, png_frames: list[bytes]) -> Iterator[tuple[Services, int, int]]:  # noqa: F811
    svc = Services.open(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))
    svc.start()
    try:
        sid = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
        rid = svc.wait_run(svc.create_run(sid).id).id
        yield svc, sid, rid
    finally:
        svc.close()


def wait_for(cond: Callable[[], bool], what: str, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


def test_small_items(one_run: tuple[Services, int, int]) -> None:
    svc, sid, rid = one_run
    session = SessionViewer(ServicesBackend(svc), sid, serve_clients=False)
    try:
        view = session.open_view()
        # no ground truth in this upload: no Ground truth checkbox
        assert view.gui_layers["ground_truth"].visible is False and view.gui_layers["trails"].visible is True
        # saving a preset confirms (and an empty name says why nothing was saved)
        view.save_preset("  ")
        assert view.gui_preset_status.content.startswith("**Not saved:**")
        view.save_preset("mine")
        assert view.gui_preset_status.content == f"✓ Saved preset **mine** (run {rid}'s params as shown in Tune)."
        assert "mine" in [p.name for p in svc.list_presets()] and view.gui_preset_list.value == "mine"
        # "Mark as" shows the selected track's current label
        tid = view.rows[0].id
        view.select_track(tid)
        assert tuple(view.gui_label_buttons.options) == tables.LABELS
        view.set_label(tid, "noise")
        assert tuple(view.gui_label_buttons.options) == tuple(("✓ noise" if lab == "noise" else lab) for lab in tables.LABELS)
        assert tables.label_of_button("✓ noise") == "noise" and tables.label_of_button("unsure") == "unsure"
        # a click on the counts chart at 3/4 of its width shows the frame at 3/4 of its time range
        t0, t1 = view.plot_ranges[COUNTS_TITLE]
        index = view.seek_plot(COUNTS_TITLE, 0.75)
        times = list(svc.frames_info(sid).times)
        assert abs(times[index] - (t0 + 0.75 * (t1 - t0))) <= 0.13 and view.index == index
        with pytest.raises(ValueError, match="fraction=1.5: expected 0 <= fraction <= 1"):
            view.seek_plot(COUNTS_TITLE, 1.5)
        with pytest.raises(ValueError, match="plot 'nope'"):
            view.seek_plot("nope", 0.5)
        # keys: Space toggles playback, P / Escape presenter mode
        assert view.on_key("space") == "playing" and view.playing
        assert view.on_key("space") == "paused" and not view.playing
        assert view.on_key("p") == "presenter on" and view.presenter and view.gui_presenter.value
        assert view.on_key("escape") == "presenter off" and not view.presenter and not view.gui_presenter.value
        with pytest.raises(ValueError, match="key='x': expected one of space, escape, p"):
            view.on_key("x")
    finally:
        session.close()


class WsClient:
    """A websocket client of a viser server (what a browser tab is to it), its messages drained."""

    def __init__(self, port: int):
        import msgspec.msgpack
        from viser import _messages
        from websockets.sync.client import connect

        self.ws = connect(f"ws://127.0.0.1:{port}/", subprotocols=["viser-v1.1.1"], max_size=None)  # type: ignore[list-item]
        # viser counts a client as connected from its first camera message (a 1280 x 760 canvas)
        cam = _messages.ViewerCameraMessage(
            wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.0, 1.8, 6.0), fov=0.9, near=0.01, far=100.0,
            image_height=760, image_width=1280, look_at=(0.0, 1.8, 0.0), up_direction=(0.0, 1.0, 0.0),
        )
        self.ws.send(msgspec.msgpack.encode(cam.as_serializable_dict()))
        self.thread = threading.Thread(target=self._drain, daemon=True)
        self.thread.start()

    def _drain(self) -> None:
        try:
            for _ in self.ws:
                pass
        except Exception:  # noqa: BLE001 - closed
            return

    def close(self) -> None:
        self.ws.close()


def test_two_viewers_keep_their_own_view_state_and_share_labels(one_run: tuple[Services, int, int]) -> None:
    svc, sid, rid = one_run
    session = SessionViewer(ServicesBackend(svc), sid)
    clients = [WsClient(session.port), WsClient(session.port)]
    try:
        wait_for(lambda: len(session.views()) == 2, "a view per connected client")
        a, b = session.views()
        assert a.client is not None and b.client is not None and a.client.client_id != b.client.client_id
        assert a.layer_cache is b.layer_cache  # one layer computation for both
        a.set_index(7)
        a.gui_layers["trails"].value = False
        a._on_layer_toggle()
        a.set_presenter(True)
        assert b.index == 0 and "trails" in b.scene.visible and not b.presenter and not b.playing
        assert "trails" not in a.scene.visible or a.presenter
        tid = a.rows[0].id
        a.set_label(tid, "pedestrian")  # data: reaches the other viewer through the bus
        wait_for(lambda: b.labels.get(tid) == "pedestrian", "the label in the second viewer")
        a.set_presenter(False)
        assert a.index == 7 and "trails" not in a.scene.visible
        clients[1].close()  # a browser gone: its view is closed, the other stays
        wait_for(lambda: len(session.views()) == 1, "the closed client's view removed")
        (left,) = session.views()
        gone = b if left is a else a
        assert gone._closed and not left._closed
    finally:
        for c in clients:
            c.close()
        session.close()


def test_autotune_controls_start_follow_and_apply(one_run: tuple[Services, int, int]) -> None:
    svc, sid, rid = one_run
    session = SessionViewer(ServicesBackend(svc), sid, serve_clients=False)
    try:
        view = session.open_view()
        view.start_autotune(None, 2)  # nothing to score against yet: says why
        assert view.gui_at_status.content.startswith("**Not started:** objective: session")
        rows = view.rows
        assert len(rows) >= 2
        svc.set_label(rid, rows[0].id, "pedestrian")
        svc.set_label(rid, rows[1].id, "noise")
        view.start_autotune("labels", 2)
        assert view.autotune_id is not None
        svc.wait_autotune(view.autotune_id, timeout=300)
        wait_for(lambda: "**done**, 2/2 trials" in view.gui_at_status.content, "the finished job in the status line", 60)
        assert view.gui_at_apply.visible and not view.gui_at_cancel.visible, view.gui_at_status.content
        assert view.gui_at_progress.value == 100.0
        view.apply_autotune()
        assert f"autotune-{view.autotune_id}" in [p.name for p in svc.list_presets()]
        assert view.pending_run_id is not None
        # the apply's own line, or the job's line once its "applied" event has come in
        status = view.gui_at_status.content
        name = f"autotune-{view.autotune_id}"
        assert status.startswith(f"Best params saved as preset **{name}**") or f"Applied as preset **{name}** (run {view.pending_run_id})" in status, status
        svc.wait_run(view.pending_run_id)
        wait_for(lambda: view.run_id == svc.get_autotune(view.autotune_id or 0).applied_run_id, "the applied run shown", 60)
    finally:
        session.close()
