"""Replaying a recording on the page: the play-head, its controls, and the API in replay mode."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from fastapi.testclient import TestClient

from softcath import PAPER_PROTOTYPE
from softcath.app.replay import ReplaySession
from softcath.app.server import create_app
from softcath.control import ControlLoop
from softcath.errors import InputError
from softcath.hardware import FirstOrderBackend
from softcath.store import Recorder
from support.inverse import fake_solver


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """2 s at 100 Hz of the real loop on a fake clock: stick to +x, then to +y at 1 s."""
    path = tmp_path_factory.mktemp("replay") / "r.db"
    clock = FakeClock()
    backend = FirstOrderBackend(PAPER_PROTOTYPE, time_constant_s=0.05, clock=clock)
    loop = ControlLoop(PAPER_PROTOTYPE, backend, rate_hz=100.0, clock=clock, sleep=clock.sleep,
                       solver=fake_solver())
    with Recorder(path, design=PAPER_PROTOTYPE, rate_hz=100.0, backend="sim") as rec:
        loop.on_step = rec.record
        loop.set_stick(500, 0)
        loop.run_for(1.0)  # ticks at 0, 0.01, ..., 0.99 s
        clock.sleep(0.01)  # the next run's first tick at 1.00 s
        loop.set_stick(0, 500)
        loop.run_for(1.0)
        rec.flush()
    return path


def test_play_head_follows_the_clock(recording):
    clock = FakeClock()
    r = ReplaySession(recording, clock=clock)
    try:
        st = r.state()
        assert st["mode"] == "replay" and st["step"] == 0 and st["stick"] == [500, 0]
        assert st["backend"] == "replay:sim"
        assert r.duration_s == pytest.approx(1.99, abs=1e-9)  # 200 steps, 10 ms apart
        clock.t += 0.5
        st = r.state()
        assert st["step"] == 50 and st["replay"]["time_s"] == pytest.approx(0.5)
        clock.t += 0.7  # 1.2 s: the second half, stick up
        assert r.state()["stick"] == [0, 500]
        r.replay_control("pause")
        clock.t += 5.0
        assert r.state()["step"] == 120 and r.state()["replay"]["playing"] is False
        r.replay_control("seek", time_s=0.25)
        assert r.state()["step"] == 25
        r.replay_control("speed", speed=2.0)
        r.replay_control("play")
        clock.t += 0.5
        assert r.state()["step"] == 125  # 0.25 s + 2 x 0.5 s
        clock.t += 1.0  # 3.25 s of a 1.99 s recording: it loops
        assert r.state()["replay"]["time_s"] == pytest.approx(3.25 - 1.99)
    finally:
        r.stop()


def test_once_stops_at_the_end(recording):
    clock = FakeClock()
    r = ReplaySession(recording, clock=clock, repeat=False, speed=4.0)
    try:
        clock.t += 10.0
        st = r.state()
        assert st["step"] == 199 and st["replay"]["playing"] is False
        r.replay_control("play")  # from the end, play starts over
        assert r.state()["step"] == 0
    finally:
        r.stop()


def test_replayed_state_matches_the_recording(recording):
    from softcath.store import Recording

    with Recording(recording) as rec:
        t = rec.steps()
    r = ReplaySession(recording, clock=FakeClock())
    try:
        r.replay_control("seek", time_s=float(t.time_s[150] - t.time_s[0]))
        st = r.state()
    finally:
        r.stop()
    np.testing.assert_allclose(st["pressures_kpa"], t.setpoints_pa[150] / 1e3, atol=0.005)
    np.testing.assert_allclose(st["tip_mm"], t.tip_m[150] * 1e3, atol=5e-4)
    assert len(st["backbone_mm"]) == PAPER_PROTOTYPE.segments + 1


@pytest.mark.parametrize("call, match", [
    (lambda r: r.replay_control("rewind"), "unknown replay action 'rewind'"),
    (lambda r: r.replay_control("seek"), "seek needs time_s"),
    (lambda r: r.replay_control("seek", time_s=5.0), r"time_s = 5 s is out of range"),
    (lambda r: r.replay_control("speed", speed=0.0), "speed = 0"),
    (lambda r: r.replay_control("speed", speed=100.0), "speed = 100"),
])
def test_bad_controls(recording, call, match):
    r = ReplaySession(recording, clock=FakeClock())
    try:
        with pytest.raises(InputError, match=match):
            call(r)
    finally:
        r.stop()


def test_bad_recordings(tmp_path, recording):
    with pytest.raises(InputError, match="does not exist"):
        ReplaySession(tmp_path / "none.db")
    with pytest.raises(InputError, match="has no session 7"):
        ReplaySession(recording, session_id=7)
    empty = tmp_path / "empty.db"
    Recorder(empty).close()
    with pytest.raises(InputError, match="has no steps to replay"):
        ReplaySession(empty)


def test_api_in_replay_mode(recording):
    session = ReplaySession(recording, workspace_fn=lambda d: fake_solver().workspace)
    with TestClient(create_app(session)) as c:
        cfg = c.get("/api/config").json()
        assert cfg["mode"] == "replay" and cfg["replay"]["steps"] == 200
        assert len(c.get("/api/workspace").json()["vertices_mm"]) == 6
        for path, body in (("/api/stick", {"x": 1, "y": 1}), ("/api/target",
                           {"x_mm": 1.0, "y_mm": 1.0}), ("/api/estop", None),
                           ("/api/reset", None)):
            r = c.post(path, json=body)
            assert r.status_code == 409 and "replay" in r.json()["detail"], path
        assert c.post("/api/replay", json={"action": "pause"}).status_code == 200
        assert c.get("/api/state").json()["replay"]["playing"] is False
        r = c.post("/api/replay", json={"action": "seek", "time_s": 1.5})
        assert r.status_code == 200 and r.json()["state"]["step"] == 150
        r = c.post("/api/replay", content=b'{"action": "seek", "time_s": NaN}',
                   headers={"content-type": "application/json"})
        assert r.status_code == 422
        with c.websocket_connect("/ws") as ws:
            assert ws.receive_json()["config"]["mode"] == "replay"
            ws.send_json({"type": "stick", "x": 0, "y": 0})
            err = next(m for m in iter(ws.receive_json, None) if m["type"] != "state")
            assert err["status"] == 409
            ws.send_json({"type": "replay", "action": "seek", "time_s": 0.5, "id": 1})
            assert next(m for m in iter(ws.receive_json, None)
                        if m["type"] == "ack")["id"] == 1
            m = next(m for m in iter(ws.receive_json, None) if m["type"] == "state")
            assert m["step"] == 50
