"""The teleoperation server under attack and bad luck, against a real ``softcath teleop``.

Each test here stands for a way the chain was broken: a huge body, a flood of
commands, a page of another site (``Origin: null``), malformed WebSocket
messages, a stopped or killed server, Ctrl-C to the whole process group, a
token in ``ps``. The timing figures (missed ticks under a 50 MB body or a
flood, keep-alive latency) are measured in ``benchmarks/soak_teleop.py
--attacks`` and ``softcath bench --only app``, not asserted here; these tests
assert what holds regardless of load (status codes, a loop that keeps
ticking with wide margins, messages that come back).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
httpx = pytest.importorskip("httpx", reason="needs httpx (the dev extra)")
websockets_sync = pytest.importorskip("websockets.sync.client",
                                      reason="needs websockets (the web extra)")

from support.app import real_chain_available, wait_for  # noqa: E402

#: A token with the characters that break a URL or a cookie when not encoded.
TOKEN = "s3cret&x#y;z =ok"


def _start_teleop(*args, env=None, new_session=False):
    why = real_chain_available()
    if why is not None:
        pytest.skip(f"the shipped chain needs forward kinematics: {why}")
    proc = subprocess.Popen([sys.executable, "-m", "softcath.cli", "teleop", "--port", "0",
                             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, **(env or {})}, start_new_session=new_session)
    line = proc.stdout.readline()
    if "http://" not in line:
        proc.kill()
        raise AssertionError(f"teleop did not start: {line!r} {proc.stderr.read()}")
    return proc, line[line.index("http://"):].split()[0]


def _stop(proc, sig=signal.SIGINT):
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    return out, err


class Teleop:
    def __init__(self, proc, url, record):
        self.proc, self.printed_url, self.record = proc, url, record
        self.base = url.split("?")[0]
        self.auth = {"Authorization": f"Bearer {TOKEN}"}
        self.http = httpx.Client(base_url=self.base, headers=self.auth, timeout=10)
        self.host = self.base.split("/")[2]

    def stats(self):
        return self.http.get("/api/stats").json()

    def ws(self, **kw):
        return websockets_sync.connect(f"ws://{self.host}/ws",
                                       additional_headers=self.auth, **kw)


@pytest.fixture(scope="module")
def teleop(tmp_path_factory):
    """One shipped server: token from the environment, a recording, the real loop."""
    record = tmp_path_factory.mktemp("safety") / "rec.db"
    proc, url = _start_teleop("--record", str(record), "--silence-s", "30",
                              env={"SOFTCATH_TOKEN": TOKEN})
    t = Teleop(proc, url, record)
    try:
        wait_for(lambda: t.http.get("/api/state").json()["step"] >= 0, timeout=60)
        yield t
    finally:
        t.http.close()
        out, err = _stop(proc)
        assert "Traceback" not in err, err


# ---------------------------------------------------------------------- the loop's own process

def test_loop_runs_in_its_own_process(teleop):
    cp = teleop.stats()["session"]["control_process"]
    assert cp["alive"] and cp["pid"] != teleop.proc.pid


def test_a_stopped_server_cannot_hold_the_loop(teleop):
    # SIGSTOP freezes the server process for 1 s (200 ticks at 200 Hz). A loop in it
    # would miss all of them (skipped ticks count as missed); in its own process it
    # does not notice. 100 is a wide margin for a busy machine.
    before = teleop.stats()["session"]["loop"]
    os.kill(teleop.proc.pid, signal.SIGSTOP)
    try:
        time.sleep(1.0)
    finally:
        os.kill(teleop.proc.pid, signal.SIGCONT)
    after = teleop.stats()["session"]["loop"]
    assert after["steps"] - before["steps"] >= 100
    assert after["missed"] - before["missed"] < 100, (before, after)


# ---------------------------------------------------------------------- bodies

def _raw(teleop, request: bytes) -> bytes:
    host, port = teleop.host.split(":")
    with socket.create_connection((host, int(port)), timeout=10) as s:
        s.sendall(request)
        s.shutdown(socket.SHUT_WR)
        data = b""
        while chunk := s.recv(65536):
            data += chunk
    return data


def test_a_large_body_is_refused_unread(teleop):
    # Declares 50 MB and sends none of it: the answer comes before the body would.
    head = (f"POST /api/stick HTTP/1.1\r\nHost: {teleop.host}\r\n"
            f"Authorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
            "Content-Length: 50000000\r\n\r\n").encode()
    reply = _raw(teleop, head + b'{"x": 1')
    assert reply.startswith(b"HTTP/1.1 413"), reply[:200]
    # A chunked body without a length is read only up to the limit.
    chunk = b"x" * 3000
    body = b"".join(b"%x\r\n%s\r\n" % (len(chunk), chunk) for _ in range(4)) + b"0\r\n\r\n"
    head = (f"POST /api/stick HTTP/1.1\r\nHost: {teleop.host}\r\n"
            f"Authorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
            "Transfer-Encoding: chunked\r\n\r\n").encode()
    assert _raw(teleop, head + body).startswith(b"HTTP/1.1 413")
    # Within the limit it is served as before.
    r = teleop.http.post("/api/stick", json={"x": 0, "y": 0})
    assert r.status_code == 200


def test_a_lone_surrogate_and_bad_bytes_get_422(teleop):
    # A lone surrogate is valid JSON but not UTF-8 text: echoing it broke the reply (500).
    for body, status in ((b'{"x": "\\ud800", "y": 0}', 422),
                         (b'{"\\ud800": 1, "x": 0, "y": 0}', 422),
                         (b'{"x": 1, "y": "\xff\xfe"}', 400)):  # not UTF-8: not JSON at all
        r = teleop.http.post("/api/stick", content=body,
                             headers={"Content-Type": "application/json"})
        assert r.status_code == status, (body, r.status_code, r.text[:200])
        r.json()  # a JSON answer, not an error page


def test_a_refused_value_is_echoed_only_in_part(teleop):
    big = "9" * 3000
    r = teleop.http.post("/api/stick", content=f'{{"x": "{big}", "y": 0}}',
                         headers={"Content-Type": "application/json"})
    assert r.status_code == 422 and len(r.content) < 1500, len(r.content)
    with teleop.ws() as ws:
        json.loads(ws.recv())  # hello
        ws.send(json.dumps({"type": "stick", "x": "y" * 15000, "y": 0}))
        reply = _next_reply(ws)
        assert reply["status"] == 422 and len(json.dumps(reply)) < 1500


def test_the_api_docs_load_nothing_from_outside(teleop):
    assert teleop.http.get("/api/docs").status_code == 404
    assert teleop.http.get("/api/openapi.json").status_code == 200


# ---------------------------------------------------------------------- rate limit

def test_commands_are_rate_limited_per_client_but_never_the_estop(teleop):
    # 1000 heartbeats pipelined on one connection: the server answers them back to back.
    # The bucket holds 50 and refills at 250 a second (server.COMMAND_BURST and
    # COMMAND_RATE_HZ): never more than that is answered with 200, and whenever 1000
    # arrive faster than it allows (answering them takes under 3.8 s), one is refused
    # with 429 and the connection closed. (A server slower than 250 a second, as on a
    # starved machine, answers every one within the limit: nothing to refuse then.)
    one = (f"POST /api/heartbeat HTTP/1.1\r\nHost: {teleop.host}\r\n"
           f"Authorization: Bearer {TOKEN}\r\nContent-Length: 0\r\n\r\n").encode()
    t0 = time.monotonic()
    reply = _raw(teleop, one * 1000)
    elapsed = time.monotonic() - t0
    ok = reply.count(b"HTTP/1.1 200")
    assert ok <= 50 + 250 * elapsed + 5, (ok, elapsed)
    if 1000 > 50 + 250 * elapsed + 5:
        assert b"HTTP/1.1 429" in reply and b"retry-after" in reply.lower(), (ok, elapsed)
    assert all(teleop.http.post("/api/estop").status_code == 200 for _ in range(60))
    assert teleop.http.get("/api/state").json()["estop"] is True
    wait_for(lambda: teleop.http.post("/api/reset").status_code == 200, timeout=5)


def test_a_flooding_websocket_client_keeps_its_last_position(teleop):
    with teleop.ws() as ws:
        json.loads(ws.recv())  # hello
        for i in range(600):  # far faster than 250 a second
            ws.send(json.dumps({"type": "stick", "x": (i * 7) % 400, "y": 0}))
        ws.send(json.dumps({"type": "stick", "x": -123, "y": 45}))
        # The last one sent is the one the loop ends up with (it waited its turn).
        wait_for(lambda: teleop.http.get("/api/state").json()["stick"] == [-123, 45],
                 timeout=10)
        ws.send(json.dumps({"type": "ping", "id": "alive"}))
        assert _next_reply(ws, "pong")["id"] == "alive"
    teleop.http.post("/api/stick", json={"x": 0, "y": 0})


# ---------------------------------------------------------------------- other sites

@pytest.mark.parametrize("origin", ["null", "http://evil.example", "file://"])
def test_a_foreign_or_null_origin_cannot_command(teleop, origin):
    for path in ("/api/reset", "/api/stick", "/api/estop"):
        r = teleop.http.post(path, json={"x": 0, "y": 0} if path == "/api/stick" else None,
                             headers={"Origin": origin})
        assert r.status_code == 403, (path, origin, r.status_code)
    from websockets.exceptions import InvalidStatus

    with pytest.raises(InvalidStatus) as info:
        with websockets_sync.connect(f"ws://{teleop.host}/ws", origin=origin,
                                     additional_headers=teleop.auth):
            pass
    assert info.value.response.status_code == 403
    # The page's own origin still works.
    r = teleop.http.post("/api/heartbeat", headers={"Origin": f"http://{teleop.host}"})
    assert r.status_code in (200, 429)


# ---------------------------------------------------------------------- WebSocket messages

def _next_reply(ws, kind=("error",)):
    kinds = (kind,) if isinstance(kind, str) else kind
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        msg = json.loads(ws.recv(timeout=10))
        if msg["type"] in kinds:
            return msg
    raise AssertionError(f"no {kinds} message")


@pytest.mark.parametrize("text", [
    '{"type": "ping", "t_ms": NaN}',
    '{"type": "stick", "x": 1, "y": 1, "id": NaN}',
    '{"type": "target", "x_mm": Infinity, "y_mm": 0}',
    '{"type": "stick", "x": -Infinity, "y": 0}',
    '{"type": "ping", "id": {"a": [1, 2]}}',
    "[" * 100_000 + "]" * 100_000,
    '{"type": "stick", "x": ' + "[" * 5000 + "]" * 5000 + ', "y": 0}',
    '{"type": ["stick"]}',
    "not json",
])
def test_bad_websocket_messages_get_an_error_and_the_link_lives(teleop, text):
    with teleop.ws() as ws:
        json.loads(ws.recv())  # hello
        ws.send(text)
        reply = _next_reply(ws)
        assert reply["status"] == 422, reply
        ws.send(b"\x00\x01binary")
        assert "binary" in _next_reply(ws)["detail"]
        ws.send(json.dumps({"type": "ping", "id": 7, "t_ms": 1.5}))
        pong = _next_reply(ws, "pong")
        assert pong["id"] == 7 and pong["t_ms"] == 1.5
    assert teleop.http.get("/api/state").json()["step"] >= 0


def test_websocket_connections_are_bounded(teleop):
    import contextlib

    from websockets.exceptions import ConnectionClosed

    from softcath.app.server import MAX_WS_CLIENTS

    with contextlib.ExitStack() as stack:
        for _ in range(MAX_WS_CLIENTS):
            ws = stack.enter_context(teleop.ws())
            json.loads(ws.recv(timeout=10))  # hello: served
        with teleop.ws() as extra:
            with pytest.raises(ConnectionClosed) as info:
                extra.recv(timeout=10)
            assert info.value.rcvd is not None and info.value.rcvd.code == 1013
    with teleop.ws() as ws:  # a place again once they have gone
        wait_for(lambda: json.loads(ws.recv(timeout=10))["type"] in ("hello", "state"))


def test_an_oversized_websocket_message_closes_only_that_connection(teleop):
    from websockets.exceptions import ConnectionClosed

    with teleop.ws() as ws:
        json.loads(ws.recv())
        ws.send("[" * 300_000)  # over the 256 KiB message limit: closed with 1009
        with pytest.raises(ConnectionClosed) as info:
            while True:
                ws.recv(timeout=10)
        assert info.value.rcvd is not None and info.value.rcvd.code == 1009
    assert teleop.http.get("/api/state").json()["step"] >= 0


# ---------------------------------------------------------------------- the token

def test_the_token_comes_from_the_environment_and_is_encoded(teleop):
    cmdline = Path(f"/proc/{teleop.proc.pid}/cmdline").read_bytes()
    assert TOKEN.encode() not in cmdline  # not visible in ps
    # The printed address carries the token encoded; opened as is, it sets the cookie.
    assert "%26" in teleop.printed_url and "#" not in teleop.printed_url
    with httpx.Client() as browser:
        r = browser.get(teleop.printed_url)
        assert r.status_code == 200
        assert browser.get(teleop.base + "api/state").status_code == 200  # by the cookie
        assert browser.post(teleop.base + "api/heartbeat").status_code in (200, 429)
    assert httpx.get(teleop.base + "api/state").status_code == 401


def test_the_token_from_a_file(tmp_path):
    path = tmp_path / "token"
    path.write_text(TOKEN + "\n")
    proc, url = _start_teleop("--token-file", str(path))
    try:
        base = url.split("?")[0]
        assert httpx.get(base + "api/config").status_code == 401
        r = httpx.get(base + "api/config", headers={"Authorization": f"Bearer {TOKEN}"})
        assert r.status_code == 200
    finally:
        out, err = _stop(proc)
    assert proc.returncode == 0 and "Traceback" not in err, err


# ---------------------------------------------------------------------- files

def test_the_recording_is_not_readable_by_others(teleop):
    mode = stat.S_IMODE(teleop.record.stat().st_mode)
    assert mode & 0o007 == 0, oct(mode)


# ---------------------------------------------------------------------- ends

def test_a_killed_server_leaves_the_device_vented(tmp_path):
    db = tmp_path / "killed.db"
    proc, url = _start_teleop("--record", str(db), "--silence-s", "30")
    try:
        wait_for(lambda: httpx.get(url + "api/state").json()["step"] >= 0, timeout=60)
        child = httpx.get(url + "api/stats").json()["session"]["control_process"]["pid"]
        httpx.post(url + "api/stick", json={"x": 0, "y": 400})
        wait_for(lambda: max(httpx.get(url + "api/state").json()["measured_kpa"]) > 100,
                 timeout=20)
        proc.kill()
        proc.communicate(timeout=10)
        # The control process sees its server go and vents, stops and closes by itself.
        wait_for(lambda: not Path(f"/proc/{child}").exists()
                 or "Z" in Path(f"/proc/{child}/stat").read_text().rsplit(")", 1)[1][:3],
                 timeout=30, interval=0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
    from softcath.store import Recording

    with Recording(db) as rec:
        t = rec.steps(backbone=False)
    assert t.estop[-1], "the last recorded step is not vented"


def test_a_dead_control_process_is_shown_not_hidden():
    proc, url = _start_teleop()
    try:
        child = httpx.get(url + "api/stats").json()["session"]["control_process"]["pid"]
        os.kill(child, signal.SIGKILL)
        # The page sees the loop gone (no fresh state), not a green link.
        st = wait_for(lambda: (s := httpx.get(url + "api/state").json())["link"] == "lost"
                      and s, timeout=10)
        assert "loop_stopped" in st["flags"]
        r = httpx.post(url + "api/estop")
        assert r.status_code == 503 and "control process" in r.json()["detail"]
        assert httpx.get(url + "api/stats").json()["session"]["control_process"]["alive"] \
            is False
    finally:
        out, err = _stop(proc)
    assert "Traceback" not in err, err
    assert "control process ended" in out


@pytest.mark.parametrize("wait_s", [0.0, 1.5])
def test_ctrl_c_to_the_process_group_exits_quietly(wait_s):
    # A terminal's Ctrl-C goes to every process of the foreground group: the server,
    # the control process and the pose process.
    proc, url = _start_teleop(new_session=True)
    try:
        time.sleep(wait_s)
        os.killpg(proc.pid, signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "loop steps" in out


# ---------------------------------------------------------------------- the session itself
# In-process sessions on the real loop (support.app), with a back-end that fails the way
# a wire or a firmware can: these rules live in the session, whichever process runs it.

class _FlakyEstop:
    """The simulator, but its first ``fail`` E-stops raise (a corrupted frame, a lost link);
    with ``confirm=False`` it takes the E-stop without reporting it (a firmware that has
    not confirmed yet), and it reports set-points of its own."""

    def __init__(self, fail=0, confirm=True, reported_pa=None):
        from softcath import PAPER_PROTOTYPE
        from softcath.hardware import FirstOrderBackend

        self.inner = FirstOrderBackend(PAPER_PROTOTYPE, time_constant_s=0.02)
        self.fail, self.confirm, self.reported_pa = fail, confirm, reported_pa
        self.estops = 0

    def make(self):
        from softcath.hardware.backend import BackendState, PressureBackend

        outer = self

        class Backend(PressureBackend):
            name = "flaky"

            def set_pressures(self, p):
                return outer.inner.set_pressures(p)

            def read(self):
                st = outer.inner.read()
                sp = st.setpoints_pa if outer.reported_pa is None else outer.reported_pa
                return BackendState(time_s=st.time_s, setpoints_pa=sp,
                                    measured_pa=st.measured_pa,
                                    estop=st.estop and outer.confirm)

            def estop(self):
                outer.estops += 1
                if outer.estops <= outer.fail:
                    from softcath.errors import BackendError

                    raise BackendError("E-stop frame not acknowledged")
                outer.inner.estop()

            def reset(self):
                outer.inner.reset()

        return Backend(outer.inner.design)


def test_the_silence_watchdog_survives_a_failing_estop_and_vents_again_after_reset():
    from support.app import make_session

    flaky = _FlakyEstop(fail=2)
    s = make_session(backend=flaky.make(), silence_s=0.2)
    s.start()
    try:
        s.stick(0, 300)  # arms the rule; then silence
        st = wait_for(lambda: s.stats()["silence_vents"] == 1 and s.stats(), timeout=10)
        assert st["silence_vent_errors"] == 2  # two failed tries, kept trying, then vented
        assert "not acknowledged" in st["silence_last_error"]
        wait_for(lambda: s.state()["estop"], timeout=5)
        s.reset()
        s.stick(0, 300)  # a second client death, after the reset
        wait_for(lambda: s.stats()["silence_vents"] == 2, timeout=10)
        wait_for(lambda: s.state()["estop"] and s.state()["vent_reason"] == "silence",
                 timeout=5)
    finally:
        s.stop()


def test_stick_commands_during_an_estop_are_not_timed():
    from support.app import make_session

    s = make_session()
    s.start()
    try:
        s.estop()
        for i in range(20):
            s.stick(10 * i, 0, t_ms=time.time() * 1e3)
            time.sleep(0.01)
        wait_for(lambda: s.stats()["steps"] > 40)
        assert s.stats()["stick_event_to_setpoint"]["n"] == 0
        s.reset()
        s.stick(200, 0, t_ms=time.time() * 1e3)
        wait_for(lambda: s.stats()["stick_event_to_setpoint"]["n"] == 1, timeout=5)
    finally:
        s.stop()


def test_the_page_shows_what_the_backend_reports():
    import numpy as np

    from support.app import make_session

    flaky = _FlakyEstop(confirm=False, reported_pa=np.array([111e3, 0.0, 0.0]))
    s = make_session(backend=flaky.make())
    s.start()
    try:
        s.stick(0, 300)
        wait_for(lambda: s.state()["sent_kpa"][1] > 0)
        st = s.state()
        assert st["pressures_kpa"] == [111.0, 0.0, 0.0]  # the back-end's, not the host's
        s.estop()
        st = wait_for(lambda: (x := s.state())["estop_pending"] and x, timeout=5)
        # Asked for, not confirmed: the page must not say "vented".
        assert st["estop"] is False and st["sent_kpa"] == [0.0, 0.0, 0.0]
        flaky.confirm = True
        wait_for(lambda: s.state()["estop"] and not s.state()["estop_pending"], timeout=5)
    finally:
        s.stop()


# ---------------------------------------------------------------------- small parts

def test_the_listening_socket_sets_tcp_nodelay():
    # Without it every keep-alive reply waited ~40 ms for the client's delayed ACK.
    from softcath.app.server import bind_socket

    sock = bind_socket("127.0.0.1", 0)
    try:
        assert sock.proto == socket.IPPROTO_TCP  # asyncio sets NODELAY only on these
        assert sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
        client = socket.create_connection(sock.getsockname(), timeout=5)
        accepted, _ = sock.accept()
        with client, accepted:
            assert accepted.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
    finally:
        sock.close()


def test_the_printed_address_encodes_the_token():
    from urllib.parse import parse_qs, urlsplit

    from softcath.app.server import bind_socket, url_of

    sock = bind_socket("127.0.0.1", 0)
    try:
        url = url_of(sock, "127.0.0.1", TOKEN)
    finally:
        sock.close()
    parts = urlsplit(url)
    assert parts.fragment == "" and parse_qs(parts.query) == {"token": [TOKEN]}


def test_every_session_is_what_the_server_needs():
    # create_app takes a Session (a Protocol): the live session, the same in its own
    # process, and a replay all have every member of it.
    from softcath.app.control_process import SessionProcess
    from softcath.app.replay import ReplaySession
    from softcath.app.session import Session, TeleopSession

    members = [m for m in vars(Session) if not m.startswith("_")]
    assert {"state", "stick", "estop", "reset", "heartbeat"} <= set(members)
    for cls in (TeleopSession, SessionProcess, ReplaySession):
        missing = [m for m in members if m != "mode" and not callable(getattr(cls, m, None))]
        assert not missing and isinstance(getattr(cls, "mode", None), str), (cls, missing)
