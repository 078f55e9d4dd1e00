"""Drive a running teleoperation server with several WebSocket clients and measure it.

:func:`soak` connects ``clients`` pages' worth of WebSocket clients to a
server, has each send stick commands (stamped with its wall clock, so the
server measures stick-to-set-point latency) and heartbeats like the page
does, and counts the state frames each receives: how many, the gaps in the
frame numbers (frames the server dropped for a slow client), the longest
silence between two frames, and any error message. The soak benchmark
(``benchmarks/soak_teleop.py``) and the tests use it; it only ever talks to
the address it is given (tests and benchmarks give it loopback).
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

from ..errors import InputError
from ..units import MS

__all__ = ["ClientResult", "SoakResult", "soak", "stick_path"]


@dataclass
class ClientResult:
    """What one client saw."""

    frames: int = 0
    gaps: int = 0  # frame numbers skipped between consecutive frames received
    max_interval_s: float = 0.0
    commands: int = 0
    errors: list[dict[str, Any]] = field(default_factory=list)
    last_frame: int | None = None
    hello: dict[str, Any] | None = None
    ordered: bool = True  # frame numbers strictly increased


@dataclass
class SoakResult:
    """All clients of one soak."""

    duration_s: float
    clients: list[ClientResult]
    last_command: tuple[int, int] | None

    @property
    def frames(self) -> int:
        return sum(c.frames for c in self.clients)

    @property
    def dropped(self) -> int:
        return sum(c.gaps for c in self.clients)

    @property
    def dropped_fraction(self) -> float:
        total = self.frames + self.dropped
        return self.dropped / total if total else 0.0

    def summary(self) -> dict[str, Any]:
        return {"clients": len(self.clients), "duration_s": round(self.duration_s, 3),
                "frames": self.frames, "frames_dropped": self.dropped,
                "dropped_fraction": round(self.dropped_fraction, 6),
                "max_frame_interval_ms": round(
                    max((c.max_interval_s for c in self.clients), default=0.0) / MS, 3),
                "errors": sum(len(c.errors) for c in self.clients),
                "commands": sum(c.commands for c in self.clients)}


def stick_path(k: int, n: int = 64, radius: int = 400) -> tuple[int, int]:
    """Point ``k`` of a circle traced with the stick (paper, Fig. 27), stick units."""
    a = 2 * math.pi * (k % n) / n
    return int(round(radius * math.cos(a))), int(round(radius * math.sin(a)))


async def _client(url: str, result: ClientResult, stop_at: float, command_hz: float,
                  sender: bool, last: list, headers: dict[str, str]) -> None:
    import websockets

    async with websockets.connect(url, additional_headers=headers, max_size=2**22) as ws:
        result.hello = json.loads(await ws.recv())

        async def send_loop() -> None:
            k = 0
            period = 1.0 / command_hz
            while time.monotonic() < stop_at:
                if sender:
                    x, y = stick_path(k)
                    await ws.send(json.dumps({"type": "stick", "x": x, "y": y,
                                              "t_ms": time.time() / MS}))
                    last[0] = (x, y)
                    result.commands += 1
                    k += 1
                else:
                    await ws.send('{"type":"heartbeat"}')
                await asyncio.sleep(period)

        task = asyncio.create_task(send_loop())
        prev_t = None
        try:
            while True:
                left = stop_at - time.monotonic()
                if left <= 0:
                    break
                try:
                    text = await asyncio.wait_for(ws.recv(), timeout=left)
                except TimeoutError:
                    break
                now = time.monotonic()
                msg = json.loads(text)
                kind = msg.get("type")
                if kind == "state":
                    n = msg["frame"]
                    if result.last_frame is not None:
                        if n <= result.last_frame:
                            result.ordered = False
                        else:
                            result.gaps += n - result.last_frame - 1
                    result.last_frame = n
                    result.frames += 1
                    if prev_t is not None:
                        result.max_interval_s = max(result.max_interval_s, now - prev_t)
                    prev_t = now
                elif kind == "error":
                    result.errors.append(msg)
        finally:
            task.cancel()
            try:
                await task
            except (asyncio.CancelledError, Exception):
                pass


async def _soak(url: str, clients: int, duration_s: float, command_hz: float,
                headers: dict[str, str]) -> SoakResult:
    results = [ClientResult() for _ in range(clients)]
    last: list = [None]
    stop_at = time.monotonic() + duration_s
    t0 = time.monotonic()
    # One client moves the stick (the operator); the others watch and beat, like
    # extra tabs or a second screen.
    await asyncio.gather(*(_client(url, r, stop_at, command_hz, i == 0, last, headers)
                           for i, r in enumerate(results)))
    return SoakResult(time.monotonic() - t0, results, last[0])


def soak(base_url: str, *, clients: int = 4, duration_s: float = 5.0,
         command_hz: float = 20.0, token: str | None = None) -> SoakResult:
    """Run the soak against ``base_url`` (``http://127.0.0.1:PORT/``) and return what was seen."""
    if not (isinstance(clients, int) and 1 <= clients <= 64):
        raise InputError(f"clients = {clients!r} must be a whole number in [1, 64]")
    if not (isinstance(duration_s, (int, float)) and 0 < duration_s <= 3600):
        raise InputError(f"duration = {duration_s!r} s is out of range; allowed (0, 3600] s")
    if not (isinstance(command_hz, (int, float)) and 0 < command_hz <= 1000):
        raise InputError(f"command rate = {command_hz!r} Hz is out of range; allowed (0, 1000]")
    url = base_url.replace("http://", "ws://", 1).rstrip("/") + "/ws"
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    return asyncio.run(_soak(url, clients, float(duration_s), float(command_hz), headers))
