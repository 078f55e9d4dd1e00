"""The teleoperation page in a real browser (Debian's chromium driven by Playwright).

The server runs the real control loop on the simulator (tests/support/app.py).
Each test drives the page the way a person does (pointer drags, keys, a
gamepad) and checks what the page shows and what reached the back-end.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
httpx = pytest.importorskip("httpx", reason="needs httpx (the dev extra)")

from softcath import PAPER_PROTOTYPE
from softcath.app.session import TeleopSession
from softcath.hardware import FirstOrderBackend
from support.app import live_server, make_session, wait_for
from support.browser import Page, click_view

pytestmark = pytest.mark.browser

playwright = pytest.importorskip("playwright.sync_api")

GAMEPAD_SCRIPT = """
window.__pad = { axes: [0, 0, 0, 0],
                 buttons: Array.from({ length: 16 }, () => ({ pressed: false, value: 0 })) };
navigator.getGamepads = () => [{
  id: "Test pad (STANDARD GAMEPAD)", index: 0, connected: true, mapping: "standard",
  timestamp: performance.now(), axes: window.__pad.axes.slice(), buttons: window.__pad.buttons,
}];
"""


class LinkBackend(FirstOrderBackend):
    """The simulator with a link that a test can cut (``link_up = False``)."""

    link_up = True

    def read(self):
        return dataclasses.replace(super().read(), link_ok=self.link_up)


@pytest.fixture(scope="module")
def server():
    from support.loop import shared_solver

    backend = LinkBackend(PAPER_PROTOTYPE, time_constant_s=0.02)
    session = TeleopSession(PAPER_PROTOTYPE, backend, backend_name="sim", silence_s=5.0,
                            loop_kwargs={"solver": shared_solver(), "pose": "slack"})
    with live_server(session) as srv:
        srv.backend = backend
        yield srv


@pytest.fixture()
def page(browser, server):
    httpx.post(server.url + "api/reset")
    p = Page(browser, server.url)
    yield p
    p.close()
    httpx.post(server.url + "api/reset")


def drag_stick(p: Page, fx: float, fy: float, release=False):
    """Drag the on-screen stick from its centre to (fx, fy) of its box (0..1, y down)."""
    box = p.page.locator("#stick").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    p.page.mouse.move(cx, cy)
    p.page.mouse.down()
    p.page.mouse.move(box["x"] + box["width"] * fx, box["y"] + box["height"] * fy, steps=10)
    if release:
        p.page.mouse.up()


def gauge_values(p: Page):
    """(set, measured) kPa per muscle, as the gauges print them."""
    out = []
    for name in ("R", "G", "B"):
        g = p.page.locator(f'.gauge[data-muscle="{name}"]')
        out.append((float(g.locator(".set").inner_text()), float(g.locator(".meas").inner_text())))
    return out


def test_page_loads_only_from_the_server(page, server):
    page.wait("window.softcath.framesDrawn > 10")
    port = server.port
    allowed = (f"http://127.0.0.1:{port}/", f"ws://127.0.0.1:{port}/")
    outside = [u for u in page.requests if not u.startswith(allowed) and
               not u.startswith("data:")]
    assert outside == []
    assert any(u.endswith("/static/app.js") for u in page.requests)
    assert page.console_errors == []  # includes any content-security-policy violation
    assert page.page.title() == "softcath teleoperation"
    assert page.page.locator("#chip-backend").inner_text() == "back-end: sim"
    assert page.page.locator("#chip-link").inner_text() == "link: ok"
    assert page.page.locator("#banner").is_hidden()


def test_drag_stick_moves_pressures_and_3d_tip(page, server, tmp_path):
    page.wait("window.softcath.view.tipScreen !== null")
    tip0 = page.js("window.softcath.view.tipScreen")
    assert all(s == 0 for s, _ in gauge_values(page))
    drag_stick(page, 0.85, 0.25)  # right and up
    page.wait("Math.max(...window.softcath.state.measured_kpa) > 200")
    # Once the loop holds the page's last stick sample, the set-points stand still.
    page.wait("window.softcath.state.stick && "
              "window.softcath.state.stick[0] === window.softcath.lastSent[0] && "
              "window.softcath.state.stick[1] === window.softcath.lastSent[1]")
    page.wait("window.softcath.state.step > " + str(page.state()["step"] + 3))
    st = page.state()
    assert st["stick"][0] > 300 and st["stick"][1] > 200
    # What the server's back-end got is what the page shows.
    backend = server.backend.read()
    np.testing.assert_allclose(st["pressures_kpa"], backend.setpoints_pa / 1e3, atol=0.01)
    page.wait("window.softcath.state.step > " + str(st["step"] + 5))
    values = gauge_values(page)
    assert max(s for s, _ in values) > 200 and max(m for _, m in values) > 200
    assert "mm" in page.page.locator("#readout-tip").inner_text()
    tip_text = page.page.locator("#num-tip").inner_text()
    x_mm = float(tip_text.split(",")[0])
    assert x_mm > 1.0  # the tip went right (+x) in mm
    page.wait(f"Math.hypot(window.softcath.view.tipScreen[0] - {tip0[0]}, "
              f"window.softcath.view.tipScreen[1] - {tip0[1]}) > 20")
    shot = screenshot(page, tmp_path, "teleop_stick.png")
    check_picture(shot, page)
    # Released, the stick springs back to centre and the muscles vent.
    page.page.mouse.up()
    page.wait("window.softcath.state.stick !== null && window.softcath.state.stick[0] === 0 "
              "&& window.softcath.state.stick[1] === 0")
    page.wait("Math.max(...window.softcath.state.pressures_kpa) === 0")


def test_gamepad_drives_the_stick_and_button_b_vents(browser, server):
    httpx.post(server.url + "api/reset")
    p = Page(browser, server.url, GAMEPAD_SCRIPT)
    try:
        assert p.page.locator("#readout-pad").inner_text().startswith("gamepad: Test pad")
        p.js("window.__pad.axes[0] = 0.8; window.__pad.axes[1] = -0.5")  # right, up
        p.wait("window.softcath.state.stick && window.softcath.state.stick[0] === 410 && "
               "window.softcath.state.stick[1] === 256")
        p.wait("Math.max(...window.softcath.state.pressures_kpa) > 100")
        p.js("window.__pad.buttons[1].pressed = true")
        p.wait("window.softcath.state.estop === true")
        assert max(p.state()["pressures_kpa"]) == 0
    finally:
        p.close()
        httpx.post(server.url + "api/reset")


def test_estop_vents_everything(page, server, tmp_path):
    drag_stick(page, 0.2, 0.15)  # left and up, held there
    page.wait("Math.max(...window.softcath.state.measured_kpa) > 200")
    page.page.keyboard.press("Escape")
    # Everything vents although the stick is still held deflected.
    page.wait("window.softcath.state.estop === true")
    page.wait("Math.max(...window.softcath.state.measured_kpa) < 1")
    assert page.state()["stick"] != [0, 0]
    page.page.mouse.up()
    st = page.state()
    assert st["pressures_kpa"] == [0, 0, 0] and st["vent_reason"] == "operator"
    assert np.all(server.backend.read().setpoints_pa == 0)
    banner = page.page.locator("#banner")
    page.wait("!document.getElementById('banner').hidden")
    assert "E-STOP" in banner.inner_text()
    assert all(s == 0 for s, _ in gauge_values(page))
    screenshot(page, tmp_path, "teleop_estop.png")
    # The button does the same; Reset clears it.
    page.page.click("#btn-reset")
    page.wait("window.softcath.state.estop === false")
    page.page.click("#btn-estop")
    page.wait("window.softcath.state.estop === true")


def test_keyboard_arrows_move_the_stick(page):
    page.page.keyboard.down("ArrowLeft")
    page.wait("window.softcath.state.stick && window.softcath.state.stick[0] < -100")
    page.page.keyboard.up("ArrowLeft")
    page.page.wait_for_timeout(50)
    x = page.js("window.softcath.lastSent[0]")
    page.page.wait_for_timeout(300)
    assert page.js("window.softcath.lastSent[0]") == x  # it stays where it was left
    page.wait(f"window.softcath.state.stick[0] === {x}")
    page.page.keyboard.press(" ")
    page.wait("window.softcath.state.stick[0] === 0")


def test_touch_drags_the_stick(browser, server):
    # A finger on a touch screen: Chromium's own touch events, through CDP.
    httpx.post(server.url + "api/reset")
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, has_touch=True)
    try:
        page = ctx.new_page()
        page.goto(server.url)
        wait_for(lambda: page.evaluate("() => !!(window.softcath && window.softcath.state "
                                       "&& window.softcath.state.step >= 0)"))
        cdp = ctx.new_cdp_session(page)
        box = page.locator("#stick").bounding_box()
        x0, y0 = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        cdp.send("Input.dispatchTouchEvent", {"type": "touchStart",
                                              "touchPoints": [{"x": x0, "y": y0}]})
        for k in range(1, 11):  # slide the finger down and to the left
            cdp.send("Input.dispatchTouchEvent", {"type": "touchMove", "touchPoints": [
                {"x": x0 - k * box["width"] * 0.035, "y": y0 + k * box["height"] * 0.035}]})
        wait_for(lambda: (st := page.evaluate("() => window.softcath.state.stick"))
                 and st[0] < -150 and st[1] < -150)
        cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
        wait_for(lambda: page.evaluate("() => window.softcath.state.stick") == [0, 0])
    finally:
        ctx.close()
        httpx.post(server.url + "api/reset")


def test_front_view_click_sets_a_target(page):
    click_view(page.page, "#front", 0.5, 0.25)
    page.wait("window.softcath.state.stick === null && window.softcath.state.target_mm[1] > 5")
    st = page.state()
    assert abs(st["target_mm"][0]) < 1.0  # straight up the front view: +y


def test_3d_view_rotates_and_keeps_drawing(page):
    page.wait("window.softcath.view.tipScreen !== null")
    drag_stick(page, 0.9, 0.5, release=True)
    yaw0 = page.js("window.softcath.view.yaw")
    frames0 = page.js("window.softcath.framesDrawn")
    box = page.page.locator("#view3d").bounding_box()
    page.page.mouse.move(box["x"] + 200, box["y"] + 200)
    page.page.mouse.down()
    page.page.mouse.move(box["x"] + 350, box["y"] + 230, steps=5)
    page.page.mouse.up()
    assert abs(page.js("window.softcath.view.yaw") - yaw0) > 0.5
    page.wait(f"window.softcath.framesDrawn > {frames0 + 10}")


def test_link_lost_banner(page, server):
    server.backend.link_up = False
    try:
        page.wait("window.softcath.state.link === 'lost'")
        page.wait("document.getElementById('banner').textContent.includes('LOST')")
        assert page.page.locator("#chip-link").inner_text() == "link: lost"
    finally:
        server.backend.link_up = True
    page.wait("window.softcath.state.link === 'ok'")
    page.wait("document.getElementById('banner').hidden")


@pytest.mark.parametrize("status", [401, 403, 500])
def test_a_refused_http_estop_is_shown(page, status):
    # The HTTP fallback (the WebSocket down) used to drop any answer but a network error.
    page.page.route("**/api/estop", lambda route: route.fulfill(
        status=status, content_type="application/json",
        body='{"detail": "refused for the test"}'))
    assert page.js("window.softcath.post('/api/estop')") is False
    page.wait(f"document.getElementById('banner').textContent.includes('HTTP {status}')")
    assert "refused for the test" in page.page.locator("#banner").inner_text()


def test_a_sandboxed_frame_of_another_page_cannot_command(browser, server):
    # A sandboxed frame (or a data: or file: page) sends "Origin: null"; once that
    # passed as "no origin", any web page could clear the operator's E-stop this way.
    httpx.post(server.url + "api/estop")
    host = server.url.split("/")[2]
    frame = f"""<script>
      const report = m => parent.postMessage(m, "*");
      fetch("http://{host}/api/reset", {{method: "POST", mode: "no-cors"}})
        .then(() => report("fetch-done"), () => report("fetch-failed"));
      const ws = new WebSocket("ws://{host}/ws");
      ws.onopen = () => {{ report("ws-open"); ws.send(JSON.stringify({{type: "reset"}})); }};
      ws.onclose = () => report("ws-closed");
    </script>"""
    ctx = browser.new_context()
    try:
        pg = ctx.new_page()
        pg.set_content('<script>window.got = []; addEventListener("message", '
                       'e => window.got.push(e.data));</script>'
                       '<iframe sandbox="allow-scripts" srcdoc=""></iframe>')
        pg.locator("iframe").evaluate("(f, html) => { f.srcdoc = html; }", frame)
        wait_for(lambda: {"fetch-done", "ws-closed"} <= set(pg.evaluate("window.got"))
                 or "fetch-failed" in pg.evaluate("window.got"), timeout=15)
        got = pg.evaluate("window.got")
        assert "ws-open" not in got, got
        time_state = httpx.get(server.url + "api/state").json()
        assert time_state["estop"] is True  # the reset did not get through
    finally:
        ctx.close()
        httpx.post(server.url + "api/reset")


def test_server_gone_banner(browser):
    session = make_session(silence_s=5.0)
    with live_server(session) as srv:
        p = Page(browser, srv.url)
    try:
        p.wait("document.getElementById('banner').textContent.includes('No connection')")
        assert p.page.locator("#chip-ws").inner_text() == "server: disconnected"
    finally:
        p.close()


def test_token_page(browser):
    session = make_session(silence_s=5.0)
    with live_server(session, token="page-token-123") as srv:
        ctx = browser.new_context()
        try:
            denied = ctx.new_page()
            r = denied.goto(srv.url)
            assert r.status == 401
            p = ctx.new_page()
            p.goto(srv.url + "?token=page-token-123")
            wait_for(lambda: p.evaluate("() => !!(window.softcath && window.softcath.state "
                                        "&& window.softcath.state.step >= 0)"))
        finally:
            ctx.close()


# ---------------------------------------------------------------------- pictures

def screenshot(p: Page, tmp_path: Path, name: str) -> Path:
    """Save a screenshot; SOFTCATH_SCREENSHOTS=DIR keeps them for a person to look at."""
    folder = Path(os.environ.get("SOFTCATH_SCREENSHOTS", tmp_path))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    p.page.screenshot(path=str(path))
    return path


def check_picture(path: Path, p: Page):
    """The 3-D view shows the three muscles in their colours, the front view its hexagon."""
    from matplotlib.image import imread

    img = imread(str(path))[..., :3]  # PNG: floats 0..1
    box = p.page.locator("#view3d").bounding_box()
    view = img[int(box["y"]):int(box["y"] + box["height"]),
               int(box["x"]):int(box["x"] + box["width"])]
    colours = {"R": (0xe5, 0x48, 0x4d), "G": (0x30, 0xa4, 0x6c), "B": (0x3e, 0x8e, 0xf7)}
    for name, rgb in colours.items():
        d = np.abs(view - np.array(rgb) / 255.0).max(axis=-1)
        assert np.count_nonzero(d < 0.06) > 50, f"muscle {name} not drawn in the 3-D view"
    fbox = p.page.locator("#front").bounding_box()
    front = img[int(fbox["y"]):int(fbox["y"] + fbox["height"]),
                int(fbox["x"]):int(fbox["x"] + fbox["width"])]
    hexagon = np.abs(front - np.array([0x5f, 0x78, 0x96]) / 255.0).max(axis=-1) < 0.06
    assert np.count_nonzero(hexagon) > 100, "workspace hexagon not drawn"
    assert math.isfinite(float(view.std())) and view.std() > 0.02


def test_replay_on_the_page(browser, tmp_path):
    from softcath.app.replay import ReplaySession
    from softcath.store import Recorder
    from support.inverse import fake_solver

    path = tmp_path / "r.db"
    s = make_session()
    try:
        with Recorder(path, design=PAPER_PROTOTYPE, rate_hz=200.0) as rec:
            s.loop.set_stick(450, -200)
            for _ in range(400):  # 400 steps; times are the loop's own, about 1 ms apart
                rec.record(s.loop.step())
    finally:
        s.stop()
    session = ReplaySession(path, workspace_fn=lambda d: fake_solver().workspace)
    with live_server(session) as srv:
        p = Page(browser, srv.url)
        try:
            p.wait("!document.getElementById('replay').hidden")
            p.wait("document.getElementById('banner').textContent.includes('Replay of')")
            assert p.page.locator("#chip-backend").inner_text() == "back-end: replay:sim"
            st = p.state()
            assert st["mode"] == "replay" and st["stick"] == [450, -200]
            assert max(st["pressures_kpa"]) > 100
            # The stick and E-stop are disabled in a replay; Pause stops the play-head.
            assert p.js("getComputedStyle(document.getElementById('stick')).pointerEvents")\
                == "none"
            p.page.click("#rp-play")
            p.wait("window.softcath.state.replay.playing === false")
            p.wait("document.getElementById('rp-play').textContent === 'Play'")
            shot = screenshot(p, tmp_path, "teleop_replay.png")
            assert shot.stat().st_size > 10_000
            assert p.console_errors == []
        finally:
            p.close()


def test_a_stalled_recording_is_shown_on_the_page(browser, tmp_path):
    # A recorder that cannot write (here: another program holds the file's lock) keeps its
    # rows and retries; the page must say so instead of recording nothing in silence.
    import sqlite3

    from softcath.store import Recorder

    db = tmp_path / "live.db"
    recorder = Recorder(db, commit_interval_s=0.05)
    session = make_session(silence_s=5.0, recorder=recorder)
    with live_server(session) as srv:
        p = Page(browser, srv.url)
        try:
            p.wait("window.softcath.state.recording && "
                   "window.softcath.state.recording.state === 'ok'")
            assert p.page.locator("#chip-rec").inner_text().startswith("rec: ok")
            other = sqlite3.connect(db, timeout=5)
            other.execute("BEGIN EXCLUSIVE")
            try:
                p.wait("document.getElementById('chip-rec').textContent.includes('RETRYING')")
                p.wait("document.getElementById('banner').textContent.includes('RECORDING')")
                assert "locked" in p.page.locator("#banner").inner_text()
            finally:
                other.rollback()
                other.close()
            p.wait("window.softcath.state.recording.state === 'ok'")
            p.wait("document.getElementById('banner').hidden")
            assert p.console_errors == []
        finally:
            p.close()
    assert recorder.rows_dropped == 0
