"""The closed loop through the web API: the toggle, its refusal, the camera image, a click.

A live session with the closed loop (``softcath teleop --closed-loop``'s
session, in this process): the real control loop on the first-order
pneumatics, the shipped inverse kinematics, and the simulated endoscope
camera of a device drawn 15 % away from the design (seed 0), rendered in
its own process.
"""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from fastapi.testclient import TestClient

from softcath import PAPER_PROTOTYPE
from softcath.app.closed_loop import ClosedLoopSpec
from softcath.app.server import create_app
from softcath.app.session import TeleopSession
from softcath.hardware import FirstOrderBackend
from support.app import make_session, wait_for

#: A loaded shared machine renders slowly; these only bound a wait, they time nothing.
WAIT_S = 90.0


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    from softcath.store import Recorder

    path = tmp_path_factory.mktemp("rec") / "closed.db"
    recorder = Recorder(path, backend="sim", rate_hz=200.0, design=PAPER_PROTOTYPE)
    session = TeleopSession(PAPER_PROTOTYPE, FirstOrderBackend(PAPER_PROTOTYPE, 0.05),
                            backend_name="sim", silence_s=30.0, recorder=recorder,
                            closed_loop=ClosedLoopSpec(closed=False),
                            loop_kwargs={"pose": "slack"})
    with TestClient(create_app(session)) as c:
        wait_for(lambda: c.get("/api/state").json()["servo"]["frames"] > 0, WAIT_S)
        c.session, c.recording = session, path
        yield c


def state(c):
    return c.get("/api/state").json()


def test_the_toggle_is_refused_without_a_camera():
    with TestClient(create_app(make_session(silence_s=30.0))) as c:
        wait_for(lambda: state(c)["step"] >= 0)
        r = c.post("/api/closed-loop", json={"on": True})
        assert r.status_code == 409
        assert "--closed-loop" in r.json()["detail"]
        assert c.post("/api/camera/target", json={"u_px": 10.0, "v_px": 10.0}).status_code == 409
        assert c.get("/api/camera.jpg").status_code == 404
        assert c.get("/api/config").json()["camera"] is None
        assert state(c)["servo"] is None
        assert c.post("/api/closed-loop", json={"on": "yes"}).status_code == 422
        with c.websocket_connect("/ws") as ws:
            assert ws.receive_json()["type"] == "hello"
            ws.send_json({"type": "closed_loop", "on": True})
            while (msg := ws.receive_json())["type"] != "error":
                pass
            assert msg["status"] == 409 and msg["command"] == "closed_loop"


def test_the_camera_image_is_served_with_what_is_drawn_on_it(live):
    import cv2

    cfg = live.get("/api/config").json()["camera"]
    assert cfg["image_size_px"] == [320, 320] and cfg["fps"] == 30.0
    assert cfg["device"]["mismatch_pct"] == 15.0 and cfg["device"]["seed"] == 0
    r = live.get("/api/camera.jpg")
    assert r.status_code == 200 and r.headers["content-type"] == "image/jpeg"
    assert r.headers["cache-control"] == "no-store"
    image = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (320, 320, 3)
    meta = json.loads(r.headers["x-softcath-camera"])
    assert isinstance(meta["frame"], int) and meta["image_size_px"] == [320, 320]
    u, v = meta["marker_px"]
    # the mark drawn there is red: R well above G and B around the found centre
    patch = image[int(v) - 2:int(v) + 3, int(u) - 2:int(u) + 3].astype(int)
    assert np.mean(patch[..., 2] - np.maximum(patch[..., 0], patch[..., 1])) > 50


def test_close_the_loop_click_a_target_lose_the_mark_and_open_it_again(live):
    c, session = live, live.session
    assert c.post("/api/target", json={"x_mm": 6.0, "y_mm": -3.0}).status_code == 200
    wait_for(lambda: state(c)["measured_tip_mm"][0] is not None, WAIT_S)
    assert c.post("/api/closed-loop", json={"on": True}).status_code == 200
    wait_for(lambda: state(c)["servo"]["closed_loop"] is True, WAIT_S)
    # a click on the camera image where the target (-5, 4) mm is seen
    u, v = session.servo.target_to_pixel([-5e-3, 4e-3])
    assert c.post("/api/camera/target", json={"u_px": u, "v_px": v}).status_code == 200
    wait_for(lambda: np.allclose(state(c)["target_mm"], [-5.0, 4.0], atol=0.01), WAIT_S)
    # the controller chooses the set-points (that it takes the tip there is
    # test_app_closed_loop.py's, in simulated time: here the frame rate is the machine's)
    wait_for(lambda: any(f.startswith("servo_") for f in state(c)["flags"]), WAIT_S)
    # the E-stop overrides the controller: nothing but zeros while it stands
    assert c.post("/api/estop").status_code == 200
    st = wait_for(lambda: (s := state(c))["estop"] and s, WAIT_S)
    assert st["pressures_kpa"] == [0.0, 0.0, 0.0] and st["sent_kpa"] == [0.0, 0.0, 0.0]
    f0 = st["servo"]["frames"]
    wait_for(lambda: state(c)["servo"]["frames"] >= f0 + 3, WAIT_S)
    assert state(c)["sent_kpa"] == [0.0, 0.0, 0.0]
    assert c.post("/api/reset").status_code == 200  # the target back at the centre
    wait_for(lambda: not state(c)["estop"], WAIT_S)
    assert state(c)["servo"]["closed_loop"] is True  # still closed, from the vented muscles
    f1 = state(c)["servo"]["frames"]
    assert c.post("/api/camera/target", json={"u_px": u, "v_px": v}).status_code == 200
    wait_for(lambda: state(c)["measured_tip_mm"][0] is not None, WAIT_S)
    # The controller has taken the target over (a few frames after the reset's handover)
    # and sees the tip: a mark lost from now on is lost at an unmoved target. (On a busy
    # machine late frames count as lost ones, camera_slow; a target that arrives during
    # such a run is a moved target, which the controller rightly follows open loop.)
    ctl = session.servo.controller
    wait_for(lambda: (s := state(c))["servo"]["frames"] >= f1 + 3
             and s["servo"]["mode"] == "closed_loop"
             and np.allclose(ctl.target, [-5e-3, 4e-3], atol=1e-5), WAIT_S)
    # the mark hidden: the page and the record say so, the set-points hold
    session.servo.hide_marker(3.0)
    # (the servo block is the camera thread's latest frame; the flags are the latest 200 Hz
    # step's, which takes that frame's flags up to one tick later: wait for both)
    st = wait_for(lambda: (s := state(c))["servo"]["tracking"] == "lost"
                  and "tracking_lost" in s["flags"] and s, WAIT_S)
    assert st["measured_tip_mm"] == [None, None]
    assert st["servo"]["mode"] == "hold"
    # it goes to the last set-points it sent while it saw the tip (within its rate limit,
    # at most 0.2 s for 827 kPa) and stays there
    f0 = st["servo"]["frames"]
    wait_for(lambda: state(c)["servo"]["frames"] >= f0 + 8, WAIT_S)
    held = state(c)
    wait_for(lambda: state(c)["servo"]["frames"] >= held["servo"]["frames"] + 4, WAIT_S)
    later = state(c)
    if later["servo"]["tracking"] == "lost" and held["servo"]["tracking"] == "lost":
        assert later["sent_kpa"] == held["sent_kpa"]
    # seen again: back to closed loop
    wait_for(lambda: state(c)["servo"]["tracking"] == "ok", WAIT_S)
    # opened: the inverse kinematics' own set-points at once
    assert c.post("/api/closed-loop", json={"on": False}).status_code == 200
    wait_for(lambda: state(c)["servo"]["closed_loop"] is False, WAIT_S)
    ik = session.loop.solver.solve(session.loop.latest().target_m, "model", predict="tables")
    wait_for(lambda: np.allclose(state(c)["sent_kpa"], np.asarray(ik.pressures_pa) / 1e3,
                                 atol=0.02), WAIT_S)  # the state's kPa have 2 decimals
    # every step reached the recording: the measured tip's key does not break it
    rec = session.recorder
    wait_for(lambda: rec.stats()["rows_pending"] == 0, WAIT_S)
    assert rec.stats()["rows_unstorable"] == 0 and rec.stats()["rows_dropped"] == 0

    def recorded():
        with sqlite3.connect(c.recording) as db:
            lost = db.execute("SELECT COUNT(*) FROM steps WHERE flags LIKE "
                              "'%tracking_lost%' AND measured_tip_x_mm IS NULL AND "
                              "camera_tracking = 0").fetchone()[0]
            seen = db.execute("SELECT COUNT(*) FROM steps WHERE flags LIKE "
                              "'%servo_closed_loop%' AND measured_tip_x_mm IS NOT NULL AND "
                              "camera_tracking = 1").fetchone()[0]
            events = [r[0] for r in db.execute("SELECT detail FROM events WHERE kind = "
                                               "'closed_loop' ORDER BY id")]
        return lost, seen, events

    # events are committed with the next batch of steps
    lost, seen, events = wait_for(lambda: (r := recorded())[2] == ["on", "off"] and r, WAIT_S)
    # the steps closed on the camera carry its measured tip; the lost ones say so
    assert lost > 0 and seen > 0


def test_bad_clicks_are_refused_and_change_nothing(live):
    before = state(live)["target_mm"]
    r = live.post("/api/camera/target", json={"u_px": 400.0, "v_px": 10.0})
    assert r.status_code == 422 and "u_px" in r.json()["detail"]
    assert live.post("/api/camera/target", json={"u_px": 1.0}).status_code == 422
    assert state(live)["target_mm"] == before


def test_a_camera_that_dies_stops_the_loop_where_it_is_and_says_so(live):
    """Last of the live tests: it ends the shared session's camera."""
    c, session = live, live.session
    assert c.post("/api/closed-loop", json={"on": True}).status_code == 200
    wait_for(lambda: state(c)["servo"]["closed_loop"] is True, WAIT_S)
    session.servo._proc._proc.kill()  # the camera's process, as a crash would end it
    st = wait_for(lambda: (s := state(c))["servo"]["error"] and s, WAIT_S)
    assert "camera's process ended" in st["servo"]["error"]
    st = wait_for(lambda: (s := state(c))["step"] > st["step"] + 5 and s, WAIT_S)
    assert "camera_stopped" in st["flags"] and "tracking_lost" in st["flags"]
    held = st["sent_kpa"]
    wait_for(lambda: state(c)["step"] > st["step"] + 20, WAIT_S)
    assert state(c)["sent_kpa"] == held  # held, not chasing anything
    assert c.post("/api/estop").status_code == 200  # and the E-stop still vents
    wait_for(lambda: state(c)["sent_kpa"] == [0.0, 0.0, 0.0], WAIT_S)
    assert c.post("/api/reset").status_code == 200


# ---------------------------------------------------------------- the command

@pytest.mark.parametrize("argv, text", [
    (["--closed-loop", "--backend", "serial:/dev/ttyACM0"], "needs the sim or simavr"),
    (["--mismatch", "5"], "--mismatch needs --closed-loop"),
    (["--seed", "2"], "--seed needs --closed-loop"),
    (["--closed-loop", "--mismatch", "80"], "--mismatch = 80 % is out of range"),
    (["--closed-loop", "--camera-fps", "10"], "--camera-fps = 10 frames/s is out of range"),
    (["--closed-loop", "--image-hz", "100"], "--image-hz = 100 Hz is out of range"),
])
def test_bad_closed_loop_flags_exit_2_with_one_line(capsys, argv, text):
    from softcath.cli import main

    assert main(["teleop", "--port", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and "Traceback" not in err


def test_teleop_closed_loop_command_end_to_end():
    """The shipped chain: the control process, the camera's process, the page's API."""
    import signal
    import subprocess
    import sys

    import httpx

    cmd = [sys.executable, "-m", "softcath.cli", "teleop", "--port", "0", "--silence-s", "30",
           "--closed-loop", "--mismatch", "10", "--seed", "3", "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stdout.readline()
        assert "http://" in line, proc.stderr.read()
        url = line[line.index("http://"):].split()[0]
        cfg = httpx.get(url + "api/config").json()
        assert cfg["camera"]["device"]["mismatch_pct"] == 10.0
        assert cfg["camera"]["device"]["seed"] == 3
        wait_for(lambda: httpx.get(url + "api/camera.jpg").status_code == 200, WAIT_S)
        assert httpx.get(url + "api/state").json()["servo"]["closed_loop"] is True
        r = httpx.post(url + "api/closed-loop", json={"on": False})
        assert r.status_code == 200
        wait_for(lambda: httpx.get(url + "api/state").json()["servo"]["closed_loop"] is False,
                 WAIT_S)
        assert httpx.post(url + "api/closed-loop", json={"on": True}).status_code == 200
        assert httpx.post(url + "api/target", json={"x_mm": 5.0, "y_mm": 3.0}).status_code == 200
        # the measured tip reaches the page from the control process
        wait_for(lambda: httpx.post(url + "api/heartbeat").status_code == 200
                 and (s := httpx.get(url + "api/state").json())["measured_tip_mm"][0]
                 is not None and s["servo"]["closed_loop"] and s["target_mm"] == [5.0, 3.0],
                 WAIT_S, 0.1)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    summary = json.loads(out[out.index("{"):])
    assert summary["camera"]["frames"] > 0 and summary["camera"]["error"] is None


@pytest.mark.parametrize("backend_name, tau_s, lag_s", [
    # the first-order back-end lags by its own tau
    ("sim", 0.03, 0.03),
    # the firmware's plant meets a set-point within a frame (PLANT_LAG_S, docs/closed-loop.md)
    ("simavr", 0.05, None),
])
def test_the_controller_is_told_the_back_ends_own_lag(backend_name, tau_s, lag_s):
    from softcath.sim.closed_loop import PLANT_LAG_S

    session = TeleopSession(PAPER_PROTOTYPE, FirstOrderBackend(PAPER_PROTOTYPE, tau_s),
                            backend_name=backend_name, silence_s=30.0,
                            closed_loop=ClosedLoopSpec(closed=False),
                            loop_kwargs={"pose": "slack"})
    try:
        settings = session.servo.controller.settings
        expected = PLANT_LAG_S if lag_s is None else lag_s
        assert settings.lag_s == pytest.approx(expected)
        assert settings.lead_s == pytest.approx(expected)
    finally:
        session.stop()
