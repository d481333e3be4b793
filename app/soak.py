"""``python -m app soak``: load / soak figures of a real server on loopback.

Streams: ``--streams`` clients, each on its own session, send PNG frames over the websocket
(``/api/sessions/{sid}/stream``) at ``--rate`` Hz (the sensor's 4 Hz by default; ``--burst R``
is one stream at R Hz, i.e. faster than real time) for ``--seconds``. Viewers: ``--viewers``
clients, spread over the stream sessions, each holding the session's events websocket and,
unless ``--no-viser``, the viser client's websocket through the ``/viser`` proxy (the dashboard
a lab would have open). The server is a subprocess (``python -m app`` on a temp data dir)
unless ``--server URL`` is given.

Figures: frames sent / acknowledged (stored) / processed, lost (acknowledged, then missing or
never processed) and unacknowledged (the connection died first); latency from frame arrival
at the server to its results (the ``latency_ms`` the server reports) and from the client's
send to the ``processed`` message back (p50 / p99 / max); the server's RSS (start after
warm-up, end, max, growth); the backlog drain time (last frame sent -> last frame processed);
events each viewer missed; and a check through the REST API that every frame is stored and has
a result. Exit status 1 when a frame is lost or a target is missed (``--p99-ms``,
``--max-growth-mb``).

A stream client keeps at most ``max_in_flight`` (32) frames unacknowledged, below the server's
per-socket backlog, so it is never refused with ``backpressure``; the time it waited for
acknowledgements is ``client_window_wait_s`` (seen in the client latency, not the server's).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True)
class SoakConfig:
    """One load run. ``rate_hz`` per stream; ``warmup_s`` is excluded from the RSS baseline."""

    streams: int = 4
    rate_hz: float = 4.0
    viewers: int = 5
    seconds: float = 300.0
    viser: bool = True
    viser_viewers: int | None = None  # how many viewers also hold a viser socket (None = all)
    frame_interval_s: float = 0.25
    warmup_s: float = 10.0
    drain_timeout_s: float = 120.0
    distinct_frames: int = 40
    seed: int = 7
    p99_target_ms: float = 100.0
    max_growth_mb: float = 50.0
    # frames a stream client has sent and not yet seen acknowledged (stored or refused) before
    # it waits: below the server's per-socket backlog (app.api.streams.STREAM_INBOX_FRAMES),
    # so a well-behaved client is never refused with "backpressure"
    max_in_flight: int = 32


@dataclass
class StreamStats:
    session_id: int
    sent: int = 0
    stored: int = 0
    processed: int = 0
    errors: list[str] = field(default_factory=list)
    send_times: dict[int, float] = field(default_factory=dict)
    server_ms: list[float] = field(default_factory=list)
    slow: list[tuple[float, int, float]] = field(default_factory=list)  # (ms, index, s into run)
    client_ms: list[float] = field(default_factory=list)
    last_sent_at: float = 0.0
    last_processed_at: float = 0.0
    processed_indices: set[int] = field(default_factory=set)
    acked_indices: set[int] = field(default_factory=set)
    answered: int = 0  # frames answered "stored" or with an error
    backpressure: int = 0  # frames refused with a 503 backpressure error
    window_wait_s: float = 0.0  # time the sender waited for acknowledgements


@dataclass
class ViewerStats:
    session_id: int
    events_processed: int = 0
    viser_messages: int = 0
    viser_bytes: int = 0
    errors: list[str] = field(default_factory=list)


def percentiles(values: Sequence[float]) -> dict[str, float]:
    """p50 / p95 / p99 / max / n of a list of numbers (empty dict when empty)."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        return {}
    return {
        "p50": round(float(np.percentile(a, 50)), 2), "p95": round(float(np.percentile(a, 95)), 2),
        "p99": round(float(np.percentile(a, 99)), 2), "max": round(float(a.max()), 2), "n": int(a.size),
    }


def rss_mb(pid: int) -> float | None:
    """Resident set size of a process (MB, from /proc), None when unavailable."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class ServerProcess:
    """``python -m app --data-dir DIR --port 0`` in a subprocess; ``url`` once it listens."""

    def __init__(self, data_dir: Path, log_path: Path, timeout: float = 120.0):
        env = dict(os.environ)
        env.update(ECHOTRACK_REGISTER_SAMPLES="false", PYTHONUNBUFFERED="1")
        self.log = open(log_path, "a")  # noqa: SIM115 - open for the child's whole life
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", "--data-dir", str(data_dir), "--port", "0"],
            stdout=subprocess.PIPE, stderr=self.log, text=True, env=env,
        )
        assert self.proc.stdout is not None
        deadline = time.monotonic() + timeout
        self.url = ""
        while time.monotonic() < deadline and not self.url:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with status {self.proc.returncode}; see {log_path}")
            ready, _, _ = select.select([self.proc.stdout], [], [], 0.2)
            if ready:
                line = self.proc.stdout.readline()
                if line.startswith("EchoTrack: http://"):
                    self.url = line.split(" ", 1)[1].strip().rstrip("/")
        if not self.url:
            self.stop()
            raise RuntimeError(f"server did not start within {timeout} s; see {log_path}")

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        self.log.close()


def _ws_url(url: str) -> str:
    return "ws" + url[4:] if url.startswith("http") else url


def run_soak(
    cfg: SoakConfig, server_url: str, server_pid: int | None = None, token: str | None = None,
    frames: Sequence[bytes] | None = None, label: str = "soak",
) -> dict[str, Any]:
    """Run one load test against ``server_url``; returns the figures (see module doc)."""
    import httpx
    from websockets.sync.client import connect

    from app.bench import synthetic_frames
    from app.security import auth_headers
    from pipeline.config import SensorConfig

    headers = auth_headers(token)
    ws_headers = list(headers.items())
    if frames is None:
        frames = synthetic_frames(cfg.distinct_frames, SensorConfig.model_validate({}), seed=cfg.seed)
    n_frames = int(round(cfg.seconds * cfg.rate_hz))
    http = httpx.Client(base_url=server_url, timeout=60.0, headers=headers)
    stamp = f"{label}-{int(time.time() * 1000) % 10**9}"
    streams = [StreamStats(http.post("/api/sessions", json={"name": f"{stamp}-{i}"}).raise_for_status().json()["id"]) for i in range(cfg.streams)]
    viewers = [ViewerStats(streams[i % len(streams)].session_id) for i in range(cfg.viewers)]
    stop_viewers = threading.Event()
    base = _ws_url(server_url)

    def viewer_events(v: ViewerStats, ready: threading.Event) -> None:
        try:
            with connect(f"{base}/api/sessions/{v.session_id}/events", additional_headers=ws_headers, max_size=None) as ws:
                ws.recv(timeout=60)  # hello
                ready.set()
                while not stop_viewers.is_set():
                    try:
                        ev = json.loads(ws.recv(timeout=0.5))
                    except TimeoutError:
                        continue
                    if ev.get("kind") == "frame_processed":
                        v.events_processed += 1
        except Exception as exc:  # noqa: BLE001 - reported in the figures
            v.errors.append(f"events: {type(exc).__name__}: {exc}")
        finally:
            ready.set()

    def viewer_viser(v: ViewerStats, ready: threading.Event) -> None:
        import viser

        try:
            with connect(f"{base}/viser/s/{v.session_id}/", subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
                         additional_headers=ws_headers, max_size=None, open_timeout=120) as ws:
                first = ws.recv(timeout=120)
                v.viser_messages += 1
                v.viser_bytes += len(first)
                ready.set()
                while not stop_viewers.is_set():
                    try:
                        m = ws.recv(timeout=0.5)
                    except TimeoutError:
                        continue
                    v.viser_messages += 1
                    v.viser_bytes += len(m)
        except Exception as exc:  # noqa: BLE001
            v.errors.append(f"viser: {type(exc).__name__}: {exc}")
        finally:
            ready.set()

    threads: list[threading.Thread] = []
    readies: list[threading.Event] = []
    n_viser = len(viewers) if cfg.viser_viewers is None else cfg.viser_viewers
    for k, v in enumerate(viewers):
        targets = [viewer_events] + ([viewer_viser] if cfg.viser and k < n_viser else [])
        for target in targets:
            ev = threading.Event()
            th = threading.Thread(target=target, args=(v, ev), daemon=True)
            th.start()
            threads.append(th)
            readies.append(ev)
    for ev in readies:
        ev.wait(timeout=180)

    rss: list[tuple[float, float]] = []
    stop_rss = threading.Event()

    def sample_rss() -> None:
        while server_pid is not None and not stop_rss.is_set():
            m = rss_mb(server_pid)
            if m is not None:
                rss.append((time.monotonic(), m))
            stop_rss.wait(1.0)

    rss_thread = threading.Thread(target=sample_rss, daemon=True)
    rss_thread.start()

    def stream(s: StreamStats, start_at: float) -> None:
        try:
            # no client keepalive: a sensor client waits on TCP backpressure rather than
            # dropping a slow server (frames then queue at the client, seen in client latency)
            with connect(f"{base}/api/sessions/{s.session_id}/stream", additional_headers=ws_headers,
                         max_size=None, ping_interval=None) as ws:
                done = threading.Event()
                acks = threading.Condition()

                def answered() -> None:
                    with acks:
                        s.answered += 1
                        acks.notify_all()

                def reader() -> None:
                    try:
                        while s.processed < n_frames:
                            m = json.loads(ws.recv(timeout=cfg.drain_timeout_s + cfg.seconds))
                            now = time.perf_counter()
                            if m["type"] == "stored":
                                s.stored += 1
                                s.acked_indices.add(int(m["index"]))
                                answered()
                            elif m["type"] == "processed":
                                idx = int(m["index"])
                                if idx not in s.processed_indices:
                                    s.processed_indices.add(idx)
                                    s.processed += 1
                                    s.server_ms.append(float(m["latency_ms"]))
                                    if float(m["latency_ms"]) > cfg.p99_target_ms:
                                        s.slow.append((float(m["latency_ms"]), idx, now - start_at))
                                    s.client_ms.append((now - s.send_times[idx]) * 1e3)
                                    s.last_processed_at = now
                            else:
                                if m.get("backpressure"):
                                    s.backpressure += 1
                                if "seq" in m:
                                    answered()
                                s.errors.append(str(m)[:300])
                    except Exception as exc:  # noqa: BLE001
                        s.errors.append(f"reader: {type(exc).__name__}: {exc}")
                    finally:
                        done.set()

                rt = threading.Thread(target=reader, daemon=True)
                rt.start()
                period = 1.0 / cfg.rate_hz
                for i in range(n_frames):
                    target = start_at + i * period
                    delay = target - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    w0 = time.perf_counter()
                    with acks:
                        while s.sent - s.answered >= cfg.max_in_flight and not done.is_set():
                            acks.wait(timeout=1.0)
                    s.window_wait_s += time.perf_counter() - w0
                    ws.send(json.dumps({"t": round(i * cfg.frame_interval_s, 6)}))
                    s.send_times[i] = time.perf_counter()
                    ws.send(frames[i % len(frames)])
                    s.sent += 1
                s.last_sent_at = time.perf_counter()
                done.wait(timeout=cfg.drain_timeout_s)
        except Exception as exc:  # noqa: BLE001
            s.errors.append(f"stream: {type(exc).__name__}: {exc}")

    t_start = time.monotonic()
    start_at = time.perf_counter() + 0.5
    senders = [threading.Thread(target=stream, args=(s, start_at + k * (1.0 / cfg.rate_hz) / max(1, cfg.streams)), daemon=True) for k, s in enumerate(streams)]
    for th in senders:
        th.start()
    for th in senders:
        th.join(timeout=cfg.seconds + cfg.drain_timeout_s + 60)
    wall = time.monotonic() - t_start
    time.sleep(1.0)  # the last events reach the viewers
    stop_viewers.set()
    stop_rss.set()
    for th in threads:
        th.join(timeout=10)
    rss_thread.join(timeout=5)

    # every frame stored and processed, seen through the REST API (after the backlog drained:
    # the server goes on processing what it stored even when a client's socket died)
    def results_of(s: StreamStats) -> tuple[int, set[int]]:
        info = http.get(f"/api/sessions/{s.session_id}").raise_for_status().json()
        rid, got = info["live_run_id"], set[int]()
        if rid is not None:
            start = 0
            while start < s.sent:
                page = http.get(f"/api/runs/{rid}/results", params={"start": start, "stop": s.sent}).raise_for_status().json()
                got.update(int(f["index"]) for f in page["frames"])
                start = int(page["stop"])
        return int(info["frame_count"]), got

    deadline = time.monotonic() + cfg.drain_timeout_s
    rest: dict[int, tuple[int, set[int]]] = {}
    while True:
        rest = {s.session_id: results_of(s) for s in streams}
        if all(len(got) >= count for count, got in rest.values()) or time.monotonic() > deadline:
            break
        time.sleep(1.0)
    drained_at = time.perf_counter()
    rest_missing_frames = sum(max(0, s.sent - rest[s.session_id][0]) for s in streams)
    rest_missing_results = sum(len(set(range(s.sent)) - rest[s.session_id][1]) for s in streams)
    # acknowledged frames that are not stored with a result: the figure that must be 0
    lost = sum(len(s.acked_indices - set(range(rest[s.session_id][0]))) + len(s.acked_indices - rest[s.session_id][1]) for s in streams)
    http.close()

    sent = sum(s.sent for s in streams)
    stored = sum(s.stored for s in streams)
    processed = sum(s.processed for s in streams)
    last_sent = max((s.last_sent_at for s in streams), default=0.0)
    if all(s.processed == s.sent and s.sent for s in streams):
        drain = max(s.last_processed_at for s in streams) - last_sent
    else:  # some results came only through the REST check
        drain = drained_at - last_sent if last_sent else float("nan")
    base_rss = [m for t, m in rss if t - t_start >= cfg.warmup_s] or [m for _, m in rss]
    figures: dict[str, Any] = {
        "config": asdict(cfg),
        "wall_s": round(wall, 1),
        "frames_per_stream": n_frames,
        "frames_sent": sent,
        "frames_stored_acked": stored,
        "frames_processed": processed,
        # acknowledged (durably stored) by the server, then missing or never processed
        "frames_lost": lost,
        # sent, but the connection died before the server acknowledged them (the client resends)
        "frames_unacknowledged": sent - stored,
        "rest_missing_frames": rest_missing_frames,
        "rest_missing_results": rest_missing_results,
        "latency_server_ms": percentiles([x for s in streams for x in s.server_ms]),
        "latency_client_ms": percentiles([x for s in streams for x in s.client_ms]),
        # frames over the p99 target: how many, and the 10 slowest (stream, index, ms, s into run)
        "frames_over_target": sum(len(s.slow) for s in streams),
        "slowest": sorted(
            ([i, idx, round(ms, 1), round(at, 1)] for i, s in enumerate(streams) for ms, idx, at in s.slow),
            key=lambda r: -r[2],
        )[:10],
        "backlog_drain_s": round(max(0.0, drain), 3) if drain == drain else None,
        "backpressure_refusals": sum(s.backpressure for s in streams),
        "client_window_wait_s": round(sum(s.window_wait_s for s in streams), 2),
        "stream_errors": [e for s in streams for e in s.errors][:10],
        "viewer_events_missed": sum(
            max(0, next(s.processed for s in streams if s.session_id == v.session_id) - v.events_processed) for v in viewers
        ),
        "viewer_viser_messages": [v.viser_messages for v in viewers[:n_viser]] if cfg.viser else [],
        "viewer_errors": [e for v in viewers for e in v.errors][:10],
    }
    if base_rss:
        peak = max(m for _, m in rss)
        figures["rss_mb"] = {
            "start": round(base_rss[0], 1), "end": round(rss[-1][1], 1), "max": round(peak, 1),
            "growth": round(rss[-1][1] - base_rss[0], 1), "samples": len(rss),
        }
    p99 = figures["latency_server_ms"].get("p99", float("inf"))
    growth = figures.get("rss_mb", {}).get("growth", 0.0)
    figures["verdict"] = {
        "no_frame_lost": figures["frames_lost"] == 0 and figures["frames_unacknowledged"] == 0
        and rest_missing_frames == 0 and rest_missing_results == 0,
        "p99_within_target": p99 <= cfg.p99_target_ms,
        "memory_within_target": growth <= cfg.max_growth_mb,
    }
    return figures


def _print(figures: dict[str, Any], out: Any) -> None:
    for k, v in figures.items():
        if k == "config":
            continue
        print(f"{k}: {v}", file=out)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app soak", description=__doc__.split("\n\n")[0])
    p.add_argument("--streams", type=int, default=4, help="concurrent streams (sessions)")
    p.add_argument("--rate", type=float, default=4.0, help="frames per second per stream (sensor: 4)")
    p.add_argument("--burst", type=float, default=None, help="one stream at this rate (e.g. 40 = 10x real time)")
    p.add_argument("--viewers", type=int, default=5, help="viewers (events + viser websockets)")
    p.add_argument("--no-viser", action="store_true", help="viewers hold only the events websocket")
    p.add_argument("--seconds", type=float, default=300.0, help="how long the streams send")
    p.add_argument("--warmup", type=float, default=10.0, help="seconds excluded from the RSS baseline")
    p.add_argument("--server", default=None, help="a running server's URL (default: start one on a temp dir)")
    p.add_argument("--pid", type=int, default=None, help="with --server: its pid, for RSS")
    p.add_argument("--p99-ms", type=float, default=100.0, help="target p99 arrival->result latency")
    p.add_argument("--max-growth-mb", type=float, default=50.0, help="target RSS growth")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    streams, rate, viewers = args.streams, args.rate, args.viewers
    if args.burst is not None:
        streams, rate = 1, args.burst
    cfg = SoakConfig(
        streams=streams, rate_hz=rate, viewers=viewers, seconds=args.seconds, viser=not args.no_viser,
        warmup_s=args.warmup, p99_target_ms=args.p99_ms, max_growth_mb=args.max_growth_mb,
    )
    from app.security import client_token

    token = client_token()
    with contextlib.ExitStack() as stack:
        if args.server is None:
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="echotrack-soak-")))
            srv = ServerProcess(tmp / "data", tmp / "server.log")
            stack.callback(srv.stop)
            url, pid = srv.url, srv.pid
        else:
            url, pid = args.server.rstrip("/"), args.pid
        figures = run_soak(cfg, url, pid, token)
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    else:
        _print(figures, sys.stdout)
    ok = figures["verdict"]["no_frame_lost"]
    ok = ok and figures["verdict"]["p99_within_target"] and figures["verdict"]["memory_within_target"]
    return 0 if ok else 1
