"""The landing page's re-pointable viewer pages ("slots", `app.viz.hub.ViewerSlots`): a slot's
websocket is proxied to its session's viser server, and moving the slot to another session
closes that websocket so the (booted) client reconnects to the new session."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from app.viz.hub import SLOT_RE, ViewerSlots
from tests.app.conftest import upload

PROTO = ["viser-v1.1.1"]


def test_slots_move_between_sessions_and_call_the_open_connections_back() -> None:
    slots = ViewerSlots(max_slots=2)
    a = slots.new(1)
    assert SLOT_RE.fullmatch(a) and slots.target(a) == 1
    calls: list[str] = []
    detach = slots.attach(a, lambda: calls.append("a1"))
    slots.attach(a, lambda: calls.append("a2"))
    assert slots.point(a, 1) and calls == []  # same session: the connection stays
    assert slots.point(a, 2) and sorted(calls) == ["a1", "a2"] and slots.target(a) == 2
    detach()
    calls.clear()
    assert slots.point(a, 3) and calls == ["a2"]
    assert not slots.point("x" * 16, 1) and slots.target("x" * 16) is None
    b, c = slots.new(5), slots.new(6)  # a third slot: the least recently pointed (a) is forgotten
    assert slots.target(a) is None and slots.target(b) == 5 and slots.target(c) == 6
    assert len({slots.new(1) for _ in range(20)}) == 20


@pytest.mark.timeout(120)  # a websocket the move failed to close would block its receive
def test_a_slot_page_is_proxied_to_its_session_and_moving_it_closes_its_websocket(
    client: TestClient, session_zip: bytes
) -> None:
    s1 = upload(client, session_zip, name="one")["session"]["id"]
    s2 = upload(client, session_zip, name="two")["session"]["id"]
    r = client.post("/viser/slots", params={"session": s1})
    assert r.status_code == 201 and r.json()["session"] == s1
    slot = r.json()["slot"]
    page = client.get(f"/viser/slot/{slot}/")
    assert page.status_code == 200 and "<script" in page.text and "viser_keys" not in page.text
    assert "document.hasFocus = function" in page.text  # embedded: reconnects without the focus
    hub = client.app.state.viz  # type: ignore[attr-defined]
    with client.websocket_connect(f"/viser/slot/{slot}", subprotocols=PROTO) as ws:
        assert len(ws.receive_bytes()) > 0  # session 1's server state
        assert client.post(f"/viser/slots/{slot}", params={"session": s2}).json() == {"slot": slot, "session": s2}
        with pytest.raises(WebSocketDisconnect) as closed:
            while True:
                ws.receive_bytes()
        assert closed.value.code == 1000 and closed.value.reason == "moved to another session"
    assert hub.slots.target(slot) == s2
    with client.websocket_connect(f"/viser/slot/{slot}/", subprotocols=PROTO) as ws:  # the reconnect
        assert len(ws.receive_bytes()) > 0
        # the same session again: nothing to move, the connection stays
        assert client.post(f"/viser/slots/{slot}", params={"session": s2}).status_code == 200
        assert len(hub.viewer(s2).server._websock_server._live_connections) == 1
    # unknown ids: 404 naming them
    r = client.post("/viser/slots", params={"session": 9999})
    assert r.status_code == 404 and r.json()["detail"] == "session 9999 not found"
    r = client.post(f"/viser/slots/{slot}", params={"session": 9999})
    assert r.status_code == 404 and r.json()["detail"] == "session 9999 not found"
    r = client.post(f"/viser/slots/{'A' * 16}", params={"session": s1})
    assert r.status_code == 404 and r.json()["detail"] == f"viewer slot {'A' * 16} not found"
    assert client.get(f"/viser/slot/{'A' * 16}/").status_code == 404
    assert client.get("/viser/slot/short/").status_code == 422
    assert client.post("/viser/slots/short", params={"session": s1}).status_code == 422
    with client.websocket_connect(f"/viser/slot/{'A' * 16}", subprotocols=PROTO) as ws:
        with pytest.raises(WebSocketDisconnect) as closed:
            ws.receive_bytes()
        assert closed.value.code == 4404 and closed.value.reason == f"viewer slot {'A' * 16} not found"
