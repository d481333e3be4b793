"""A real server in a subprocess (``python -m app --data-dir D --port 0``) for the fault tests."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


@dataclass
class ServerProc:
    proc: subprocess.Popen[str]
    url: str
    port: int
    data_dir: Path
    log: Path

    @property
    def ws(self) -> str:
        return self.url.replace("http://", "ws://", 1)

    def kill9(self) -> None:
        """SIGKILL: no shutdown handler, no flush, no WAL checkpoint."""
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=30)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.kill9()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def start_server(data_dir: Path, log: Path, env: dict[str, str] | None = None, timeout: float = 90.0, args: list[str] | None = None) -> ServerProc:
    """Start the server and wait for its ``EchoTrack: http://...`` line."""
    full_env = dict(os.environ)
    full_env.update(
        ECHOTRACK_REGISTER_SAMPLES="false", ECHOTRACK_WORKERS="1", ECHOTRACK_MIN_FREE_BYTES="0",
        PYTHONUNBUFFERED="1",
    )
    full_env.pop("ECHOTRACK_TOKEN", None)
    full_env.update(env or {})
    err = open(log, "a")  # noqa: SIM115 - the child writes to it for its whole life
    proc = subprocess.Popen(
        [sys.executable, "-m", "app", "--data-dir", str(data_dir), "--port", "0", *(args or [])],
        cwd=REPO, env=full_env, stdout=subprocess.PIPE, stderr=err, text=True,
    )
    err.close()
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with {proc.returncode}: {log.read_text()[-2000:]}")
        ready, _, _ = select.select([proc.stdout], [], [], 0.2)
        if ready:
            line = proc.stdout.readline()
            if line.startswith("EchoTrack: http://"):
                url = line.split(" ", 1)[1].strip().rstrip("/")
                return ServerProc(proc, url, int(url.rsplit(":", 1)[1]), data_dir, log)
    proc.kill()
    raise RuntimeError(f"server did not start in {timeout} s: {log.read_text()[-2000:]}")
