"""The teleoperation server's HTTP API and WebSocket: every endpoint, every bad input, the guards.

The session runs the real control loop on the simulator (tests/support/app.py).
"""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from fastapi.testclient import TestClient
from starlette.testclient import WebSocketDenialResponse

from softcath import PAPER_PROTOTYPE
from softcath.app.server import create_app
from softcath.errors import InputError
from support.app import make_session, wait_for

MAX_KPA = PAPER_PROTOTYPE.max_pressure / 1e3  # 827 kPa, the paper's working maximum


@pytest.fixture()
def client():
    session = make_session(silence_s=30.0)
    with TestClient(create_app(session)) as c:
        wait_for(lambda: c.get("/api/state").json()["step"] >= 0)
        yield c


def state(c):
    return c.get("/api/state").json()


def settle(c, steps=5):
    """Wait for a few more loop steps, so that a command has been taken up."""
    s0 = state(c)["step"]
    wait_for(lambda: state(c)["step"] >= s0 + steps)
    return state(c)


def test_state_fields_and_units(client):
    st = state(client)
    for key in ("target_mm", "reached_mm", "pressures_kpa", "measured_kpa", "tip_mm",
                "predicted_tip_mm", "backbone_mm", "clamped", "estop", "backend", "link"):
        assert key in st
    assert st["backend"] == "sim" and st["link"] == "ok" and st["mode"] == "live"
    assert len(st["backbone_mm"]) == PAPER_PROTOTYPE.segments + 1
    # At rest the tip sits on the axis at the backbone's length (mm, not m).
    assert st["tip_mm"][2] == pytest.approx(PAPER_PROTOTYPE.backbone_length * 1e3, rel=1e-6)
    assert st["pressures_kpa"] == [0.0, 0.0, 0.0]


def test_stick_moves_setpoints_and_tip(client):
    loop = client.app.state.session.loop
    r = client.post("/api/stick", json={"x": 400, "y": 150})
    assert r.status_code == 200 and r.json()["ok"] is True
    st = settle(client, 20)
    assert st["stick"] == [400, 150]
    # The target is the loop's stick mapping (section 5.2), shown in mm.
    target_m = loop.stick_mapping.target_m(400, 150)
    np.testing.assert_allclose(st["target_mm"], target_m * 1e3, atol=1e-3)
    # The set-points are the inverse kinematics of that target, to the page's
    # 0.01 kPa rounding, and within the design's range.
    ik = loop.solver.solve(target_m, loop.method)
    np.testing.assert_allclose(st["pressures_kpa"], ik.pressures_pa / 1e3, atol=0.006)
    assert all(0 <= p <= MAX_KPA for p in st["pressures_kpa"])
    # Once the simulator's pressures (time constant 20 ms) have reached the set-points,
    # the shown tip is where the stand-in forward model puts it: on the point aimed at
    # (the stand-in inverts exactly), to the page's 1 um rounding.
    # The pose is computed in the loop's slack, a few steps behind the measured pressures
    # on a busy machine: wait for it to catch up (a stale pose never gets there).
    aimed = np.asarray(ik.reached_m) * 1e3
    wait_for(lambda: np.allclose(state(client)["measured_kpa"], ik.pressures_pa / 1e3,
                                 atol=0.01), timeout=10.0)
    seen = []
    try:
        wait_for(lambda: (seen.append(state(client)["tip_mm"][:2]) or
                          np.allclose(seen[-1], aimed, atol=0.01)), timeout=10.0)
    finally:
        np.testing.assert_allclose(seen[-1], aimed, atol=0.01)


def test_target_and_clamp(client):
    ws = client.get("/api/workspace").json()
    assert len(ws["vertices_mm"]) == 6
    far = ws["radius_mm"] * 1.3  # outside the hexagon in every direction
    r = client.post("/api/target", json={"x_mm": far, "y_mm": 0})
    assert r.status_code == 200
    st = settle(client)
    assert st["clamped"] is True and st["stick"] is None
    # Fig. 25: the outlier goes onto the hexagon along the line to the origin.
    assert st["reached_mm"][1] == pytest.approx(0.0, abs=1e-3)
    assert 0 < st["reached_mm"][0] < far


def test_estop_vents_and_reset_recentres(client):
    client.post("/api/stick", json={"x": 0, "y": 500})
    wait_for(lambda: max(state(client)["measured_kpa"]) > 200)
    r = client.post("/api/estop")
    assert r.status_code == 200
    st = settle(client)
    assert st["estop"] is True and st["pressures_kpa"] == [0.0, 0.0, 0.0]
    assert st["vent_reason"] == "operator"
    # The simulator vents with its 20 ms time constant.
    wait_for(lambda: max(state(client)["measured_kpa"]) < 1.0)
    # While E-stopped, stick commands are taken but nothing is pressurized.
    client.post("/api/stick", json={"x": 500, "y": 0})
    assert settle(client)["pressures_kpa"] == [0.0, 0.0, 0.0]
    r = client.post("/api/reset")
    assert r.status_code == 200
    st = settle(client)
    assert st["estop"] is False and st["vent_reason"] is None
    assert st["target_mm"] == [0.0, 0.0]  # recentred, the tip does not jump back


@pytest.mark.parametrize("body, reason", [
    ({"x": 513, "y": 0}, "less than or equal to 512"),
    ({"x": -513, "y": 0}, "greater than or equal to -512"),
    ({"x": 1.5, "y": 0}, "valid integer"),
    ({"x": "3", "y": 0}, "valid integer"),
    ({"x": True, "y": 0}, "valid integer"),
    ({"x": None, "y": 0}, "valid integer"),
    ({"x": 3}, "y: Field required"),
    ({"x": 3, "y": 0, "z": 1}, "z: Extra inputs are not permitted"),
    ({"x": 3, "y": 0, "t_ms": -1}, "t_ms"),
    ([1, 2], "valid dictionary"),
])
def test_bad_stick_is_422_and_changes_nothing(client, body, reason):
    client.post("/api/stick", json={"x": 100, "y": 100})
    before = settle(client)
    r = client.post("/api/stick", json=body)
    assert r.status_code == 422
    assert reason in r.json()["detail"]
    after = settle(client)
    assert after["stick"] == before["stick"] == [100, 100]
    assert after["target_mm"] == before["target_mm"]


@pytest.mark.parametrize("raw, reason", [
    (b'{"x_mm": NaN, "y_mm": 1}', "finite number"),
    (b'{"x_mm": Infinity, "y_mm": 1}', "finite number"),
    (b'{"x_mm": "1", "y_mm": 1}', "valid number"),
    (b'{"x_mm": 60, "y_mm": 1}', "target x_mm = 60 mm is out of range; allowed [-50, 50] mm"),
    (b'{"x_mm": 1, "y_mm": -50.5}', "target y_mm = -50.5 mm is out of range"),
    (b'{"x_mm": 1}', "y_mm: Field required"),
    (b'not json', "JSON"),
])
def test_bad_target_is_422_and_changes_nothing(client, raw, reason):
    client.post("/api/target", json={"x_mm": 3.0, "y_mm": -2.0})
    before = settle(client)
    r = client.post("/api/target", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert reason in r.json()["detail"]
    after = settle(client)
    assert after["target_mm"] == before["target_mm"] == [3.0, -2.0]


def test_replay_controls_are_refused_live(client):
    r = client.post("/api/replay", json={"action": "pause"})
    assert r.status_code == 409 and "live session" in r.json()["detail"]
    r = client.post("/api/replay", json={"action": "rewind"})
    assert r.status_code == 422


def test_config_stats_page_and_static(client):
    cfg = client.get("/api/config").json()
    assert cfg["mode"] == "live" and cfg["design"]["max_pressure_kpa"] == MAX_KPA
    assert cfg["design"]["muscle_angles_deg"] == pytest.approx([307.5, 219.0, 75.0])  # sec. 4
    client.post("/api/stick", json={"x": 10, "y": 20, "t_ms": time.time() * 1e3})
    settle(client)
    stats = client.get("/api/stats").json()
    assert stats["session"]["steps"] > 0
    assert stats["session"]["stick_event_to_setpoint"]["n"] >= 1
    assert stats["session"]["loop"]["rate_hz"] == 200.0
    page = client.get("/")
    assert page.status_code == 200 and "softcath" in page.text
    assert "default-src 'self'" in page.headers["content-security-policy"]
    for name in ("app.js", "view3d.js", "front.js", "stick.js", "gauges.js", "style.css"):
        assert client.get(f"/static/{name}").status_code == 200
    assert client.get("/static/nothing.js").status_code == 404


def test_websocket_streams_state_and_takes_commands(client):
    with client.websocket_connect("/ws") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["config"]["mode"] == "live"
        assert len(hello["workspace"]["vertices_mm"]) == 6
        frames = [ws.receive_json() for _ in range(3)]
        assert [f["type"] for f in frames] == ["state"] * 3
        assert frames[1]["frame"] > frames[0]["frame"]
        ws.send_json({"type": "stick", "x": -300, "y": 0, "id": 7})
        reply = next(m for m in iter(ws.receive_json, None) if m["type"] != "state")
        assert reply == {"type": "ack", "id": 7, "command": "stick"}
        m = next(m for m in iter(ws.receive_json, None)
                 if m["type"] == "state" and m["stick"] == [-300, 0])
        assert m["target_mm"][0] < 0
        for bad, status, text in [
            ({"type": "stick", "x": 9999, "y": 0}, 422, "less than or equal to 512"),
            ({"type": "target", "x_mm": 1}, 422, "y_mm: Field required"),
            ({"type": "launch"}, 422, "unknown command type 'launch'"),
            ({"x": 1}, 422, "string 'type'"),
            ({"type": "replay", "action": "play"}, 409, "live session"),
        ]:
            ws.send_json(bad)
            err = next(m for m in iter(ws.receive_json, None) if m["type"] != "state")
            assert err["type"] == "error" and err["status"] == status and text in err["detail"]
        ws.send_text("{nope")
        err = next(m for m in iter(ws.receive_json, None) if m["type"] != "state")
        assert err["status"] == 422 and "not valid JSON" in err["detail"]
        ws.send_json({"type": "ping", "t_ms": 12.5})
        pong = next(m for m in iter(ws.receive_json, None) if m["type"] == "pong")
        assert pong["t_ms"] == 12.5
        # The stick did not move on any bad message.
        assert state(client)["stick"] == [-300, 0]
        ws.send_json({"type": "estop"})
        wait_for(lambda: state(client)["estop"])


# ---------------------------------------------------------------------- access

def test_token_required_everywhere():
    token = "s3cret-token"
    session = make_session(silence_s=30.0)
    with TestClient(create_app(session, token=token)) as c:
        for path in ("/", "/static/app.js", "/api/state", "/api/config", "/api/workspace"):
            r = c.get(path)
            assert r.status_code == 401, path
            assert "token" in r.json()["detail"]
        assert c.post("/api/stick", json={"x": 1, "y": 1}).status_code == 401
        assert c.post("/api/estop").status_code == 401
        bad = {"Authorization": "Bearer wrong-token"}
        assert c.get("/api/state", headers=bad).status_code == 401
        # The handshake is answered with HTTP 401 (the ASGI denial-response extension).
        with pytest.raises(WebSocketDenialResponse) as exc:
            with c.websocket_connect("/ws"):
                pass
        assert exc.value.status_code == 401
        with pytest.raises(WebSocketDenialResponse):
            with c.websocket_connect("/ws?token=wrong-token"):
                pass
        good = {"Authorization": f"Bearer {token}"}
        assert c.get("/api/state", headers=good).status_code == 200
        assert c.get("/api/state", headers={"X-Softcath-Token": token}).status_code == 200
        # Opening the page with ?token= sets a cookie that the page's later requests carry.
        r = c.get(f"/?token={token}")
        assert r.status_code == 200 and "softcath_token" in r.headers["set-cookie"]
        assert "HttpOnly" in r.headers["set-cookie"]
        assert c.get("/static/app.js").status_code == 200  # the cookie jar has it now
        with c.websocket_connect("/ws") as ws:
            assert ws.receive_json()["type"] == "hello"
    with pytest.raises(InputError, match="at least 8"):
        create_app(make_session(), token="short")


def test_other_sites_cannot_command():
    with TestClient(create_app(make_session(silence_s=30.0))) as c:
        evil = {"Origin": "http://evil.example"}
        r = c.post("/api/stick", json={"x": 500, "y": 0}, headers=evil)
        assert r.status_code == 403 and "another site" in r.json()["detail"]
        assert c.get("/api/state", headers=evil).status_code == 200  # reading is harmless
        with pytest.raises(WebSocketDenialResponse) as exc:
            with c.websocket_connect("/ws", headers=evil):
                pass
        assert exc.value.status_code == 403
        same = {"Origin": "http://testserver"}
        assert c.post("/api/stick", json={"x": 5, "y": 0}, headers=same).status_code == 200


def test_host_check_defeats_dns_rebinding():
    app = create_app(make_session(), allowed_hosts=["127.0.0.1", "localhost"])
    with TestClient(app, base_url="http://127.0.0.1") as c:
        assert c.get("/api/config").status_code == 200
        assert c.get("/api/config", headers={"Host": "attacker.example"}).status_code == 400


# ---------------------------------------------------------------------- silence

def test_vent_on_silence():
    # A 1 s silence time (the default) and heartbeats every 0.1 s leave a margin
    # for a busy machine that stalls the test for a few hundred milliseconds.
    session = make_session(silence_s=1.0)
    with TestClient(create_app(session)) as c:
        wait_for(lambda: state(c)["step"] >= 0)
        # Nobody has commanded anything: there is nothing to vent, no E-stop.
        time.sleep(0.5)
        assert state(c)["estop"] is False
        c.post("/api/stick", json={"x": 300, "y": 300})
        wait_for(lambda: max(state(c)["pressures_kpa"]) > 100)
        # Heartbeats alone keep it alive past the silence time.
        for _ in range(15):
            time.sleep(0.1)
            assert c.post("/api/heartbeat").status_code == 200
        assert state(c)["estop"] is False and max(state(c)["pressures_kpa"]) > 100
        # Then the page goes quiet: set-points go to zero within the silence time.
        st = wait_for(lambda: (s := state(c))["estop"] and s, timeout=5.0)
        assert st["vent_reason"] == "silence"
        assert settle(c)["pressures_kpa"] == [0.0, 0.0, 0.0]
        wait_for(lambda: max(state(c)["measured_kpa"]) < 1.0)
        assert session.stats()["silence_vents"] == 1
        c.post("/api/reset")
        assert settle(c)["estop"] is False


def test_silence_time_is_checked():
    with pytest.raises(InputError, match="silence_s = 0 s is out of range"):
        make_session(silence_s=0)
    with pytest.raises(InputError, match="silence_s = 61 s"):
        make_session(silence_s=61)
