"""A short simulated session run through the real pipeline, shared by the viz tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from pipeline.config import Params, SensorConfig
from pipeline.frames import open_session
from pipeline.runner import Pipeline
from pipeline.sim.scenes import load_scene
from pipeline.sim.session import simulate_session
from pipeline.types import FrameResult


@pytest.fixture(scope="session")
def sim_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("viz-sim") / "lab6"
    simulate_session(load_scene("lab"), 6.0, 3, out)
    return out


@pytest.fixture(scope="session")
def sim_results(sim_session: Path) -> list[FrameResult]:
    sensor = SensorConfig()
    source = open_session(sim_session / "frames", sensor)
    pipe = Pipeline(sensor, Params())
    return list(pipe.run(source))


def open_viewer(backend: Any, sid: int) -> Any:
    """A `ClientView` over a session's server-wide scope (no browser); its ``close`` closes the
    session viewer too."""
    from app.viz.viewer import SessionViewer

    session = SessionViewer(backend, sid, serve_clients=False)
    view = session.open_view()
    close_view = view.close
    closed: list[bool] = []

    def close() -> None:  # the view first (its render thread ends), then the session viewer,
        if closed:  # whose own close calls this one again for its views
            return
        closed.append(True)
        close_view()
        session.close()

    view.close = close  # type: ignore[method-assign]
    return view
