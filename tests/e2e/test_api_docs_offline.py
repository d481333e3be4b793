"""/docs and /redoc render the API's operations in headless Chromium with every request to
another origin than the server blocked (no internet: the assets come from this server)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit

import pytest

from tests.e2e.conftest import LiveServer

pytestmark = pytest.mark.e2e


def _block_other_origins(page: Any, blocked: list[str]) -> None:
    def route(r: Any) -> None:
        host = urlsplit(r.request.url).hostname
        if r.request.url.startswith(("data:", "blob:")) or host == "127.0.0.1":
            r.continue_()
        else:
            blocked.append(r.request.url)
            r.abort()

    page.route("**/*", route)


def test_swagger_ui_renders_offline(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    page = open_browser()
    blocked: list[str] = []
    _block_other_origins(page, blocked)
    page.goto(live_server.url + "/docs")
    page.wait_for_selector(".opblock-summary-path", timeout=60_000)
    paths = page.locator(".opblock-summary-path").all_inner_texts()
    assert any("/api/sessions/{sid}/autotune" in p.replace("\u200b", "") for p in paths), paths[:10]
    assert len(paths) > 30
    assert blocked == []


def test_redoc_renders_offline(live_server: LiveServer, open_browser: Callable[..., Any]) -> None:
    page = open_browser()
    blocked: list[str] = []
    _block_other_origins(page, blocked)
    page.goto(live_server.url + "/redoc")
    # ReDoc titles each operation with its summary (from the route function: mot_txt -> Mot Txt)
    page.wait_for_selector('h2:has-text("Mot Txt")', timeout=60_000)
    assert page.locator('h2:has-text("Start")').count() >= 1  # POST /api/sessions/{sid}/autotune
    assert page.locator("h2").count() > 30  # one heading per operation
    assert blocked == []
