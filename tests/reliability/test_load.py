"""Load (short versions of ``python -m app soak``, on loopback, stopping by themselves):
four 4 Hz streams with five viewers, and one stream bursting at 40 Hz (10x real time).

Asserted: no frame lost (every frame acknowledged, stored and processed, also checked through
the REST API), every viewer got every result, the backlog drained. Latency is printed, not
asserted: the 100 ms p99 target is a figure of the soak command (docs/reliability.md), not a
timed test.
"""

from __future__ import annotations

import json
import threading

import httpx
from websockets.sync.client import connect

from app.bench import synthetic_frames
from app.soak import SoakConfig, run_soak
from pipeline.config import SensorConfig
from tests.reliability.conftest import Crash


def check(fig: dict[str, object], cfg: SoakConfig) -> None:
    print({k: v for k, v in fig.items() if k != "config"})
    n = cfg.streams * round(cfg.seconds * cfg.rate_hz)
    assert fig["frames_sent"] == n and fig["frames_stored_acked"] == n and fig["frames_processed"] == n, fig
    assert fig["frames_lost"] == 0 and fig["frames_unacknowledged"] == 0
    assert fig["rest_missing_frames"] == 0 and fig["rest_missing_results"] == 0
    assert fig["stream_errors"] == [] and fig["viewer_errors"] == []
    assert fig["viewer_events_missed"] == 0
    lat = fig["latency_server_ms"]
    assert isinstance(lat, dict) and lat["n"] == n, lat  # a latency for every frame
    drain = fig["backlog_drain_s"]
    assert isinstance(drain, float) and drain < cfg.drain_timeout_s


def test_four_streams_and_five_viewers(crash: Crash) -> None:
    # five viewers on the events websocket, one of them also with the viser client's websocket
    cfg = SoakConfig(streams=4, rate_hz=4.0, viewers=5, viser_viewers=1, seconds=8.0, warmup_s=3.0, drain_timeout_s=90.0)
    fig = run_soak(cfg, crash.srv.url, crash.srv.proc.pid, label="load")
    check(fig, cfg)
    assert all(m > 0 for m in fig["viewer_viser_messages"])  # type: ignore[attr-defined]


def test_burst_at_40_hz(crash: Crash) -> None:
    cfg = SoakConfig(streams=1, rate_hz=40.0, viewers=1, seconds=4.0, viser=False, warmup_s=1.0, drain_timeout_s=90.0)
    fig = run_soak(cfg, crash.srv.url, crash.srv.proc.pid, label="burst")
    check(fig, cfg)


def test_flat_out_client_gets_an_answer_per_frame_and_pongs(crash: Crash) -> None:
    """A client sending as fast as it can without reading: the server keeps reading the socket
    (its ping/pong works while frames wait), answers every frame once by ``seq`` (``stored``, or
    a 503 ``backpressure`` error when its per-socket backlog is full, frame not stored), and
    processes every stored frame."""
    n = 100
    frames = synthetic_frames(10, SensorConfig.model_validate({}), seed=3)
    url = crash.srv.url
    with httpx.Client(base_url=url, timeout=60) as h:
        sid = h.post("/api/sessions", json={"name": "flat-out"}).raise_for_status().json()["id"]
        answers: dict[int, dict[str, object]] = {}
        processed: set[int] = set()
        errors: list[str] = []
        with connect(f"{crash.srv.ws}/api/sessions/{sid}/stream", max_size=None, ping_interval=None) as ws:
            def reader() -> None:
                try:
                    while True:
                        m = json.loads(ws.recv(timeout=120))
                        if m["type"] == "processed":
                            processed.add(int(m["index"]))
                        elif "seq" in m:
                            assert int(m["seq"]) not in answers, m
                            answers[int(m["seq"])] = m
                        else:
                            errors.append(str(m))
                        stored = [a for a in answers.values() if a["type"] == "stored"]
                        if len(answers) == n and len(processed) == len(stored):
                            return
                except Exception as exc:  # noqa: BLE001 - reported below
                    errors.append(f"{type(exc).__name__}: {exc}")

            rt = threading.Thread(target=reader, daemon=True)
            rt.start()
            for i in range(n):
                ws.send(json.dumps({"t": round(i * 0.25, 6)}))
                ws.send(frames[i % len(frames)])
            assert ws.ping().wait(60), "no pong while frames wait to be stored"
            rt.join(timeout=180)
        assert errors == [] and not rt.is_alive()
        assert sorted(answers) == list(range(n))
        stored_idx = {int(a["index"]) for a in answers.values() if a["type"] == "stored"}  # type: ignore[call-overload]
        refused = [a for a in answers.values() if a["type"] != "stored"]
        assert all(a["status"] == 503 and a["backpressure"] for a in refused), refused[:3]
        assert processed == stored_idx and len(stored_idx) + len(refused) == n
        print({"stored": len(stored_idx), "refused_backpressure": len(refused)})
        info = h.get(f"/api/sessions/{sid}").json()
        assert info["frame_count"] == len(stored_idx)
        res = h.get(f"/api/runs/{info['live_run_id']}/results", params={"start": 0, "stop": n}).json()
        assert {int(f["index"]) for f in res["frames"]} == stored_idx
