"""``python -m app [--host H] [--port P] [--data-dir DIR]`` serves the dashboard;
``python -m app ingest --watch DIR --session NAME [--server URL]`` streams a folder's new frames;
``python -m app bench`` measures re-run and streaming latency."""

from __future__ import annotations

import sys

from app.cli import main

if __name__ == "__main__":
    sys.exit(main())
