"""Who may use the server, and the guards around the data directory.

- Bind check: the server binds 127.0.0.1 by default. Serving on any other address needs an
  access token (``ECHOTRACK_TOKEN`` or the file named by ``ECHOTRACK_TOKEN_FILE`` /
  ``--token-file``); without one `check_bind` raises `InsecureBind` and the server does not
  start (``python -m app`` prints the message and exits with status 2).
- `SecurityMiddleware` (pure ASGI, so it sees HTTP *and* websocket requests, including the
  viser proxy at ``/viser``):
  * token: when one is configured every request must carry it, as ``Authorization: Bearer
    <token>``, ``?token=<token>`` or the ``echotrack_token`` cookie. A page opened once with
    ``?token=`` gets the cookie (HttpOnly, SameSite=Strict) and is redirected to the same URL
    without the token, so the browser's page, its fetches, the events websocket and the viser
    websocket all authenticate by cookie;
  * Host check (DNS rebinding): when bound to loopback, only loopback Host names (plus
    ``allowed_hosts``) are served;
  * Origin check (cross-site requests, websocket hijacking): websockets and state-changing
    requests (POST/PUT/PATCH/DELETE) whose ``Origin`` is another site are refused (403), unless
    that origin is listed in ``cors_origins``;
  * security headers on every HTTP response (nosniff, X-Frame-Options SAMEORIGIN,
    Referrer-Policy no-referrer, a Content-Security-Policy per kind of page).
- Storage guards: `require_free_space` refuses writes (507) when the data directory's file
  system has less than ``min_free_bytes`` free; `storage_error` turns the OS / SQLite errors of
  a full or read-only disk into 507 / 503 answers that name the data directory.

Nothing here reads the environment at import time; `install(app, settings)` wires it in.
"""

from __future__ import annotations

import errno
import hmac
import ipaddress
import json
import logging
import os
import sqlite3
import stat
from collections.abc import Awaitable, Callable, MutableMapping
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from app.settings import Settings

log = logging.getLogger(__name__)

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

TOKEN_COOKIE = "echotrack_token"
TOKEN_MIN_LENGTH = 16
LOOPBACK_NAMES = frozenset({"localhost", "localhost.localdomain", "ip6-localhost", "ip6-loopback"})
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})

# The viser client is one self-extracting HTML file: an inline script inflates a zstd WASM
# decoder (WebAssembly), then inserts the app as an inline module script; the app uses blob:
# workers, data:/blob: images and its websocket on the same origin.
VISER_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' 'wasm-unsafe-eval' blob:; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
    "media-src 'self' data: blob:; connect-src 'self' {ws} data: blob:; worker-src 'self' blob:; "
    "frame-ancestors 'self'; base-uri 'self'; object-src 'none'; form-action 'self'"
)
# Our own landing page (static/): no inline script; it iframes /viser on the same origin.
PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self' {ws}; frame-src 'self'; "
    "frame-ancestors 'self'; base-uri 'self'; object-src 'none'; form-action 'self'"
)
# /docs and /redoc: Swagger UI / ReDoc served from this origin (fastapi-offline, app/main.py);
# their pages start them with an inline script; ReDoc runs a blob: worker.
DOCS_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; "
    "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "font-src 'self' data:; worker-src 'self' blob:; "
    "frame-ancestors 'self'; base-uri 'self'; object-src 'none'"
)
# JSON, CSV and PNG answers are never rendered as pages.
API_CSP = "default-src 'none'; frame-ancestors 'self'"


class InsecureBind(RuntimeError):
    """The server would be reachable from the network without an access token."""


class TokenError(RuntimeError):
    """The configured access token is unusable (file missing, too short, ...)."""


class StorageError(OSError):
    """The data directory cannot take the write; ``status`` is 507 (full) or 503 (read-only)."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message

    def __str__(self) -> str:
        return self.message


# ---- bind address and token ----------------------------------------------------------------
def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and the usual loopback names (``localhost``)."""
    h = host.strip().strip("[]").lower()
    if h in LOOPBACK_NAMES or h.endswith(".localhost"):
        return True
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        return False


def load_token(settings: Settings) -> str | None:
    """The access token: the contents of ``token_file`` if set, else ``token``; None if neither.

    Raises `TokenError` for an unreadable file or a token shorter than 16 characters or with
    whitespace / control characters (it travels in headers, URLs and cookies).
    """
    raw: str | None = None
    if settings.token_file is not None:
        path = Path(settings.token_file)
        try:
            raw = path.read_text(encoding="utf-8").strip()
            mode = path.stat().st_mode
        except OSError as exc:
            raise TokenError(f"token file {path}: cannot be read ({exc.strerror})") from exc
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            log.warning("token file %s is readable by other users (chmod 600 it)", path)
        source = f"token file {path}"
    elif settings.token is not None:
        raw = settings.token.get_secret_value().strip()
        source = "ECHOTRACK_TOKEN"
    else:
        return None
    if len(raw) < TOKEN_MIN_LENGTH:
        raise TokenError(f"{source}: the token must be at least {TOKEN_MIN_LENGTH} characters")
    if any(c.isspace() or ord(c) < 33 or ord(c) > 126 for c in raw):
        raise TokenError(f"{source}: the token must be printable ASCII without spaces")
    return raw


def check_bind(settings: Settings) -> str | None:
    """Refuse a non-loopback bind without a token; returns the token (None on loopback without).

    Raises `InsecureBind` (or `TokenError`) with a message that says what to do.
    """
    token = load_token(settings)
    if token is None and not is_loopback(settings.host):
        raise InsecureBind(
            f"refusing to serve on {settings.host}: that address is reachable from the network and "
            "no access token is set. Set ECHOTRACK_TOKEN (at least 16 characters, e.g. "
            "ECHOTRACK_TOKEN=$(python -c 'import secrets; print(secrets.token_urlsafe(24))')) or "
            "ECHOTRACK_TOKEN_FILE / --token-file, or serve on 127.0.0.1 (the default)."
        )
    return token


def auth_headers(token: str | None) -> dict[str, str]:
    """``Authorization`` header for clients (ingest, soak) when a token is in use."""
    return {"Authorization": f"Bearer {token}"} if token else {}


def client_token() -> str | None:
    """The token a command-line client should send: ``ECHOTRACK_TOKEN`` or the file named by
    ``ECHOTRACK_TOKEN_FILE`` (None when neither is set)."""
    path = os.environ.get("ECHOTRACK_TOKEN_FILE")
    if path:
        try:
            return Path(path).read_text(encoding="utf-8").strip() or None
        except OSError:
            return None
    return os.environ.get("ECHOTRACK_TOKEN") or None


# ---- storage guards --------------------------------------------------------------------------
def require_free_space(settings: Settings, incoming: int = 0) -> None:
    """Raise `StorageError` (507) when the data dir's file system has less than
    ``min_free_bytes + incoming`` bytes free (checked with ``os.statvfs`` before a write)."""
    if settings.min_free_bytes <= 0:
        return
    try:
        st = os.statvfs(settings.data_dir)
    except OSError:
        return  # cannot tell; the write itself will report
    free = st.f_bavail * st.f_frsize
    if free < settings.min_free_bytes + incoming:
        raise StorageError(
            507,
            f"data dir {settings.data_dir}: only {free // (1024 * 1024)} MiB free, below "
            f"min_free_bytes={settings.min_free_bytes}; nothing was stored (free some space)",
        )


def data_dir_problem(settings: Settings) -> str | None:
    """Why the data dir cannot be used (missing and not creatable, read-only, not a folder),
    or None. Checked by ``python -m app`` before it starts serving."""
    d = Path(settings.data_dir)
    try:
        d.mkdir(parents=True, exist_ok=True)
        probe = d / f".echotrack-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        return f"data dir {d} is not usable: {exc.strerror or exc} (choose another with --data-dir)"
    return None


FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
READONLY_ERRNOS = frozenset({errno.EROFS, errno.EACCES, errno.EPERM})


def storage_error(exc: BaseException, data_dir: Path) -> StorageError | None:
    """The 507 / 503 `StorageError` for an OS or SQLite error of a full or read-only data dir,
    else None (a genuine bug: let it be a 500)."""
    if isinstance(exc, StorageError):
        return exc
    if isinstance(exc, OSError) and exc.errno is not None:
        where = exc.filename or data_dir
        if exc.errno in FULL_ERRNOS:
            return StorageError(
                507, f"data dir {data_dir}: disk full writing {where} ({exc.strerror}); not stored"
            )
        if exc.errno in READONLY_ERRNOS:
            return StorageError(
                503, f"data dir {data_dir}: not writable ({exc.strerror}: {where}); not stored"
            )
        return None
    if isinstance(exc, sqlite3.OperationalError | sqlite3.DatabaseError):
        msg = str(exc).lower()
        if "full" in msg:
            return StorageError(507, f"data dir {data_dir}: database disk full ({exc}); not stored")
        if "readonly" in msg or "read-only" in msg or "disk i/o" in msg or "unable to open" in msg:
            return StorageError(503, f"data dir {data_dir}: database not writable ({exc}); not stored")
    return None


# ---- middleware ------------------------------------------------------------------------------
def _headers(scope: Scope) -> dict[str, str]:
    out: dict[str, str] = {}
    for k, v in scope.get("headers") or []:
        key = k.decode("latin-1").lower()
        val = v.decode("latin-1")
        out[key] = f"{out[key]}; {val}" if key == "cookie" and key in out else val
    return out


def _cookies(header: str) -> dict[str, str]:
    out = {}
    for part in header.split(";"):
        if "=" in part:
            k, v = part.split("=", 1)
            out[k.strip()] = v.strip()
    return out


def _host_name(host: str) -> str:
    """``example.org:8000`` / ``[::1]:8000`` -> ``example.org`` / ``::1``."""
    h = host.strip().lower()
    if h.startswith("["):
        return h[1:].split("]", 1)[0]
    return h.rsplit(":", 1)[0] if h.count(":") == 1 else h


class SecurityMiddleware:
    """Token, Host and Origin checks and security headers for HTTP and websocket requests."""

    def __init__(self, app: ASGIApp, settings: Settings, token: str | None):
        self.app = app
        self.settings = settings
        self.token = token
        self.check_host = is_loopback(settings.host)
        self.allowed_hosts = {h.lower() for h in settings.allowed_hosts}
        self.cors_origins = {o.rstrip("/").lower() for o in settings.cors_origins}

    # -- checks --
    def _host_ok(self, scope: Scope, host: str) -> bool:
        if not self.check_host:
            return True
        client = scope.get("client")
        if client is None or client[0] == "testclient":  # in-process ASGI caller, no socket
            return True
        name = _host_name(host)
        return is_loopback(name) or name in self.allowed_hosts

    def _origin_ok(self, origin: str | None, host: str) -> bool:
        if origin is None:
            return True  # not a browser cross-site request (browsers always send Origin there)
        o = origin.rstrip("/").lower()
        if o in self.cors_origins:
            return True
        parts = urlsplit(o)
        return parts.scheme in ("http", "https") and parts.netloc == host.strip().lower()

    def _presented(self, scope: Scope, headers: dict[str, str]) -> tuple[str | None, str]:
        auth = headers.get("authorization", "")
        if auth[:7].lower() == "bearer ":
            return auth[7:].strip(), "header"
        for k, v in parse_qsl(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True):
            if k == "token":
                return v, "query"
        cookie = _cookies(headers.get("cookie", "")).get(TOKEN_COOKIE)
        if cookie is not None:
            return cookie, "cookie"
        return None, ""

    def _token_ok(self, given: str | None) -> bool:
        assert self.token is not None
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    # -- ASGI --
    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        host = headers.get("host", "")
        method = scope.get("method", "GET") if kind == "http" else "GET"
        if not self._host_ok(scope, host):
            await self._deny(
                scope, receive, send, 403,
                f"Host {host!r} is not served: this server is bound to loopback; open it as "
                "http://127.0.0.1:<port>/ or add the name to ECHOTRACK_ALLOWED_HOSTS",
            )
            return
        origin = headers.get("origin")
        if (kind == "websocket" or method not in SAFE_METHODS) and not self._origin_ok(origin, host):
            await self._deny(
                scope, receive, send, 403,
                f"cross-origin request from {origin!r} refused (CORS is off; see ECHOTRACK_CORS_ORIGINS)",
            )
            return
        set_cookie = False
        if self.token is not None and not (method == "OPTIONS" and self.cors_origins):
            given, where = self._presented(scope, headers)
            if not self._token_ok(given):
                what = "missing" if given is None else "wrong"
                await self._deny(
                    scope, receive, send, 401,
                    f"access token {what}: send 'Authorization: Bearer <token>', or open the page "
                    "once with ?token=<token> (the browser then keeps it in a cookie)",
                )
                return
            if where == "query" and kind == "http":
                set_cookie = True
                path = scope.get("path", "/")
                if method == "GET" and not path.startswith("/api/") and "text/html" in headers.get("accept", ""):
                    await self._redirect_without_token(scope, send)
                    return
        if kind == "websocket":
            await self.app(scope, receive, send)
            return
        extra = self._security_headers(scope, host)
        if set_cookie:
            extra.append((b"set-cookie", self._cookie_header(scope)))

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                present = {k.lower() for k, _ in message.get("headers", [])}
                message["headers"] = list(message.get("headers", [])) + [
                    (k, v) for k, v in extra if k == b"set-cookie" or k not in present
                ]
            await send(message)

        await self.app(scope, receive, send_with_headers)

    def _cookie_header(self, scope: Scope) -> bytes:
        assert self.token is not None
        secure = "; Secure" if scope.get("scheme") == "https" else ""
        return f"{TOKEN_COOKIE}={self.token}; Path=/; HttpOnly; SameSite=Strict{secure}".encode()

    def _security_headers(self, scope: Scope, host: str) -> list[tuple[bytes, bytes]]:
        path = scope.get("path", "/")
        scheme = "wss" if scope.get("scheme") == "https" else "ws"
        ws = f"{scheme}://{host}" if host and all(c not in host for c in " ;'\"") else ""
        if path.startswith("/viser"):
            csp = VISER_CSP.format(ws=ws)
        elif path.startswith(("/docs", "/redoc")):
            csp = DOCS_CSP
        elif path.startswith("/api/") or path == "/openapi.json":
            csp = API_CSP
        else:
            csp = PAGE_CSP.format(ws=ws)
        return [
            (b"x-content-type-options", b"nosniff"),
            (b"x-frame-options", b"SAMEORIGIN"),
            (b"referrer-policy", b"no-referrer"),
            (b"cross-origin-opener-policy", b"same-origin"),
            (b"cross-origin-resource-policy", b"same-origin"),
            (b"content-security-policy", " ".join(csp.split()).encode()),
        ]

    async def _redirect_without_token(self, scope: Scope, send: Send) -> None:
        query = [(k, v) for k, v in parse_qsl(scope.get("query_string", b"").decode("latin-1"), keep_blank_values=True) if k != "token"]
        location = scope.get("path", "/") + (f"?{urlencode(query)}" if query else "")
        headers = [
            (b"location", location.encode("latin-1", errors="replace")),
            (b"set-cookie", self._cookie_header(scope)),
            (b"cache-control", b"no-store"),
            (b"content-length", b"0"),
            *self._security_headers(scope, ""),
        ]
        await send({"type": "http.response.start", "status": 303, "headers": headers})
        await send({"type": "http.response.body", "body": b""})

    async def _deny(self, scope: Scope, receive: Receive, send: Send, status: int, detail: str) -> None:
        if scope["type"] == "websocket":
            # Refuse the handshake: uvicorn answers it with HTTP 403; the close code says why.
            await receive()  # websocket.connect
            await send({"type": "websocket.close", "code": 4000 + status, "reason": detail[:120]})
            return
        body = json.dumps({"detail": detail}).encode()
        headers = [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()),
            (b"cache-control", b"no-store"),
            *self._security_headers(scope, ""),
        ]
        if status == 401:
            headers.append((b"www-authenticate", b'Bearer realm="echotrack"'))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": body})


# ---- wiring ----------------------------------------------------------------------------------
def install(app: Any, settings: Settings) -> str | None:
    """Check the bind address (raises `InsecureBind`), add CORS (only when ``cors_origins``),
    the security middleware and the storage error handlers to a FastAPI app; returns the token."""
    from fastapi import Request
    from fastapi.responses import JSONResponse

    token = check_bind(settings)
    if settings.cors_origins:
        from starlette.middleware.cors import CORSMiddleware

        app.add_middleware(
            CORSMiddleware, allow_origins=list(settings.cors_origins), allow_methods=["*"],
            allow_headers=["Authorization", "Content-Type", "X-Frame-Name"], allow_credentials=False,
        )
    app.add_middleware(SecurityMiddleware, settings=settings, token=token)

    async def on_storage_error(_: Request, exc: Exception) -> JSONResponse:
        err = storage_error(exc, settings.data_dir)
        if err is None:
            raise exc
        log.error("%s", err)
        return JSONResponse({"detail": str(err)}, status_code=err.status)

    for cls in (OSError, sqlite3.OperationalError, sqlite3.DatabaseError):
        app.add_exception_handler(cls, on_storage_error)
    app.state.access_token_required = token is not None
    return token
