"""A short soak (a few seconds) of the live server with several WebSocket clients, on loopback.

The two-minute soak with memory tracking is ``benchmarks/soak_teleop.py``;
this one checks that streaming and commands stay correct with clients coming
and going: frames arrive in order, the last command wins, nothing leaks.
"""

from __future__ import annotations

import logging

import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
httpx = pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from softcath.app.soak import soak
from support.app import live_server, make_session, wait_for


def test_short_soak_several_clients(caplog):
    caplog.set_level(logging.WARNING)
    session = make_session(silence_s=2.0)
    with live_server(session) as srv:
        wait_for(lambda: httpx.get(srv.url + "api/state").json()["step"] >= 0)
        res = soak(srv.url, clients=4, duration_s=3.0, command_hz=20.0)
        stats = httpx.get(srv.url + "api/stats").json()
        st = httpx.get(srv.url + "api/state").json()
        # Every client got its hello and a stream of frames, in order, without errors.
        for c in res.clients:
            assert c.hello["type"] == "hello" and c.hello["config"]["mode"] == "live"
            assert c.frames > 0 and c.ordered and not c.errors
        assert res.clients[0].commands > 0
        # The operator's last stick command is what the loop holds.
        assert st["stick"] == list(res.last_command)
        assert st["estop"] is False  # heartbeats and commands kept the silence rule quiet
        # Frames a client never got are the server's drops (a slow client skips, never queues).
        assert res.dropped <= stats["stream"]["dropped"]
        assert stats["stream"]["connections"] == 4
        lat = stats["session"]["stick_event_to_setpoint"]
        assert lat["n"] > 0 and lat["p50_ms"] >= 0
        # All four went away cleanly: no client is left in the broadcaster.
        wait_for(lambda: httpx.get(srv.url + "api/stats").json()["stream"]["clients"] == 0)
    # Closed sockets are caught (WebSocketDisconnect), not logged as tracebacks.
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_slow_client_skips_frames_and_never_queues():
    # A client whose socket blocks gets only the newest frame when it unblocks;
    # the frames in between are counted as dropped, none pile up in memory.
    import asyncio

    from softcath.app.server import Broadcaster, _Client

    class Session:
        n = 0

        def state(self):
            Session.n += 1
            return {"n": Session.n}

    class BlockedSocket:
        def __init__(self):
            self.gate = asyncio.Event()
            self.texts = []

        async def send_text(self, text):
            await self.gate.wait()
            self.texts.append(text)

    async def scenario():
        b = Broadcaster(Session(), hz=200.0)
        ws = BlockedSocket()
        client = _Client(ws)
        b.add(client)
        b.start()
        sender = asyncio.create_task(b.sender(client))
        while b.frames < 40:  # the first frame is stuck in send_text; 39 more arrive
            await asyncio.sleep(0.005)
        frames_when_unblocked = b.frames
        ws.gate.set()
        while client.sent < 2:
            await asyncio.sleep(0.005)
        await b.stop()
        sender.cancel()
        return b, client, ws, frames_when_unblocked

    b, client, ws, n = asyncio.run(scenario())
    import json

    first, second = (json.loads(t)["frame"] for t in ws.texts[:2])
    assert first == 1 and second >= n  # the newest frame, not frame 2
    assert client.dropped >= n - 2  # everything in between was skipped, counted
    assert b.stats()["dropped"] >= n - 2
