"""Load (short versions of ``python -m app soak``, on loopback, stopping by themselves):
four 4 Hz streams with five viewers, and one stream bursting at 40 Hz (10x real time).

Asserted: no frame lost (every frame acknowledged, stored and processed, also checked through
the REST API), every viewer got every result, the backlog drained. Latency is printed and
only bounded loosely here (``LATENCY_TRIPWIRE_MS``): this 2-core machine is shared, so the
100 ms p99 target is a figure of the soak command (docs/reliability.md), not a timed test.
"""

from __future__ import annotations

import os

from app.soak import SoakConfig, run_soak
from tests.reliability.conftest import Crash

LATENCY_TRIPWIRE_MS = float(os.environ.get("ECHOTRACK_TEST_P99_TRIPWIRE_MS", "20000"))


def check(fig: dict[str, object], cfg: SoakConfig) -> None:
    print({k: v for k, v in fig.items() if k != "config"})
    n = cfg.streams * round(cfg.seconds * cfg.rate_hz)
    assert fig["frames_sent"] == n and fig["frames_stored_acked"] == n and fig["frames_processed"] == n, fig
    assert fig["frames_lost"] == 0 and fig["frames_unacknowledged"] == 0
    assert fig["rest_missing_frames"] == 0 and fig["rest_missing_results"] == 0
    assert fig["stream_errors"] == [] and fig["viewer_errors"] == []
    assert fig["viewer_events_missed"] == 0
    lat = fig["latency_server_ms"]
    assert isinstance(lat, dict) and lat["n"] == n and lat["p99"] < LATENCY_TRIPWIRE_MS, lat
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
