"""Command line of ``python -m app``."""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

# Websocket settings of the server. Stream sockets are always read (frames wait in a bounded
# queue to be stored, app/api/streams.py), so the keepalive's pongs are not stuck behind unread
# frames; a 60 s pong timeout (uvicorn: 20 s) still drops dead peers within ~80 s but survives
# a machine whose event loop is delayed by CPU contention. No per-message deflate: frames are
# PNG already, and compressing every result / viser message costs event-loop CPU per viewer.
WS_PING_INTERVAL_S = 20.0
WS_PING_TIMEOUT_S = 60.0


def _serve_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m app",
        description="EchoTrack dashboard server. Sub-commands: 'ingest' (stream a folder), "
        "'bench' (measure), 'bench-switch' (session switch in headless Chromium), 'soak' (load / soak figures). Settings also come from ECHOTRACK_* environment variables.",
    )
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="port (default 8000; 0 = any free)")
    p.add_argument("--data-dir", type=Path, default=None, help="data directory (default per user)")
    p.add_argument(
        "--token-file", type=Path, default=None,
        help="file holding the access token (required to serve on a non-loopback --host; "
        "or set ECHOTRACK_TOKEN)",
    )
    p.add_argument("--log-level", default="warning")
    return p


def serve(argv: Sequence[str]) -> int:
    import uvicorn

    from app.main import create_app
    from app.memory import MallocTrimmer, tune_malloc
    from app.security import InsecureBind, TokenError, data_dir_problem
    from app.settings import load_settings

    args = _serve_parser().parse_args(argv)
    tune_malloc()  # before any thread starts: fewer malloc arenas, less resident memory kept
    trimmer = MallocTrimmer()
    settings = load_settings(
        host=args.host, port=args.port, data_dir=args.data_dir, token_file=args.token_file
    )
    problem = data_dir_problem(settings)
    if problem is not None:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        app = create_app(settings)
    except (InsecureBind, TokenError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    config = uvicorn.Config(
        app, host=settings.host, port=settings.port, log_level=args.log_level,
        ws_ping_interval=WS_PING_INTERVAL_S, ws_ping_timeout=WS_PING_TIMEOUT_S,
        ws_per_message_deflate=False, ws_max_size=settings.max_frame_bytes + 4096,
    )
    server = uvicorn.Server(config)

    def announce() -> None:
        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if server.started and server.servers:
            host, port = server.servers[0].sockets[0].getsockname()[:2]
            shown = f"[{host}]" if ":" in str(host) else host
            print(f"EchoTrack: http://{shown}:{port}/", flush=True)
            if getattr(app.state, "access_token_required", False):
                print("access token required: open the page once with ?token=<token>", flush=True)

    threading.Thread(target=announce, daemon=True).start()
    try:
        server.run()
    except KeyboardInterrupt:
        # uvicorn shuts down gracefully on Ctrl-C / SIGINT (runs stopped, database closed),
        # then raises the signal again, which asyncio turns into KeyboardInterrupt or not
        # depending on where its task is: either way a stop asked for, not a crash to show a
        # traceback for. A second Ctrl-C during that shutdown forces the exit and skips it.
        if server.force_exit:
            print("EchoTrack: forced stop (shutdown skipped: runs in flight resume or are "
                  "marked interrupted on the next start)", flush=True)
            return 130
    finally:
        trimmer.stop()
    if not server.started:  # e.g. the port is taken: uvicorn has logged why
        print("error: the server did not start (the reason is logged above)", file=sys.stderr)
        return 3
    print("EchoTrack: stopped", flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "ingest":
        from app.ingest import main as ingest_main

        return ingest_main(argv[1:])
    if argv and argv[0] == "bench":
        from app.bench import main as bench_main

        return bench_main(argv[1:])
    if argv and argv[0] == "bench-switch":
        from app.viz.bench_switch import main as bench_switch_main

        return bench_switch_main(argv[1:])
    if argv and argv[0] == "soak":
        from app.soak import main as soak_main

        return soak_main(argv[1:])
    if argv and argv[0] == "serve":
        argv = argv[1:]
    return serve(argv)
