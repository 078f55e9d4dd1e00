"""``softcath teleop``, ``replay`` and ``export`` on the command line; a killed recording server."""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
httpx = pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from softcath.cli import main
from softcath.store import Recorder, Recording
from support.app import make_session, real_chain_available, wait_for

TESTS = Path(__file__).resolve().parent


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A small recording of the real loop (40 steps, one E-stop event)."""
    path = tmp_path_factory.mktemp("cli") / "rec.db"
    s = make_session()
    try:
        with Recorder(path, rate_hz=200.0, design=s.design) as rec:
            s.loop.set_stick(300, 0)
            for _ in range(40):
                rec.record(s.loop.step())
            rec.event("estop", "test")
    finally:
        s.stop()
    return path


def one_line_error(capsys, argv, text):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err and "Traceback" not in err
    return err


@pytest.mark.parametrize("argv, text", [
    (["teleop", "--host", "0.0.0.0"], "give --token"),
    (["teleop", "--host", "192.168.1.20", "--token", "abc"], "at least 8 characters"),
    (["teleop", "--token", "short"], "at least 8 characters"),
    (["teleop", "--backend", "nope"], "unknown back-end 'nope'"),
    (["teleop", "--port", "70000"], "--port 70000 is out of range"),
    (["teleop", "--rate-hz", "0"], "--rate-hz = 0 Hz is out of range"),
    (["teleop", "--silence-s", "-1"], "--silence-s = -1 s is out of range"),
    (["teleop", "--stream-hz", "1000"], "--stream-hz = 1000 Hz is out of range"),
    (["teleop", "--record", "/nonexistent/dir/r.db"], "does not exist"),
    (["teleop", "--realtime-priority", "100"], "--realtime-priority 100 is out of range"),
    (["teleop", "--token-file", "/nonexistent/t"], "cannot be read"),
    (["teleop", "--token-file", "/dev/null"], "is empty"),
    (["teleop", "--token-file", "/dev/null", "--token", "abcdefghij"], "not both"),
    (["replay", "/nonexistent/r.db"], "does not exist"),
    (["export", "/nonexistent/r.db", "--csv", "x.csv"], "does not exist"),
])
def test_bad_arguments_exit_2(capsys, argv, text):
    one_line_error(capsys, argv, text)


def test_port_in_use_exit_2(capsys):
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen(1)
    try:
        port = busy.getsockname()[1]
        one_line_error(capsys, ["teleop", "--port", str(port)],
                       f"cannot listen on 127.0.0.1:{port}")
    finally:
        busy.close()


def test_export_and_list(capsys, recording, tmp_path):
    out = tmp_path / "o.csv"
    assert main(["export", str(recording), "--csv", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["rows"] == 40 and data["csv"] == str(out)
    assert "set_r_kpa" in data["columns"] and "tip_x_mm" in data["columns"]
    assert out.read_text().count("\n") == 41  # header + 40 rows
    assert out.stat().st_mode & 0o007 == 0  # not for every user of the machine
    assert main(["export", str(recording), "--csv", str(out)]) == 0
    assert "rows" in capsys.readouterr().out
    assert main(["replay", str(recording), "--list", "--json"]) == 0
    sessions = json.loads(capsys.readouterr().out)["sessions"]
    assert len(sessions) == 1 and sessions[0]["steps"] == 40
    assert main(["replay", str(recording), "--list"]) == 0
    assert "steps" in capsys.readouterr().out
    one_line_error(capsys, ["export", str(recording), "--csv", str(out), "--session", "5"],
                   "has no session 5")


# ---------------------------------------------------------------------- killed server

_SERVER = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from support.app import make_session
    from softcath.app.server import bind_socket, create_app, serve, url_of
    from softcath.store import Recorder

    rec = Recorder({db!r}, backend="sim", rate_hz=200.0)
    session = make_session(recorder=rec, silence_s=60.0)
    sock = bind_socket("127.0.0.1", 0)
    print(url_of(sock, "127.0.0.1"), flush=True)
    serve(create_app(session), sock)
""")


def start(cmd):
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "http://" not in line:
        proc.kill()
        raise AssertionError(f"server did not start: {line!r} {proc.stderr.read()}")
    url = line[line.index("http://"):].split()[0]
    return proc, url


def test_recording_survives_kill_9(tmp_path):
    db = tmp_path / "crash.db"
    proc, url = start([sys.executable, "-c", _SERVER.format(tests=str(TESTS), db=str(db))])
    try:
        wait_for(lambda: httpx.get(url + "api/state").json()["step"] >= 0, timeout=30)
        httpx.post(url + "api/stick", json={"x": 250, "y": -100})
        # About two seconds of steps at 200 Hz.
        wait_for(lambda: httpx.get(url + "api/stats").json()["session"]["steps"] >= 400,
                 timeout=60)
        steps_before_kill = httpx.get(url + "api/stats").json()["session"]["steps"]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.stdout.close()
        proc.stderr.close()
    assert proc.returncode == -signal.SIGKILL
    conn = sqlite3.connect(db)
    assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    conn.close()
    with Recording(db) as rec:
        rows = rec.count()
        seq, _ = rec.index()
        t = rec.steps(backbone=False)
    # The bound: a crash loses at most the last second (200 steps at 200 Hz).
    assert rows >= steps_before_kill - 200, (rows, steps_before_kill)
    np.testing.assert_array_equal(seq, np.arange(rows))  # no hole, nothing half-written
    assert np.any(t.stick[:, 0] == 250)


# ---------------------------------------------------------------------- the shipped chain

def test_teleop_command_end_to_end(tmp_path):
    why = real_chain_available()
    if why is not None:
        pytest.skip(f"the shipped chain needs forward kinematics: {why}")
    db = tmp_path / "live.db"
    # The vent on silence has tests of its own; here a busy machine's slow requests must
    # not trip it while the tip is awaited.
    proc, url = start([sys.executable, "-m", "softcath.cli", "teleop", "--port", "0",
                       "--record", str(db), "--silence-s", "30"])
    try:
        assert url.startswith("http://127.0.0.1:")
        wait_for(lambda: httpx.get(url + "api/state").json()["step"] >= 0, timeout=60)
        assert httpx.post(url + "api/stick", json={"x": 0, "y": 400}).status_code == 200
        # The tip follows the measured pressures (forward kinematics of the real model).
        # A script must keep the silence rule quiet (docs/teleop.md): a heartbeat a poll.
        st = wait_for(lambda: httpx.post(url + "api/heartbeat").status_code == 200
                      and (s := httpx.get(url + "api/state").json())["tip_mm"][0]
                      is not None and math_hypot(s["tip_mm"]) > 1.0 and s, timeout=20,
                      interval=0.1)
        assert max(st["measured_kpa"]) > 100 and max(st["pressures_kpa"]) <= 827.0
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "loop steps" in out
    with Recording(db) as rec:
        assert rec.count() > 0


def math_hypot(tip):
    return float(np.hypot(tip[0], tip[1]))
