"""The teleoperation server under attack (``softcath bench --only app``).

Starts the shipped ``softcath teleop`` (real loop at 200 Hz in its own
process at its default SCHED_FIFO priority where Linux allows it, real
kinematics, the simulator back-end, recording to a temporary file) on
127.0.0.1 and measures,
with the loop's own counters (``/api/stats``), what each attack costs it:

- ``app_body_50mb_missed_ticks``: a 50 MB body to ``/api/stick``, sent in full
  as an attacker would (the server answers 413 at once and closes);
  ``app_body_50mb_status``;
- ``app_flood_missed_ticks`` (and ``app_flood_ticks``, ``app_flood_posts_per_s``,
  ``app_flood_429_fraction``): ``flood_s`` seconds of stick posts at
  ``flood_rate`` a second from several keep-alive connections;
- ``app_flood_estop_applied_ms`` (from the client sending ``POST /api/estop``
  to the control process having E-stopped the loop and the back-end, on the
  machine's one wall clock), ``app_flood_estop_http_ms`` (its HTTP round
  trip) and ``app_flood_estop_seen_ms`` (until ``GET /api/state`` shows the
  back-end vented): one E-stop sent in the middle of the flood;
- ``app_keepalive_get_p50_ms``: ``GET /api/state`` on one keep-alive
  connection, median of 200 (``TCP_NODELAY``: no 40 ms delayed-ACK wait);
- ``app_idle_missed_ticks``: the same window as the flood with nothing sent,
  to tell the machine's own noise from the attack's cost;
- ``app_closed_loop_missed_ticks`` (and ``..._ticks``, ``..._camera_hz``,
  ``..._images_per_s``, ``..._track_ms_p50``): ``softcath teleop
  --closed-loop``, the target moved every second while a page's worth of
  camera images (12 a second) is fetched (:func:`closed_loop`).

All timing is wall clock on a shared machine: docs/performance.md gives the
figures with the machine and date and the issue's figures from before.
"""

from __future__ import annotations

import contextlib
import json
import socket
import statistics
import subprocess
import sys
import threading
import time
from typing import Any

from ..units import MS

__all__ = ["run", "TeleopServer", "flood", "send_large_body", "keepalive_get_ms",
           "closed_loop"]


class TeleopServer:
    """``softcath teleop --port 0 ARGS`` in a subprocess; its address; stopped with SIGINT."""

    def __init__(self, *args: str) -> None:
        self.args = args
        self.proc: subprocess.Popen | None = None
        self.host = "127.0.0.1"
        self.port = 0

    def __enter__(self) -> TeleopServer:
        self.proc = subprocess.Popen([sys.executable, "-m", "softcath.cli", "teleop",
                                      "--port", "0", *self.args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if "http://" not in line:
            err = self.proc.stderr.read()
            self.proc.kill()
            raise RuntimeError(f"softcath teleop did not start: {line!r} {err[-2000:]}")
        self.port = int(line.split("http://", 1)[1].split("/", 1)[0].rsplit(":", 1)[1])
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.communicate()

    def request(self, method: str, path: str, body: bytes = b"",
                sock: socket.socket | None = None) -> tuple[int, bytes]:
        """One HTTP/1.1 request (on ``sock`` if given, kept alive); (status, body)."""
        own = sock is None
        s = sock or socket.create_connection((self.host, self.port), timeout=10)
        try:
            s.sendall(_request(self.host, self.port, method, path, body))
            return _response(s)
        finally:
            if own:
                s.close()

    def get_json(self, path: str) -> dict[str, Any]:
        status, body = self.request("GET", path)
        if status != 200:
            raise RuntimeError(f"GET {path} answered {status}")
        return json.loads(body)

    def loop_counts(self) -> tuple[int, int]:
        loop = self.get_json("/api/stats")["session"]["loop"]
        return int(loop["ticks"]), int(loop["missed"])


def _request(host: str, port: int, method: str, path: str, body: bytes) -> bytes:
    head = f"{method} {path} HTTP/1.1\r\nHost: {host}:{port}\r\n"
    if method == "POST":
        head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
    return (head + "\r\n").encode() + body


def _response(s: socket.socket) -> tuple[int, bytes]:
    """Read one response with a Content-Length (what this server sends)."""
    buf = b""
    while b"\r\n\r\n" not in buf:
        chunk = s.recv(65536)
        if not chunk:
            raise ConnectionError("closed before the response")
        buf += chunk
    head, rest = buf.split(b"\r\n\r\n", 1)
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        k, _, v = line.partition(":")
        if k.strip().lower() == "content-length":
            length = int(v)
    while len(rest) < length:
        chunk = s.recv(65536)
        if not chunk:
            break
        rest += chunk
    return status, rest[:length]


def wait_ready(srv: TeleopServer, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while srv.get_json("/api/state")["step"] < 0:
        if time.monotonic() > deadline:
            raise RuntimeError("the loop never stepped")
        time.sleep(0.05)


def send_large_body(srv: TeleopServer, size: int = 50_000_000) -> int:
    """POST a body of ``size`` bytes in full (as far as the server lets it); the status."""
    head = (f"POST /api/stick HTTP/1.1\r\nHost: {srv.host}:{srv.port}\r\n"
            f"Content-Type: application/json\r\nContent-Length: {size}\r\n\r\n").encode()
    s = socket.create_connection((srv.host, srv.port), timeout=30)
    status = 0
    try:
        s.sendall(head)
        block = b'{"x": ' + b"1" * (1 << 20)
        sent = 0
        with contextlib.suppress(OSError):
            while sent < size:
                n = min(len(block), size - sent)
                s.sendall(block[:n])
                sent += n
        with contextlib.suppress(OSError, ValueError, IndexError, ConnectionError):
            status, _ = _response(s)
    finally:
        s.close()
    return status


def flood(srv: TeleopServer, seconds: float, rate: float, connections: int = 6,
          during: Any = None) -> dict[str, Any]:
    """Stick posts at ``rate`` a second for ``seconds``; counts by status.

    ``during()`` is called once halfway, on its own thread (the E-stop probe).
    """
    counts: dict[int, int] = {}
    lock = threading.Lock()
    stop = threading.Event()
    per = rate / connections

    def worker(i: int) -> None:
        s = None
        k = 0
        t0 = time.monotonic()
        while not stop.is_set():
            due = t0 + k / per
            now = time.monotonic()
            if due > now:
                time.sleep(due - now)
            k += 1
            body = json.dumps({"x": (k * 37 + i) % 512, "y": 0}).encode()
            try:
                if s is None:
                    s = socket.create_connection((srv.host, srv.port), timeout=10)
                status, _ = srv.request("POST", "/api/stick", body, sock=s)
            except (OSError, ConnectionError):
                status = -1
                with contextlib.suppress(OSError):
                    if s is not None:
                        s.close()
                s = None
            with lock:
                counts[status] = counts.get(status, 0) + 1
        if s is not None:
            s.close()

    threads = [threading.Thread(target=worker, args=(i,), daemon=True)
               for i in range(connections)]
    t0 = time.monotonic()
    for t in threads:
        t.start()
    probe = None
    if during is not None:
        time.sleep(seconds / 2)
        probe = threading.Thread(target=during, daemon=True)
        probe.start()
        time.sleep(seconds - (time.monotonic() - t0))
    else:
        time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join(10)
    if probe is not None:
        probe.join(10)
    elapsed = time.monotonic() - t0
    total = sum(counts.values())
    return {"posts": total, "posts_per_s": total / elapsed, "by_status": counts}


def keepalive_get_ms(srv: TeleopServer, n: int = 200) -> float:
    """Median time of ``GET /api/state`` on one kept-alive connection, ms."""
    s = socket.create_connection((srv.host, srv.port), timeout=10)
    s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    times = []
    try:
        srv.request("GET", "/api/state", sock=s)
        for _ in range(n):
            t = time.perf_counter()
            srv.request("GET", "/api/state", sock=s)
            times.append(time.perf_counter() - t)
    finally:
        s.close()
    return statistics.median(times) / MS


def _estop_probe(srv: TeleopServer, out: dict[str, float]) -> None:
    t_sent = time.time()
    t0 = time.perf_counter()
    status, _ = srv.request("POST", "/api/estop")
    out["http_ms"] = (time.perf_counter() - t0) / MS
    out["status"] = status
    # When the control process applied it (its wall clock; the same machine's).
    applied = srv.get_json("/api/stats")["session"].get("last_estop_unix_s")
    if applied is not None and applied >= t_sent:
        out["applied_ms"] = (applied - t_sent) / MS
    while time.perf_counter() - t0 < 5.0:
        if srv.get_json("/api/state")["estop"]:
            out["seen_ms"] = (time.perf_counter() - t0) / MS
            return
        time.sleep(0.002)


def _missed_during(srv: TeleopServer, action) -> tuple[int, int, Any]:
    """(ticks, missed) of the loop over ``action()`` plus a second after it; its result."""
    ticks0, missed0 = srv.loop_counts()
    result = action()
    time.sleep(1.0)
    ticks1, missed1 = srv.loop_counts()
    return ticks1 - ticks0, missed1 - missed0, result


def run(flood_s: float = 5.0, flood_rate: float = 750.0,
        teleop_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """The attack figures (module docstring); ``flood_s`` 20 for the recorded figure.

    ``teleop_args`` go to ``softcath teleop`` (``("--realtime-priority", "0")``
    for the loop at normal priority).
    """
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp, \
            TeleopServer("--silence-s", "60", "--record", str(Path(tmp) / "bench.db"),
                         *teleop_args) as srv:
        wait_ready(srv)
        time.sleep(1.0)  # let start-up settle
        out: dict[str, Any] = {"app_loop_realtime": bool(
            srv.get_json("/api/stats")["session"]["loop"].get("realtime"))}
        ticks, missed, _ = _missed_during(srv, lambda: time.sleep(flood_s))
        out["app_idle_ticks"], out["app_idle_missed_ticks"] = ticks, missed
        ticks, missed, status = _missed_during(srv, lambda: send_large_body(srv))
        out["app_body_50mb_status"] = status
        out["app_body_50mb_ticks"], out["app_body_50mb_missed_ticks"] = ticks, missed
        probe: dict[str, float] = {}
        ticks, missed, res = _missed_during(
            srv, lambda: flood(srv, flood_s, flood_rate, during=lambda: _estop_probe(srv,
                                                                                   probe)))
        out["app_flood_s"] = flood_s
        out["app_flood_ticks"], out["app_flood_missed_ticks"] = ticks, missed
        out["app_flood_posts_per_s"] = round(res["posts_per_s"], 1)
        by = res["by_status"]
        out["app_flood_429_fraction"] = round(by.get(429, 0) / max(1, res["posts"]), 3)
        out["app_flood_errors"] = sum(v for k, v in by.items() if k not in (200, 429))
        out["app_flood_estop_status"] = probe.get("status")
        out["app_flood_estop_applied_ms"] = round(probe.get("applied_ms", float("nan")), 2)
        out["app_flood_estop_http_ms"] = round(probe.get("http_ms", float("nan")), 2)
        out["app_flood_estop_seen_ms"] = round(probe.get("seen_ms", float("nan")), 2)
        srv.request("POST", "/api/reset")
        out["app_keepalive_get_p50_ms"] = round(keepalive_get_ms(srv), 3)
    out.update(closed_loop(flood_s, teleop_args))
    return out


def closed_loop(seconds: float = 5.0, teleop_args: tuple[str, ...] = ()) -> dict[str, Any]:
    """The loop's missed ticks with the closed loop on the camera (module docstring)."""
    import math

    with TeleopServer("--silence-s", "60", "--closed-loop", *teleop_args) as srv:
        wait_ready(srv)
        deadline = time.monotonic() + 120.0
        while srv.request("GET", "/api/camera.jpg")[0] != 200:
            if time.monotonic() > deadline:
                raise RuntimeError("the camera sent no image")
            time.sleep(0.1)
        time.sleep(1.0)  # let start-up settle
        stop = threading.Event()
        images = [0]

        def page() -> None:  # what the page fetches
            while not stop.is_set():
                with contextlib.suppress(OSError, ConnectionError):
                    if srv.request("GET", "/api/camera.jpg")[0] == 200:
                        images[0] += 1
                stop.wait(1 / 12)

        def steer() -> None:
            for k in range(max(1, round(seconds))):
                a = 0.7 * k
                body = json.dumps({"x_mm": 8 * math.cos(a), "y_mm": 8 * math.sin(a)})
                srv.request("POST", "/api/target", body.encode())
                time.sleep(1.0)

        fetcher = threading.Thread(target=page, daemon=True)
        fetcher.start()
        t0 = time.monotonic()
        ticks, missed, _ = _missed_during(srv, steer)
        elapsed = time.monotonic() - t0
        stop.set()
        fetcher.join(5)
        cam = srv.get_json("/api/stats")["session"]["camera"]
    return {"app_closed_loop_ticks": ticks, "app_closed_loop_missed_ticks": missed,
            "app_closed_loop_camera_hz": cam["camera_hz"],
            "app_closed_loop_images_per_s": round(images[0] / elapsed, 2),
            "app_closed_loop_track_ms_p50": cam["track_ms_p50"]}


if __name__ == "__main__":  # pragma: no cover - python -m softcath.app.bench [FLOOD_S]
    print(json.dumps(run(*(float(a) for a in sys.argv[1:2])), indent=1))
