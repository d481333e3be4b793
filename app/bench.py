"""``python -m app bench``: the two app figures of issue 6.

1. Re-run: a session of ``--frames`` frames re-run with new params through the services (job
   pool, frames from the in-memory cache, results stored in SQLite): wall time from
   ``create_run`` to ``done``. Also the first run after the cache was dropped (disk + decode).
2. Streaming latency: frames streamed over a real websocket to a uvicorn server on loopback at
   ``--rate`` Hz; latency = client send -> the ``processed`` message with the results back at the
   client (so it includes the durable store, processing, the DB write and both socket hops).
   The server-side figure (frame arrival -> result published) is reported too.

Frames: ``--session PATH`` (a session folder or zip), else ``sample_sessions/lab`` when present,
else synthetic frames (moving blobs over speckle, seeded).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.services import Services, UploadFile
from app.settings import Settings, default_samples_dir
from pipeline.config import Params, SensorConfig
from pipeline.frames import encode_png, open_session


def synthetic_frames(n: int, sensor: SensorConfig, seed: int) -> list[bytes]:
    """``n`` PNG frames (sensor size): sparse speckle, a static wall and two walkers crossing
    at ~1 m/s in opposite directions (wrapping around); deterministic for a seed."""
    rng = np.random.default_rng(seed)
    h, w = sensor.height, sensor.width
    yy, xx = np.mgrid[0:h, 0:w]
    out = []
    for i in range(n):
        img = ((rng.random((h, w)) < 0.01) * rng.integers(40, 160, (h, w))).astype(np.uint8)
        img[int(h * 0.86) : int(h * 0.86) + 10, w // 6 : 5 * w // 6] = 200
        for r0, c0, vc in ((0.43 * h, 40, 25), (0.66 * h, w - 40, -20)):
            c = (c0 + vc * i) % (w + 200) - 100
            img[(yy - r0) ** 2 / 150 + (xx - c) ** 2 / 300 < 1] = 230
        out.append(encode_png(img))
    return out


def _frames(args: argparse.Namespace, sensor: SensorConfig) -> tuple[list[UploadFile], str, SensorConfig]:
    path = Path(args.session) if args.session else default_samples_dir() / "lab"
    if path.exists():
        src = open_session(path)
        names = getattr(src, "names", None)
        folder = getattr(src, "folder", None)
        if names is not None and folder is not None:
            files = [UploadFile(n, (Path(folder) / n).read_bytes()) for n in names[: args.frames]]
            return files, str(path), src.sensor
    data = synthetic_frames(args.frames, sensor, args.seed)
    return [UploadFile(f"{i:05d}.png", d) for i, d in enumerate(data)], "synthetic", sensor


def _pct(v: Sequence[float]) -> dict[str, float]:
    a = np.asarray(v, dtype=np.float64)
    if a.size == 0:
        return {}
    return {
        "p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)),
        "p99": float(np.percentile(a, 99)), "max": float(a.max()), "n": float(a.size),
    }


def serial_pass(svc: Services, sid: int, params: Params) -> tuple[float, float]:
    """(wall s, process CPU s) of the session's cached frames run through a fresh pipeline of
    the services' factory in a plain loop on this thread: no job pool, no threads, no JSON, no
    SQLite (the reference the app's re-run is compared with)."""
    frames = svc.session_frames(sid)
    sensor = svc.get_session(sid).sensor
    t0, c0 = time.perf_counter(), time.process_time()
    pipe = svc._pipeline_factory(sensor, params)
    for fr in frames:
        pipe.process(fr)
    return time.perf_counter() - t0, time.process_time() - c0


def bench_rerun(svc: Services, sid: int, repeats: int = 3) -> dict[str, Any]:
    """Cold run, then ``repeats`` re-runs with other params through the services, each
    followed by a serial pass of the same pipeline over the same cached frames (interleaved,
    so both see the same machine load); medians of each.

    The app's overhead is measured in CPU time: the process CPU of a re-run (all its threads)
    minus that of the serial pass. It is not "wall per frame minus the pipeline's own stage
    times": the re-run runs the blur, detection + tracking and prediction + storing on three
    threads that overlap, so its wall time is below the sum of the stage times and that
    difference was negative (-2.35 ms/frame) without meaning anything. The wall time the
    overlap saves is reported separately (``rerun_pipelining_saved_ms_per_frame``).
    """
    out: dict[str, Any] = {}
    svc.cache.drop(sid)
    t0 = time.perf_counter()
    r = svc.wait_run(svc.create_run(sid, name="cold").id, timeout=600)
    out["cold_run_s"] = time.perf_counter() - t0
    out["cold_load_s"] = r.timings.get("load_s")
    p = Params.model_validate({"detect": {"pats": {"red_min": 6}}})
    walls: list[float] = []
    cpu: list[float] = []
    serial_walls: list[float] = []
    serial_cpu: list[float] = []
    best: tuple[float, Any] | None = None
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        r = svc.wait_run(svc.create_run(sid, params=p, name="rerun").id, timeout=600)
        dt = time.perf_counter() - t0
        cpu.append(time.process_time() - c0)
        if r.status != "done":
            raise RuntimeError(f"bench run failed: {r.error}")
        walls.append(dt)
        if best is None or dt < best[0]:
            best = (dt, r)
        sw, sc = serial_pass(svc, sid, p)
        serial_walls.append(sw)
        serial_cpu.append(sc)
    assert best is not None
    dt, r = best
    n = max(1, int(r.total))
    out["rerun_s"] = dt  # best wall time (the figure tracked in docs/app.md)
    out["rerun_median_s"] = float(np.median(walls))
    out["rerun_repeats"] = len(walls)
    # CPU seconds the re-run used (all threads of this process): what it costs on an idle
    # machine, insensitive to other people's load
    out["rerun_cpu_s"] = min(cpu)
    out["rerun_fps"] = r.total / dt
    out["rerun_pipeline_ms_per_frame"] = float(r.timings.get("mean_ms_total", 0.0))
    out["rerun_serial_s"] = float(np.median(serial_walls))
    out["rerun_serial_cpu_s"] = float(np.median(serial_cpu))
    # what the app adds (job pool, thread hand-offs, result dicts, JSON, SQLite, events), in CPU
    # ms per frame; the raw difference of two medians can come out slightly below 0 from timing
    # noise when the overhead is small, so the headline figure is clamped at 0 and the signed
    # value kept beside it
    raw = (float(np.median(cpu)) - out["rerun_serial_cpu_s"]) * 1e3 / n
    out["rerun_app_overhead_raw_ms_per_frame"] = raw
    out["rerun_app_overhead_ms_per_frame"] = max(0.0, raw)
    # wall time per frame the overlapping stages save against the serial loop (> 0: faster)
    out["rerun_pipelining_saved_ms_per_frame"] = (out["rerun_serial_s"] - out["rerun_median_s"]) * 1e3 / n
    out["rerun_frames"] = r.total
    # the two stages' CPU seconds (job thread: detect + track; writer thread: prediction, JSON,
    # SQLite): on an idle 2-core machine the wall time is about the larger one
    out["rerun_cpu_front_s"] = r.timings.get("cpu_s_front")
    out["rerun_cpu_writer_s"] = r.timings.get("cpu_s_writer")
    out["loadavg_1min"] = os.getloadavg()[0]
    return out


def bench_stream(svc_settings: Settings, files: list[UploadFile], sensor: SensorConfig, rate_hz: float, n: int) -> dict[str, Any]:
    import uvicorn
    from websockets.sync.client import connect

    from app.main import create_app

    app = create_app(svc_settings)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning"))
    th = threading.Thread(target=server.run, daemon=True)
    th.start()
    while not server.started:
        time.sleep(0.02)
    port = server.servers[0].sockets[0].getsockname()[1]
    svc: Services = app.state.services
    sid = svc.create_session("bench-stream", sensor).id
    sent: dict[int, float] = {}
    latencies: list[float] = []
    try:
        with connect(f"ws://127.0.0.1:{port}/api/sessions/{sid}/stream", max_size=None) as ws:
            done = threading.Event()

            def reader() -> None:
                while len(latencies) < n:
                    msg = json.loads(ws.recv())
                    if msg["type"] == "processed":
                        latencies.append((time.perf_counter() - sent[msg["index"]]) * 1e3)
                    elif msg["type"] == "error":
                        raise RuntimeError(msg["detail"])
                done.set()

            rt = threading.Thread(target=reader, daemon=True)
            rt.start()
            period = 1.0 / rate_hz
            start = time.perf_counter()
            for i in range(n):
                target = start + i * period
                while time.perf_counter() < target:
                    time.sleep(min(0.002, max(0.0, target - time.perf_counter())))
                ws.send(json.dumps({"t": i * sensor.frame_interval}))
                sent[i] = time.perf_counter()
                ws.send(files[i % len(files)].data)
            done.wait(timeout=60)
        server_side = svc.live_latencies_ms(sid)
        worker_cpu = svc.live_cpu_ms(sid)
    finally:
        server.should_exit = True
        th.join(timeout=30)
    return {
        "stream_rate_hz": rate_hz,
        "stream_latency_ms": _pct(latencies),
        "stream_server_latency_ms": _pct(server_side),
        # CPU the live worker spent per frame: the latency floor on an idle machine
        "stream_worker_cpu_ms": _pct(worker_cpu),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    sensor = SensorConfig.model_validate({})
    files, source, sensor = _frames(args, sensor)
    figures: dict[str, Any] = {"source": source, "frames": len(files)}
    with tempfile.TemporaryDirectory(prefix="echotrack-bench-") as tmp:
        settings = Settings(data_dir=Path(tmp) / "a", samples_dir=None, workers=1)
        svc = Services.open(settings)
        svc.start()
        try:
            t0 = time.perf_counter()
            up = svc.import_upload("bench", files, sensor)
            figures["upload_import_s"] = time.perf_counter() - t0
            figures.update(bench_rerun(svc, up.session.id, args.repeats))
        finally:
            svc.close()
        if args.stream_frames > 0:
            s2 = Settings(data_dir=Path(tmp) / "b", samples_dir=None, workers=1)
            figures.update(bench_stream(s2, files, sensor, args.rate, args.stream_frames))
    return figures


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point for a ``pipeline.bench`` SECTIONS row: figures under the "app" key."""
    ns = argparse.Namespace(
        frames=getattr(args, "frames", 480), seed=getattr(args, "seed", 7), session=None,
        rate=10.0, stream_frames=120, repeats=3,
    )
    return {"app": run(ns)}


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--frames", type=int, default=480, help="frames of the re-run session")
    p.add_argument("--session", default=None, help="session folder or zip (default sample lab)")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--rate", type=float, default=10.0, help="stream rate (Hz)")
    p.add_argument("--stream-frames", type=int, default=120, help="frames to stream (0 = skip)")
    p.add_argument("--repeats", type=int, default=3, help="re-runs (each followed by a serial pass)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    args = p.parse_args(argv)
    figures = run(args)
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    else:
        for k, v in figures.items():
            print(f"{k}: {v}", file=sys.stdout)
    return 0
