"""The session viewer when run selections overlap (each `show_run` runs on its own thread)."""

from __future__ import annotations

import threading
from typing import Any

from app.services import Services, UploadFile
from app.settings import Settings
from app.viz.hub import ServicesBackend
from app.viz.viewer import ClientView
from tests.app.conftest import N_FRAMES, png_frames  # noqa: F401 - the fixture
from tests.viz.conftest import open_viewer


class SlowResults(ServicesBackend):
    """Holds `results` of one run until released (a slow first selection)."""

    def __init__(self, services: Services, slow_rid: int):
        super().__init__(services)
        self.slow_rid = slow_rid
        self.armed = False  # the viewer's own first selection is not slowed
        self.entered = threading.Event()
        self.release = threading.Event()

    def results(self, rid: int, *args: Any, **kw: Any) -> Any:
        if self.armed and rid == self.slow_rid:
            self.entered.set()
            assert self.release.wait(30)
        return super().results(rid, *args, **kw)


def test_an_older_selection_finishing_last_changes_nothing(tmp_path: Any, png_frames: list[bytes]) -> None:  # noqa: F811
    svc = Services.open(Settings(data_dir=tmp_path / "data", samples_dir=None, workers=1))
    svc.start()
    viewer: ClientView | None = None
    try:
        sid = svc.import_upload("s", [UploadFile(f"{i}.png", d) for i, d in enumerate(png_frames)]).session.id
        r1 = svc.wait_run(svc.create_run(sid).id).id
        r2 = svc.wait_run(svc.create_run(sid).id).id
        backend = SlowResults(svc, slow_rid=r1)
        viewer = open_viewer(backend, sid)
        backend.armed = True
        first = threading.Thread(target=viewer.show_run, args=(r1,))
        first.start()
        assert backend.entered.wait(30)  # r1 has installed its layers and is reading results
        viewer.show_run(r2)  # the user picked r2 meanwhile
        backend.release.set()
        first.join(30)
        assert viewer.run_id == r2
        assert viewer._layer_run_id == r2 and viewer.layer_cache is not None
        assert len(viewer.results) == N_FRAMES
    finally:
        if viewer is not None:
            viewer.close()
        svc.close()
