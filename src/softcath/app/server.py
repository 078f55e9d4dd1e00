"""The teleoperation web server: FastAPI, a WebSocket, the page, and its guards.

:func:`create_app` serves one session (live, :class:`~softcath.app.session.TeleopSession`,
or a replay, :class:`~softcath.app.replay.ReplaySession`):

- ``GET /`` the page; ``/static/*`` its scripts and styles (all served here,
  nothing from outside);
- ``GET /api/state``, ``/api/config``, ``/api/workspace``, ``/api/stats``;
- ``POST /api/stick {"x", "y"}`` (-512..512, paper section 5.2),
  ``/api/target {"x_mm", "y_mm"}``, ``/api/estop``, ``/api/reset``,
  ``/api/heartbeat``, and in a replay ``/api/replay {"action", ...}``;
- with the closed loop (``softcath teleop --closed-loop``): ``POST
  /api/closed-loop {"on"}``, ``POST /api/camera/target {"u_px", "v_px"}`` (a
  click on the camera image) and ``GET /api/camera.jpg`` (the newest image);
- ``/ws``: the state streamed at ``stream_hz``; it takes the same commands as
  JSON messages ``{"type": "stick", "x": .., "y": ..}`` and so on.

Invalid commands get HTTP 422 (on the WebSocket an ``error`` message with
``status: 422``) with the reason, and change nothing.

Guards, outermost first: the host check (bound to loopback, only requests
addressed to ``127.0.0.1``/``localhost`` are served, which defeats DNS
rebinding); the token (when set, every request and WebSocket must carry it,
else 401); the origin check (a browser page of another site may not command
the device: a POST or WebSocket whose ``Origin`` differs from the server,
or is ``null`` as from a sandboxed frame or a file, gets 403); the body
limit (a body over :data:`MAX_BODY_BYTES` gets 413 before it is read); the
command rate limit per client (:data:`COMMAND_RATE_HZ`; HTTP over it gets
429, on the WebSocket the newest stick, target or heartbeat waits for its
turn; an E-stop is never limited).
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import math
import secrets
import socket
import threading
import time
from http.cookies import SimpleCookie
from importlib import resources
from typing import Annotated, Any, Literal
from urllib.parse import parse_qs, quote, unquote, urlsplit

from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.middleware.trustedhost import TrustedHostMiddleware

from ..errors import BackendError, CommandRefused, InputError
from ..units import MS
from .session import Session

__all__ = ["create_app", "Broadcaster", "StickCommand", "TargetCommand", "ReplayCommand",
           "is_loopback", "bind_socket", "ServerThread", "serve", "TOKEN_COOKIE",
           "DEFAULT_STREAM_HZ", "MAX_BODY_BYTES", "MAX_WS_MESSAGE_BYTES", "COMMAND_RATE_HZ",
           "COMMAND_BURST", "ECHO_CHARS", "MAX_WS_CLIENTS"]

#: Frames a second streamed to each page; the page draws at its own rate (>= 30 fps).
DEFAULT_STREAM_HZ = 60.0

#: Cookie that carries the token after the page was opened with ``?token=``.
TOKEN_COOKIE = "softcath_token"

#: The largest request body taken, bytes (a command is under 100); larger gets 413 unread.
MAX_BODY_BYTES = 4096
#: The largest WebSocket message taken, bytes (larger closes the connection, code 1009);
#: anything up to it is parsed (nesting depth bounded by the parser) and answered.
MAX_WS_MESSAGE_BYTES = 256 * 1024
#: Commands a second each client may send (sustained), and the burst it may send at once.
#: More than the loop's 200 Hz cannot reach the device anyway; an E-stop is never limited.
COMMAND_RATE_HZ = 250.0
COMMAND_BURST = 50
#: The most characters of a refused value that an error message repeats.
ECHO_CHARS = 40
#: WebSocket connections served at once (pages, tabs, monitors); more are closed (1013).
MAX_WS_CLIENTS = 32

_STICK = Annotated[int, Field(strict=True, ge=-512, le=512,
                              description="stick units, -512..512 (paper, section 5.2)")]
_FINITE = Annotated[float, Field(strict=True, allow_inf_nan=False)]

# The page's own script is the only thing it may run, and it may talk only to this server.
_CSP = ("default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'none'")


class StickCommand(BaseModel):
    """``POST /api/stick``: thumb-stick position; ``t_ms`` the client's event time (ms, epoch)."""

    model_config = ConfigDict(extra="forbid")
    x: _STICK
    y: _STICK
    t_ms: Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0)] | None = None


class TargetCommand(BaseModel):
    """``POST /api/target``: tip target in the front view, mm."""

    model_config = ConfigDict(extra="forbid")
    x_mm: _FINITE
    y_mm: _FINITE


class ReplayCommand(BaseModel):
    """``POST /api/replay``: play, pause, seek to ``time_s`` or set ``speed``."""

    model_config = ConfigDict(extra="forbid")
    action: Literal["play", "pause", "seek", "speed"]
    time_s: Annotated[float, Field(strict=True, allow_inf_nan=False)] | None = None
    speed: Annotated[float, Field(strict=True, allow_inf_nan=False)] | None = None


class ClosedLoopCommand(BaseModel):
    """``POST /api/closed-loop``: close (true) or open (false) the loop on the camera."""

    model_config = ConfigDict(extra="forbid")
    on: Annotated[bool, Field(strict=True)]


class CameraTargetCommand(BaseModel):
    """``POST /api/camera/target``: a click on the camera image, pixels (u right, v down)."""

    model_config = ConfigDict(extra="forbid")
    u_px: _FINITE
    v_px: _FINITE


class _Empty(BaseModel):
    model_config = ConfigDict(extra="forbid")


_WS_COMMANDS: dict[str, type[BaseModel]] = {
    "stick": StickCommand, "target": TargetCommand, "replay": ReplayCommand,
    "estop": _Empty, "reset": _Empty, "heartbeat": _Empty,
    "closed_loop": ClosedLoopCommand, "camera_target": CameraTargetCommand,
}


def _short(text: str, n: int = ECHO_CHARS) -> str:
    """At most ``n`` characters of ``text``, ASCII (a lone surrogate cannot break a reply)."""
    text = text if len(text) <= n else text[:n] + f"... ({len(text)} characters)"
    return text.encode("ascii", "backslashreplace").decode("ascii")


def _reason(errors: list[dict[str, Any]]) -> str:
    """Pydantic's errors as one readable line: ``x: Input should be ... (got 600)``.

    A refused value is repeated only as a short prefix (a 10 MB string in is
    not 20 MB out).
    """
    parts = []
    for e in errors[:5]:
        loc = _short(".".join(str(p) for p in e.get("loc", ()) if p != "body") or "body")
        got = e.get("input")
        shown = "" if isinstance(got, (dict, list)) or got is None else \
            f" (got {_short(repr(got))})"
        parts.append(f"{loc}: {_short(str(e.get('msg', 'invalid')), 200)}{shown}")
    if len(errors) > 5:
        parts.append(f"and {len(errors) - 5} more")
    return "; ".join(parts)


def _jsonable_errors(errors: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for e in errors[:5]:
        item = {"loc": [_short(str(p)) for p in e.get("loc", ())][:8],
                "msg": _short(str(e.get("msg", "")), 200), "type": str(e.get("type", ""))}
        inp = e.get("input")
        if isinstance(inp, float) and not math.isfinite(inp):
            item["input"] = repr(inp)  # JSON has no NaN or infinity
        elif isinstance(inp, str):
            item["input"] = _short(inp)
        elif isinstance(inp, (int, float, bool)) or inp is None:
            item["input"] = inp if not isinstance(inp, int) or abs(inp) < 10**15 else _short(
                repr(inp))
        out.append(item)
    return out


# ---------------------------------------------------------------------- commands

def apply_command(session: Session, kind: str, body: Any) -> None:
    """Run one validated command on the session (raises InputError or CommandRefused)."""
    if kind == "stick":
        session.stick(body.x, body.y, body.t_ms)
    elif kind == "target":
        session.target(body.x_mm, body.y_mm)
    elif kind == "estop":
        session.estop()
    elif kind == "reset":
        session.reset()
    elif kind == "heartbeat":
        session.heartbeat()
    elif kind == "replay":
        session.replay_control(body.action, time_s=body.time_s, speed=body.speed)
    elif kind == "closed_loop":
        session.closed_loop(body.on)
    elif kind == "camera_target":
        session.camera_target(body.u_px, body.v_px)
    else:  # pragma: no cover - callers only pass known kinds
        raise InputError(f"unknown command {kind!r}")


def _ok(session: Session) -> dict[str, Any]:
    return {"ok": True, "state": session.state()}


# ---------------------------------------------------------------------- streaming

class _Client:
    """One WebSocket's latest-frame slot: a slow client skips frames, never queues them."""

    def __init__(self, ws: WebSocket) -> None:
        self.ws = ws
        self.pending: str | None = None
        self.ready = asyncio.Event()
        self.sent = 0
        self.dropped = 0
        self.connected_mono = time.monotonic()

    def offer(self, text: str) -> None:
        if self.pending is not None:
            self.dropped += 1
        self.pending = text
        self.ready.set()


class Broadcaster:
    """Sends the session's state to every WebSocket client ``hz`` times a second.

    Each tick serializes the state once and offers it to each client's slot;
    a client whose previous frame is still unsent has that frame replaced
    (counted in ``dropped``), so memory does not grow with slow clients.
    """

    def __init__(self, session: Session, hz: float = DEFAULT_STREAM_HZ) -> None:
        if not (isinstance(hz, (int, float)) and 1.0 <= hz <= 500.0):
            raise InputError(f"stream rate = {hz} Hz is out of range; allowed [1, 500] Hz")
        self.session = session
        self.hz = float(hz)
        self.clients: set[_Client] = set()
        self.frames = 0
        self.total_dropped = 0
        self.total_sent = 0
        self.connections = 0
        self._task: asyncio.Task | None = None

    def start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for c in list(self.clients):
            with contextlib.suppress(Exception):
                await c.ws.close(code=1001)

    async def _run(self) -> None:
        period = 1.0 / self.hz
        next_t = time.monotonic()
        while True:
            next_t += period
            if self.clients:
                self.frames += 1
                state = self.session.state()
                state["type"] = "state"
                state["frame"] = self.frames
                state["server_ms"] = round(time.time() / MS, 3)
                text = json.dumps(state, allow_nan=False, separators=(",", ":"))
                for c in list(self.clients):
                    c.offer(text)
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind (machine busy): skip, don't burst
                next_t = time.monotonic()
                delay = 0.0
            await asyncio.sleep(max(0.0, delay))

    async def sender(self, client: _Client) -> None:
        while True:
            await client.ready.wait()
            client.ready.clear()
            text, client.pending = client.pending, None
            if text is None:
                continue
            await client.ws.send_text(text)
            client.sent += 1
            self.total_sent += 1

    def add(self, client: _Client) -> None:
        self.clients.add(client)
        self.connections += 1

    def remove(self, client: _Client) -> None:
        self.clients.discard(client)
        self.total_dropped += client.dropped

    def stats(self) -> dict[str, Any]:
        return {
            "stream_hz": self.hz, "frames": self.frames, "clients": len(self.clients),
            "connections": self.connections, "sent": self.total_sent,
            "dropped": self.total_dropped + sum(c.dropped for c in self.clients),
            "per_client": [{"sent": c.sent, "dropped": c.dropped,
                            "connected_s": round(time.monotonic() - c.connected_mono, 3)}
                           for c in self.clients],
        }


# ---------------------------------------------------------------------- guards

def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _headers(scope) -> dict[str, str]:
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}


def _supplied_token(scope, headers: dict[str, str]) -> tuple[str | None, bool]:
    """The token a request carries, and whether it came in the query string."""
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip(), False
    if "x-softcath-token" in headers:
        return headers["x-softcath-token"], False
    query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
    if "token" in query:
        return query["token"][0], True
    if "cookie" in headers:
        cookie = SimpleCookie()
        with contextlib.suppress(Exception):
            cookie.load(headers["cookie"])
        if TOKEN_COOKIE in cookie:
            return unquote(cookie[TOKEN_COOKIE].value), False
    return None, False


def _foreign_origin(headers: dict[str, str]) -> str | None:
    """The ``Origin`` of a request from another site (None: same site or no browser).

    ``null`` is foreign: a browser sends it from a sandboxed frame, a ``data:``
    or ``file:`` page, or after a cross-site redirect — never from this page.
    """
    origin = headers.get("origin")
    if origin is None:
        return None  # not a browser (curl, a script): the token and host checks apply
    if origin.strip().lower() == "null":
        return origin
    try:
        netloc = urlsplit(origin).netloc.lower()
    except ValueError:
        return origin
    return None if netloc and netloc == headers.get("host", "").lower() else origin


class _Guard:
    """Token and origin checks for HTTP and WebSocket alike (pure ASGI)."""

    def __init__(self, app, token: str | None) -> None:
        self.app = app
        self.token = token

    async def _deny(self, scope, receive, send, status: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"),
                   (b"content-length", str(len(body)).encode())]
        if status == 401:
            headers.append((b"www-authenticate", b'Bearer realm="softcath"'))
        if scope["type"] == "http":
            await send({"type": "http.response.start", "status": status, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return
        await receive()  # websocket.connect
        if "websocket.http.response" in scope.get("extensions", {}):
            await send({"type": "websocket.http.response.start", "status": status,
                        "headers": headers})
            await send({"type": "websocket.http.response.body", "body": body})
        else:  # a server without the denial extension: refuse the handshake
            await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = _headers(scope)
        from_query = False
        if self.token is not None:
            supplied, from_query = _supplied_token(scope, headers)
            if supplied is None or not secrets.compare_digest(supplied.encode(),
                                                              self.token.encode()):
                return await self._deny(scope, receive, send, 401,
                                        "missing or wrong token: open the page with "
                                        "?token=TOKEN or send 'Authorization: Bearer TOKEN'")
        unsafe = scope["type"] == "websocket" or scope.get("method") not in ("GET", "HEAD",
                                                                             "OPTIONS")
        foreign = _foreign_origin(headers) if unsafe else None
        if foreign is not None:
            return await self._deny(scope, receive, send, 403, "commands from another site "
                                    f"(Origin: {_short(foreign, 80)}) are refused")
        if from_query and scope["type"] == "http":
            # URL-encoded: a token with ; , or spaces would otherwise end the cookie early.
            cookie = (f"{TOKEN_COOKIE}={quote(self.token, safe='')}; Path=/; HttpOnly; "
                      "SameSite=Strict").encode()

            async def send_with_cookie(message):
                if message["type"] == "http.response.start":
                    message = dict(message)
                    message["headers"] = [*message.get("headers", []), (b"set-cookie", cookie)]
                await send(message)

            return await self.app(scope, receive, send_with_cookie)
        return await self.app(scope, receive, send)


async def _refuse_http(send, status: int, detail: str,
                       extra: list[tuple[bytes, bytes]] = (), close: bool = True) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"),
               (b"content-length", str(len(body)).encode()), *extra]
    if close:  # the body was not read: the connection cannot carry another request
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


async def _drain(receive, limit: int) -> bool:
    """Read and drop a request body of at most ``limit`` bytes; False if it is larger."""
    size, more = 0, True
    while more:
        message = await receive()
        if message["type"] != "http.request":
            return False
        size += len(message.get("body", b""))
        more = message.get("more_body", False)
        if size > limit:
            return False
    return True


class _BodyLimit:
    """413 for a request body over ``limit`` bytes, before any of it is parsed.

    A declared ``Content-Length`` over the limit is refused unread; a body
    without one (chunked) is read only up to the limit, then refused, and a
    body within it is handed on as it came.
    """

    def __init__(self, app, limit: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.limit = limit

    def _too_large(self, send):
        return _refuse_http(send, 413, f"request body over {self.limit} bytes is refused "
                                       "(a command is a few dozen bytes)")

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = _headers(scope).get("content-length")
        if length is not None:
            if not length.isdigit() or int(length) > self.limit:
                return await self._too_large(send)
            return await self.app(scope, receive, send)
        if scope.get("method") in ("GET", "HEAD", "OPTIONS"):
            return await self.app(scope, receive, send)
        chunks, size, more = [], 0, True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            more = message.get("more_body", False)
            if size > self.limit:
                return await self._too_large(send)
        whole = {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        handed = False

        async def replay():
            nonlocal handed
            if not handed:
                handed = True
                return whole
            return await receive()

        return await self.app(scope, replay, send)


class _Bucket:
    """A token bucket: ``rate`` a second sustained, ``burst`` at once."""

    def __init__(self, rate: float = COMMAND_RATE_HZ, burst: int = COMMAND_BURST) -> None:
        self.rate, self.burst = float(rate), float(burst)
        self.level = self.burst
        self.t = time.monotonic()
        self.refused = 0

    def _fill(self) -> None:
        now = time.monotonic()
        self.level = min(self.burst, self.level + (now - self.t) * self.rate)
        self.t = now

    def take(self) -> bool:
        self._fill()
        if self.level >= 1.0:
            self.level -= 1.0
            return True
        self.refused += 1
        return False

    def wait_s(self) -> float:
        """How long until one command is allowed again, s."""
        self._fill()
        return max(0.0, (1.0 - self.level) / self.rate)


#: Commands that are rate-limited over HTTP (the E-stop never is).
_LIMITED_PATHS = {"/api/stick", "/api/target", "/api/heartbeat", "/api/reset", "/api/replay",
                  "/api/closed-loop", "/api/camera/target"}


class _RateLimit:
    """At most :data:`COMMAND_RATE_HZ` commands a second from each client address (HTTP).

    Over it: 429 with ``Retry-After``, answered before the body is read. The
    WebSocket keeps a bucket per connection (``ws_endpoint``).
    """

    def __init__(self, app, rate: float = COMMAND_RATE_HZ, burst: int = COMMAND_BURST) -> None:
        self.app = app
        self.rate, self.burst = rate, burst
        self.buckets: dict[str, _Bucket] = {}
        self.refused = 0

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http" or scope.get("method") != "POST" or \
                scope.get("path") not in _LIMITED_PATHS:
            return await self.app(scope, receive, send)
        client = (scope.get("client") or ("?", 0))[0]
        bucket = self.buckets.get(client)
        if bucket is None:
            if len(self.buckets) > 1024:  # forget idle clients; the map cannot grow unbounded
                self.buckets = {k: b for k, b in self.buckets.items() if b.wait_s() > 0}
            bucket = self.buckets[client] = _Bucket(self.rate, self.burst)
        if not bucket.take():
            self.refused += 1
            # A small body is read and dropped, so the client's connection stays usable.
            length = _headers(scope).get("content-length", "")
            small = length.isdigit() and int(length) <= MAX_BODY_BYTES
            kept = small and await _drain(receive, MAX_BODY_BYTES)
            return await _refuse_http(
                send, 429, f"more than {self.rate:g} commands a second from {client} "
                           "(POST /api/estop is never limited)",
                [(b"retry-after", b"1")], close=not kept)
        return await self.app(scope, receive, send)


# ---------------------------------------------------------------------- the app

def create_app(session: Session, *, token: str | None = None,
               allowed_hosts: list[str] | None = None,
               stream_hz: float = DEFAULT_STREAM_HZ) -> FastAPI:
    """The FastAPI app serving ``session`` (started and stopped with the app's lifespan).

    ``token``: when given, required on every request and WebSocket.
    ``allowed_hosts``: host names the server answers to (None: any, for tests).
    """
    if token is not None and (not isinstance(token, str) or len(token) < 8):
        raise InputError("--token must be at least 8 characters")
    broadcaster = Broadcaster(session, stream_hz)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        await asyncio.to_thread(session.start)
        broadcaster.start()
        try:
            yield
        finally:
            await broadcaster.stop()
            await asyncio.to_thread(session.stop)

    # No Swagger page: it loads its scripts from a CDN, which the page's own policy (and
    # an offline bench) refuses. The schema is served; any OpenAPI viewer reads it.
    app = FastAPI(title="softcath teleoperation", lifespan=lifespan, docs_url=None,
                  redoc_url=None, openapi_url="/api/openapi.json")
    app.state.session = session
    app.state.broadcaster = broadcaster
    static = resources.files("softcath.app").joinpath("static")

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError):
        errors = list(exc.errors())
        return JSONResponse(status_code=422, content={"detail": _reason(errors),
                                                      "errors": _jsonable_errors(errors)})

    @app.exception_handler(InputError)
    async def _input(request: Request, exc: InputError):
        return JSONResponse(status_code=422, content={"detail": _short(str(exc), 300)})

    @app.exception_handler(CommandRefused)
    async def _refused(request: Request, exc: CommandRefused):
        return JSONResponse(status_code=409, content={"detail": str(exc)})

    @app.exception_handler(BackendError)
    async def _backend(request: Request, exc: BackendError):
        # The back-end or the control process failed: said plainly, not as a crash.
        return JSONResponse(status_code=503, content={"detail": _short(str(exc), 300)})

    @app.middleware("http")
    async def _security_headers(request: Request, call_next):
        response: Response = await call_next(request)
        response.headers.setdefault("Content-Security-Policy", _CSP)
        response.headers.setdefault("X-Content-Type-Options", "nosniff")
        response.headers.setdefault("Referrer-Policy", "no-referrer")
        response.headers.setdefault("Cache-Control", "no-cache")
        return response

    @app.get("/", include_in_schema=False)
    async def index():
        return FileResponse(str(static.joinpath("index.html")), media_type="text/html")

    @app.get("/favicon.ico", include_in_schema=False)
    async def favicon():
        return FileResponse(str(static.joinpath("favicon.svg")), media_type="image/svg+xml")

    app.mount("/static", StaticFiles(directory=str(static)), name="static")

    @app.get("/api/state")
    async def get_state() -> dict[str, Any]:
        """The latest loop step: target, reached point, set-points, measured pressures, tip."""
        return session.state()

    @app.get("/api/config")
    async def get_config() -> dict[str, Any]:
        """Mode, back-end, design summary (mm, kPa, deg), rates and safety settings."""
        return session.config()

    @app.get("/api/workspace")
    async def get_workspace():
        """The projected workspace hexagon of the paper's Fig. 21, in mm."""
        ws = await asyncio.to_thread(session.workspace)
        if ws is None:
            return JSONResponse(status_code=404,
                                content={"detail": "no workspace hexagon for this session"})
        return ws

    @app.get("/api/stats")
    async def get_stats() -> dict[str, Any]:
        """Loop, latency, recording and streaming counters."""
        return {"session": session.stats(), "stream": broadcaster.stats()}

    @app.post("/api/stick")
    async def post_stick(cmd: StickCommand) -> dict[str, Any]:
        """Move the thumb-stick: x, y in -512..512 (section 5.2)."""
        apply_command(session, "stick", cmd)
        return _ok(session)

    @app.post("/api/target")
    async def post_target(cmd: TargetCommand) -> dict[str, Any]:
        """Ask for a tip target (mm); outside the hexagon it is moved onto it (Fig. 25)."""
        apply_command(session, "target", cmd)
        return _ok(session)

    # E-stop and reset may wait for the device (or the control process): plain functions,
    # which FastAPI runs in its thread pool, so the event loop keeps serving meanwhile.
    @app.post("/api/estop")
    def post_estop() -> dict[str, Any]:
        """Vent every muscle; set-points stay zero until reset."""
        apply_command(session, "estop", None)
        return _ok(session)

    @app.post("/api/reset")
    def post_reset() -> dict[str, Any]:
        """Clear the E-stop (or a vent on silence); the stick returns to centre."""
        apply_command(session, "reset", None)
        return _ok(session)

    @app.post("/api/heartbeat")
    async def post_heartbeat() -> dict[str, bool]:
        """Keep the session from venting on silence, without moving anything."""
        apply_command(session, "heartbeat", None)
        return {"ok": True}

    @app.post("/api/replay")
    async def post_replay(cmd: ReplayCommand) -> dict[str, Any]:
        """Replay controls: play, pause, seek (time_s from the start), speed."""
        apply_command(session, "replay", cmd)
        return _ok(session)

    # These wait for the control process's answer (a refusal must reach the page).
    @app.post("/api/closed-loop")
    def post_closed_loop(cmd: ClosedLoopCommand) -> dict[str, Any]:
        """Close or open the loop on the endoscope camera (409 without a camera)."""
        apply_command(session, "closed_loop", cmd)
        return _ok(session)

    @app.post("/api/camera/target")
    def post_camera_target(cmd: CameraTargetCommand) -> dict[str, Any]:
        """A target where the camera image was clicked: the point seen there (pixels, u
        right and v down, of ``image_size_px``) at the model's tip height."""
        apply_command(session, "camera_target", cmd)
        return _ok(session)

    @app.get("/api/camera.jpg")
    async def get_camera_image():
        """The endoscope camera's newest image (JPEG); what is drawn on it in the
        ``X-Softcath-Camera`` header (JSON: frame, marker_px, target_px, ...)."""
        image = session.camera_image()
        if image is None:
            return JSONResponse(status_code=404, content={
                "detail": "no camera image in this session (softcath teleop --closed-loop "
                          "has one)"})
        _, jpeg, meta = image
        return Response(content=jpeg, media_type="image/jpeg",
                        headers={"X-Softcath-Camera": json.dumps(meta, allow_nan=False),
                                 "Cache-Control": "no-store"})

    @app.websocket("/ws")
    async def ws_endpoint(ws: WebSocket) -> None:
        await ws.accept()
        if len(broadcaster.clients) >= MAX_WS_CLIENTS:
            # Each client costs a frame 60 times a second: a bound, so that a runaway
            # script opening connections cannot slow the pages that matter.
            await ws.close(code=1013, reason=f"more than {MAX_WS_CLIENTS} connections")
            return
        client = _Client(ws)
        commands = _WsCommands(session, ws)
        sender: asyncio.Task | None = None
        try:
            workspace = await asyncio.to_thread(session.workspace)
            await ws.send_text(json.dumps({"type": "hello", "config": session.config(),
                                           "workspace": workspace}, allow_nan=False))
            broadcaster.add(client)
            sender = asyncio.get_running_loop().create_task(broadcaster.sender(client))
            while True:
                message = await ws.receive()
                if message["type"] == "websocket.disconnect":
                    break
                await commands.handle(message)
        except WebSocketDisconnect:
            pass  # the page went away; the silence rule takes care of the device
        except RuntimeError as exc:
            # Starlette raises RuntimeError on a send after the peer closed; nothing to do.
            if "close" not in str(exc).lower() and "disconnect" not in str(exc).lower():
                raise
        finally:
            commands.close()
            broadcaster.remove(client)
            if sender is not None:
                sender.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await sender

    app.add_middleware(_BodyLimit)
    app.add_middleware(_RateLimit)
    app.add_middleware(_Guard, token=token)
    if allowed_hosts is not None:
        app.add_middleware(TrustedHostMiddleware, allowed_hosts=allowed_hosts)
    return app


def _error(status: int, detail: str, **extra: Any) -> dict[str, Any]:
    return {"type": "error", "status": status, **extra, "detail": detail}


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


#: Commands a WebSocket client may send faster than the rate limit: the newest waits its turn.
_COALESCED = ("stick", "target", "heartbeat")
#: Commands that wait for the control process's answer (run off the event loop).
_ANSWERED = ("closed_loop", "camera_target")


def _parse_ws_message(text: str) -> tuple[str, Any, BaseModel | dict[str, Any]] | dict[str, Any]:
    """``(kind, id, checked body)`` of one WebSocket message, or the error reply.

    Strict JSON (no NaN or Infinity), bounded nesting, and a short echo of
    anything refused.
    """
    try:
        msg = json.loads(text, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        why = str(exc) if isinstance(exc, ValueError) and "JSON allows" in str(exc) else \
            "message is not valid JSON" if isinstance(exc, ValueError) else "nested too deeply"
        return _error(422, f"message refused: {why}")
    if not isinstance(msg, dict) or not isinstance(msg.get("type"), str):
        return _error(422, "message must be a JSON object with a string 'type'")
    kind = msg.pop("type")
    mid = msg.pop("id", None)
    if not (mid is None or (isinstance(mid, str) and len(mid) <= 64)
            or (isinstance(mid, (int, float)) and not isinstance(mid, bool)
                and abs(mid) < 2**53)):
        return _error(422, "id must be a string of at most 64 characters or a number")
    if kind == "ping":
        t_ms = msg.get("t_ms")
        ok = isinstance(t_ms, (int, float)) and not isinstance(t_ms, bool)
        return kind, mid, {"t_ms": t_ms if ok else None}
    model = _WS_COMMANDS.get(kind)
    if model is None:
        return _error(422, f"unknown command type {_short(repr(kind))}; choose one of "
                           f"{', '.join([*_WS_COMMANDS, 'ping'])}", id=mid)
    try:
        return kind, mid, model.model_validate(msg)
    except ValidationError as exc:
        errors = exc.errors()
        return _error(422, _reason(errors), id=mid, command=kind,
                      errors=_jsonable_errors(errors))


def _run_command(session: Session, kind: str, mid: Any, body: Any) -> dict[str, Any] | None:
    """Run one checked command; the reply (an error or an ack when an id was given), or None."""
    try:
        apply_command(session, kind, body)
    except InputError as exc:
        return _error(422, _short(str(exc), 300), id=mid, command=kind)
    except CommandRefused as exc:
        return _error(409, str(exc), id=mid, command=kind)
    except Exception as exc:  # noqa: BLE001 - the back-end failed: say so, keep the link
        return _error(500, f"{kind} failed: {_short(str(exc), 200)}", id=mid, command=kind)
    return None if mid is None else {"type": "ack", "id": mid, "command": kind}


class _WsCommands:
    """One WebSocket's commands: checked, rate-limited (:class:`_Bucket`), run.

    Over the limit, the newest stick, target and heartbeat wait (one of each,
    a newer one replaces it) and run as soon as the bucket allows, so the
    last position a client sent is never lost; a reset over the limit gets an
    error 429; an E-stop always runs at once and drops what waits (it came
    first, and must not move the tip after a reset). Nothing a client sends
    ends the connection: each bad message gets an error message.
    """

    def __init__(self, session: Session, ws: WebSocket) -> None:
        self.session = session
        self.ws = ws
        self.bucket = _Bucket()
        self.waiting: dict[str, tuple[Any, Any]] = {}
        self._flush: asyncio.Task | None = None

    async def reply(self, msg: dict[str, Any] | None) -> None:
        if msg is not None:
            await self.ws.send_text(json.dumps(msg, allow_nan=False))

    async def handle(self, message: dict[str, Any]) -> None:
        text = message.get("text")
        if text is None:
            return await self.reply(_error(422, "binary frames are not taken; send JSON text"))
        try:
            parsed = _parse_ws_message(text)
            if isinstance(parsed, dict):
                return await self.reply(parsed)
            kind, mid, body = parsed
            if kind == "ping":
                return await self.reply({"type": "pong", "id": mid, "t_ms": body["t_ms"],
                                         "server_ms": round(time.time() / MS, 3)})
            if kind in ("estop", "reset"):
                self.waiting.clear()
                if kind == "reset" and not self.bucket.take():
                    return await self.reply(_error(
                        429, f"more than {COMMAND_RATE_HZ:g} commands a second: reset refused, "
                             "send it again", id=mid, command=kind))
                # May wait for the device (or the control process): off the event loop.
                return await self.reply(await asyncio.to_thread(_run_command, self.session,
                                                                kind, mid, body))
            if kind in _ANSWERED:
                if not self.bucket.take():
                    return await self.reply(_error(429, f"more than {COMMAND_RATE_HZ:g} "
                                                        "commands a second", id=mid,
                                                   command=kind))
                return await self.reply(await asyncio.to_thread(_run_command, self.session,
                                                                kind, mid, body))
            if kind in _COALESCED and (self.waiting or not self.bucket.take()):
                self.waiting.pop(kind, None)
                self.waiting[kind] = (mid, body)  # the newest, in the order sent
                if self._flush is None:
                    self._flush = asyncio.get_running_loop().create_task(self._run_waiting())
                return None
            if kind not in _COALESCED and not self.bucket.take():
                return await self.reply(_error(429, f"more than {COMMAND_RATE_HZ:g} commands "
                                                    "a second", id=mid, command=kind))
            return await self.reply(_run_command(self.session, kind, mid, body))
        except (WebSocketDisconnect, RuntimeError):
            raise
        except Exception as exc:  # noqa: BLE001 - one bad message must not end the link
            return await self.reply(_error(500, f"message not handled: {type(exc).__name__}"))

    async def _run_waiting(self) -> None:
        try:
            while self.waiting:
                await asyncio.sleep(self.bucket.wait_s())
                if not self.waiting or not self.bucket.take():
                    continue
                kind = next(iter(self.waiting))
                mid, body = self.waiting.pop(kind)
                with contextlib.suppress(Exception):
                    await self.reply(_run_command(self.session, kind, mid, body))
        finally:
            self._flush = None

    def close(self) -> None:
        self.waiting.clear()
        if self._flush is not None:
            self._flush.cancel()


# ---------------------------------------------------------------------- running it

def bind_socket(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: any free one), or a clear InputError."""
    if not (isinstance(port, int) and 0 <= port <= 65535):
        raise InputError(f"--port {port!r} is out of range; allowed 0..65535")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InputError(f"--host {host!r} is not an address of this machine: {exc}") from None
    family, _, proto, _, addr = infos[0]
    # proto IPPROTO_TCP, not 0: asyncio sets TCP_NODELAY only on sockets that say they are
    # TCP, and without it every keep-alive reply waits ~40 ms for a delayed ACK (Nagle).
    sock = socket.socket(family, socket.SOCK_STREAM, proto or socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # Linux: accepted ones inherit
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise InputError(f"cannot listen on {host}:{port}: {exc.strerror}; choose another "
                         "--port or --host") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def url_of(sock: socket.socket, host: str, token: str | None = None) -> str:
    """The address a person opens for a bound socket."""
    port = sock.getsockname()[1]
    shown = "127.0.0.1" if host in ("0.0.0.0", "") else host
    if ":" in shown and not shown.startswith("["):
        shown = f"[{shown}]"
    # Encoded: a token with & # ; or spaces would otherwise cut the address short.
    return f"http://{shown}:{port}/" + (f"?token={quote(token, safe='')}" if token else "")


def _uvicorn_server(app: FastAPI):
    import uvicorn

    config = uvicorn.Config(app, log_level="warning", lifespan="on",
                            timeout_graceful_shutdown=2, access_log=False,
                            ws_max_size=MAX_WS_MESSAGE_BYTES)
    return uvicorn.Server(config)


def serve(app: FastAPI, sock: socket.socket) -> None:
    """Run the app on a bound socket until Ctrl-C (uvicorn)."""
    _uvicorn_server(app).run(sockets=[sock])


class ServerThread:
    """The app served by uvicorn in a background thread (tests, benchmarks, notebooks)."""

    def __init__(self, app: FastAPI, host: str = "127.0.0.1", port: int = 0) -> None:
        self.app = app
        self.host = host
        self.sock = bind_socket(host, port)
        self.port = self.sock.getsockname()[1]
        self.url = url_of(self.sock, host)
        self._server = _uvicorn_server(app)
        self._thread = threading.Thread(target=self._server.run,
                                        kwargs={"sockets": [self.sock]},
                                        name="softcath-server", daemon=True)

    def start(self, timeout: float = 20.0) -> ServerThread:
        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the teleoperation server did not start")
            time.sleep(0.02)
        return self

    def stop(self, timeout: float = 20.0) -> None:
        self._server.should_exit = True
        self._thread.join(timeout)
        with contextlib.suppress(OSError):
            self.sock.close()

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
