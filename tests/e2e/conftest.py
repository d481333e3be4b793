"""End-to-end fixtures: the real app on a free port (uvicorn in a thread) over a temp data dir
with one simulated sample session, and headless Chromium (Debian's /usr/bin/chromium) through
playwright. Screenshots go to tests/e2e/screenshots/ (git-ignored)."""

from __future__ import annotations

import shutil
import socket
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.conftest import CHROME_ARGS, CHROMIUM

SCREENSHOTS = Path(__file__).resolve().parent / "screenshots"

pytestmark = pytest.mark.e2e


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class LiveServer:
    url: str
    session_id: int
    run_id: int
    client: httpx.Client
    app: Any  # the FastAPI app (in this process): tests read server-side viewer state from app.state.viz

    def get(self, path: str, **kw: Any) -> Any:
        r = self.client.get(self.url + path, **kw)
        r.raise_for_status()
        return r.json()


@contextmanager
def running_app(data_dir: Path, samples_dir: Path, name: str) -> Iterator[tuple[str, httpx.Client, Any]]:
    """The real app (uvicorn in a thread named ``name``) on a free port over ``data_dir``, with
    the sample sessions in ``samples_dir``, one job worker; yields (url, client, app) once
    ``/api/health`` answers, stops the server after."""
    import uvicorn

    from app.main import create_app
    from app.settings import load_settings

    port = _free_port()
    settings = load_settings(data_dir=data_dir, samples_dir=samples_dir, port=port, workers=1)
    app = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, name=name, daemon=True)
    thread.start()
    url = f"http://127.0.0.1:{port}"
    client = httpx.Client(timeout=30.0)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if client.get(url + "/api/health").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the app ({name}) did not start within 60 s")
            time.sleep(0.1)
        yield url, client, app
    finally:
        server.should_exit = True
        thread.join(timeout=15)
        client.close()


@pytest.fixture(scope="session")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    from pipeline.sim.scenes import load_scene
    from pipeline.sim.session import simulate_session

    root = tmp_path_factory.mktemp("e2e")
    samples = root / "samples"
    # 10 s of the lab scene (40 frames): a walker, the car and the near-field splash.
    simulate_session(load_scene("lab"), 10.0, 11, samples / "lab-e2e")
    with running_app(root / "data", samples, "e2e-uvicorn") as (url, client, app):
        deadline = time.monotonic() + 120
        sessions = client.get(url + "/api/sessions").json()
        assert sessions, "the sample session was not registered"
        sid = int(sessions[0]["id"])
        rid = int(sessions[0]["latest_run_id"])
        while client.get(f"{url}/api/runs/{rid}").json()["status"] in ("queued", "running"):
            if time.monotonic() > deadline:
                raise RuntimeError("the sample run did not finish")
            time.sleep(0.1)
        yield LiveServer(url=url, session_id=sid, run_id=rid, client=client, app=app)


@contextmanager
def chromium_page(playwright_sync: Any, width: int = 1280, height: int = 760) -> Iterator[Any]:
    """A page of a fresh headless Chromium (its own profile in a temp dir, removed after)."""
    d = tempfile.mkdtemp(prefix="echotrack-chromium-")
    try:
        ctx = playwright_sync.chromium.launch_persistent_context(
            d, executable_path=CHROMIUM, headless=True, args=CHROME_ARGS, viewport={"width": width, "height": height}
        )
        try:
            page = ctx.pages[0] if ctx.pages else ctx.new_page()
            page.set_default_timeout(60_000)
            yield page
        finally:
            ctx.close()
    finally:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture
def open_browser(playwright_sync: Any) -> Iterator[Callable[[], Any]]:
    """Factory of fresh Chromium browsers (each its own profile); returns a page."""
    with ExitStack() as stack:

        def make(width: int = 1280, height: int = 760) -> Any:
            return stack.enter_context(chromium_page(playwright_sync, width, height))

        yield make


def screenshot(page: Any, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path))
    return path
