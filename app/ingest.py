"""``python -m app ingest --watch DIR --session NAME [--server URL]``: follow the folder the
sensor software writes into and stream each new, fully written PNG to a running server.

A file is sent once its size has been stable for one poll interval and it ends with the PNG
``IEND`` chunk. A file whose size stays the same for ``--incomplete-timeout`` seconds (default
5) without that end chunk (a truncated or otherwise broken PNG) is logged as an ERROR naming
the file and skipped; later frames are sent meanwhile. Frames go out in name order (sensor
names sort by time) through ``POST /api/sessions/{id}/frames?name=<file name>``, so
sensor-style names give the times. Connection failures are retried (the frame is kept) until
the server answers; a 4xx answer (a PNG that does not decode, a wrong image size, a time not
after the last frame's) is logged as an ERROR and the file skipped. The session is created
when it does not exist, and again when it is deleted on the server while the watcher runs (a
404 for the session: the frame is resent to the new session, logged as a WARNING; if the
session cannot be made again the watcher stops with `SessionLost`, never dropping frames
silently). Stopping the watcher (Ctrl-C) ends the session's live run, as the landing page's
Stop does, so the dashboard no longer shows the session as live. Files whose names the session already holds (``GET /frames`` ``names``: e.g.
``--existing`` after a restart of the watcher) are not sent again: one INFO line says how many.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from threading import Event
from typing import Any

import httpx

from pipeline.config import SensorConfig
from pipeline.frames import frame_times

log = logging.getLogger(__name__)


class SessionLost(RuntimeError):
    """The session went away on the server and could not be made again (the watcher stops)."""

PNG_END = b"IEND\xaeB`\x82"
#: seconds a file's size may stay unchanged without the PNG end chunk before it is given up
INCOMPLETE_TIMEOUT_S = 5.0


def is_complete_png(path: Path) -> bool:
    """True when the file ends with the PNG IEND chunk (written completely)."""
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            if size < 20:
                return False
            fh.seek(size - 8)
            return fh.read(8) == PNG_END
    except OSError:
        return False


@dataclass
class Ingester:
    """Scans ``folder`` and posts new complete PNGs to session ``session`` on ``client``.

    ``client`` is an ``httpx.Client`` whose base URL is the server (a FastAPI TestClient works).
    """

    folder: Path
    session: str
    client: httpx.Client
    include_existing: bool = False
    sensor: SensorConfig | None = None
    #: a file whose size has not changed for this long but that still does not end with the
    #: PNG end chunk is reported (log ERROR, ``failed``) and skipped
    incomplete_timeout_s: float = INCOMPLETE_TIMEOUT_S
    clock: Callable[[], float] = time.monotonic
    sent: set[str] = field(default_factory=set)
    failed: dict[str, str] = field(default_factory=dict)
    session_id: int | None = None
    _sizes: dict[str, int] = field(default_factory=dict)
    _since: dict[str, float] = field(default_factory=dict)  # when the size last changed
    _started: bool = False
    #: file names of the frames the session already holds on the server (not sent again)
    _stored: set[str] = field(default_factory=set)

    def ensure_session(self) -> int:
        """The id of the session named ``session`` (created when missing); also reads the names
        of the frames it already holds."""
        r = self.client.get("/api/sessions")
        r.raise_for_status()
        for s in r.json():
            if s["name"] == self.session:
                self.session_id = int(s["id"])
                info = self.client.get(f"/api/sessions/{self.session_id}/frames")
                info.raise_for_status()
                self._stored = set(info.json().get("names") or ())
                return self.session_id
        body: dict[str, Any] = {"name": self.session}
        if self.sensor is not None:
            body["sensor"] = self.sensor.model_dump(mode="json")
        r = self.client.post("/api/sessions", json=body)
        r.raise_for_status()
        self.session_id = int(r.json()["id"])
        self._stored = set()
        return self.session_id

    def _candidates(self) -> list[Path]:
        try:
            return [p for p in self.folder.iterdir() if p.is_file() and p.suffix.lower() == ".png"]
        except OSError as exc:
            log.warning("cannot list %s: %s", self.folder, exc)
            return []

    def scan_once(self) -> list[str]:
        """One poll: send every file that became complete since the last poll; returns names."""
        if self.session_id is None:
            self.ensure_session()
        paths = self._candidates()
        if not self._started:
            self._started = True
            if not self.include_existing:
                self.sent.update(p.name for p in paths)
                return []
        known = [p.name for p in paths if p.name in self._stored and p.name not in self.sent]
        if known:
            self.sent.update(known)
            log.info(
                "%d PNG(s) in %s are already stored in session %r (id %s), not sent again: %s",
                len(known), self.folder, self.session, self.session_id, ", ".join(sorted(known)[:5])
                + (", ..." if len(known) > 5 else ""),
            )
        ready: list[Path] = []
        for p in paths:
            if p.name in self.sent or p.name in self.failed:
                continue
            try:
                size = p.stat().st_size
            except OSError:
                continue
            now = self.clock()
            if self._sizes.get(p.name) != size:
                self._sizes[p.name] = size
                self._since[p.name] = now
                continue
            if is_complete_png(p):
                ready.append(p)
            elif now - self._since.get(p.name, now) >= self.incomplete_timeout_s:
                self._give_up(p.name, size, now - self._since[p.name])
        if not ready:
            return []
        ordered, _, _ = frame_times(
            [p.name for p in ready], self.sensor or SensorConfig.model_validate({}), strict=False
        )
        out = []
        for name in ordered:
            if self._send(self.folder / name):
                out.append(name)
        return out

    def _give_up(self, name: str, size: int, stable_s: float) -> None:
        """Skip a file that stopped growing but is not a complete PNG (truncated / broken)."""
        self._sizes.pop(name, None)
        self._since.pop(name, None)
        self.failed[name] = (
            f"incomplete PNG: {size} bytes without the PNG end chunk (IEND), "
            f"unchanged for {stable_s:.1f} s; not sent"
        )
        log.error("%s rejected: %s", name, self.failed[name])

    def _send(self, path: Path) -> bool:
        data = path.read_bytes()
        recreated = False
        while True:
            try:
                r = self.client.post(
                    f"/api/sessions/{self.session_id}/frames",
                    params={"name": path.name},
                    content=data,
                    headers={"content-type": "image/png"},
                )
            except httpx.TransportError as exc:
                log.warning("server unreachable (%s); retrying %s", exc, path.name)
                time.sleep(1.0)
                continue
            if r.status_code >= 500:
                log.warning("server error %d on %s; retrying", r.status_code, path.name)
                time.sleep(1.0)
                continue
            if r.status_code == 404 and self._session_gone(r):
                lost = self.session_id
                if recreated:
                    raise SessionLost(
                        f"session {self.session!r} (id {lost}) was made again but the server still "
                        f"answers {self._detail(r)!r}; {path.name} and later frames are not sent"
                    )
                recreated = True
                try:
                    self.ensure_session()
                except httpx.HTTPError as exc:
                    raise SessionLost(
                        f"session {self.session!r} (id {lost}) is gone on the server and could not "
                        f"be created again ({exc}); {path.name} and later frames are not sent"
                    ) from exc
                log.warning(
                    "session %r (id %s) is gone on the server (%s); sending %s and later frames to "
                    "session id %s", self.session, lost, self._detail(r), path.name, self.session_id,
                )
                continue
            self._sizes.pop(path.name, None)
            self._since.pop(path.name, None)
            if r.status_code >= 400:
                self.failed[path.name] = f"{r.status_code}: {self._detail(r)}"
                log.error("%s rejected: %s", path.name, self.failed[path.name])
                return False
            self.sent.add(path.name)
            return True

    @staticmethod
    def _detail(r: httpx.Response) -> str:
        if r.headers.get("content-type", "").startswith("application/json"):
            body = r.json()
            return str(body.get("detail", r.text)) if isinstance(body, dict) else r.text
        return r.text

    def _session_gone(self, r: httpx.Response) -> bool:
        """A 404 about the session itself (``session N not found``), not about something else."""
        return f"session {self.session_id} not found" in self._detail(r)

    def finish(self) -> int | None:
        """End the session's live run (``POST /api/runs/{rid}/cancel``: the frames already sent
        are processed first), so the dashboard no longer shows the session as live once the
        watcher stops. Returns the run id, or None when no live run was receiving frames."""
        if self.session_id is None:
            return None
        r = self.client.get(f"/api/sessions/{self.session_id}")
        if r.status_code == 404:
            return None
        r.raise_for_status()
        rid = r.json().get("live_run_id")
        if rid is None:
            return None
        self.client.post(f"/api/runs/{int(rid)}/cancel").raise_for_status()
        log.info("live run %s of session %r ended", rid, self.session)
        return int(rid)

    def run(self, stop: Event, poll_s: float = 0.1) -> None:
        """Poll until ``stop`` is set."""
        while not stop.is_set():
            for name in self.scan_once():
                print(f"sent {name}", flush=True)
            stop.wait(poll_s)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m app ingest", description=__doc__.split("\n\n")[0])
    p.add_argument("--watch", type=Path, required=True, help="folder the sensor writes PNGs into")
    p.add_argument("--session", required=True, help="session name (created if missing)")
    p.add_argument("--server", default="http://127.0.0.1:8000", help="server URL")
    p.add_argument("--existing", action="store_true", help="also send the PNGs already there")
    p.add_argument("--poll", type=float, default=0.1, help="poll interval (s)")
    p.add_argument(
        "--incomplete-timeout", type=float, default=INCOMPLETE_TIMEOUT_S,
        help="seconds a PNG may stay the same size without its end chunk before it is reported and skipped",
    )
    p.add_argument("--sensor", type=Path, default=None, help="sensor profile (JSON/YAML) for a new session")
    args = p.parse_args(argv)
    if not args.watch.is_dir():
        print(f"error: {args.watch}: not a folder", file=sys.stderr)
        return 2
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)
    sensor = SensorConfig.load(args.sensor) if args.sensor else None
    from app.security import auth_headers, client_token

    # the access token (ECHOTRACK_TOKEN / ECHOTRACK_TOKEN_FILE) when the server requires one
    with httpx.Client(base_url=args.server, timeout=30.0, headers=auth_headers(client_token())) as client:
        ing = Ingester(
            args.watch, args.session, client, include_existing=args.existing, sensor=sensor,
            incomplete_timeout_s=args.incomplete_timeout,
        )
        try:
            sid = ing.ensure_session()
        except httpx.HTTPError as exc:
            print(f"error: cannot reach {args.server}: {exc}", file=sys.stderr)
            return 2
        print(f"streaming new PNGs from {args.watch} to session {sid} at {args.server}", flush=True)
        try:
            ing.run(Event(), args.poll)
        except KeyboardInterrupt:
            pass
        except SessionLost as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        try:
            rid = ing.finish()
        except httpx.HTTPError as exc:
            print(f"warning: could not end the live run of session {sid} ({exc}); the server "
                  "ends it on its next restart", file=sys.stderr)
        else:
            if rid is not None:
                print(f"stopped: live run {rid} of session {ing.session_id} ended", flush=True)
    return 0
