"""The closed loop on the page in a real browser (Debian's chromium, Playwright).

The server runs ``softcath teleop --closed-loop``'s session: the real control
loop on the first-order pneumatics, the shipped inverse kinematics, and the
simulated endoscope camera of a device drawn 15 % away from the design. The
test closes the loop with the page's toggle, sees the camera image update,
clicks on it and sees the target go where it clicked.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
httpx = pytest.importorskip("httpx", reason="needs httpx (the dev extra)")
playwright = pytest.importorskip("playwright.sync_api")

from softcath import PAPER_PROTOTYPE  # noqa: E402
from softcath.app.closed_loop import ClosedLoopSpec  # noqa: E402
from softcath.app.session import TeleopSession  # noqa: E402
from softcath.hardware import FirstOrderBackend  # noqa: E402
from support.app import live_server  # noqa: E402
from support.browser import Page, click_view  # noqa: E402

pytestmark = pytest.mark.browser

#: A loaded shared machine renders slowly; these only bound a wait, they time nothing.
WAIT_S = 90.0


@pytest.fixture(scope="module")
def server():
    session = TeleopSession(PAPER_PROTOTYPE, FirstOrderBackend(PAPER_PROTOTYPE, 0.05),
                            backend_name="sim", silence_s=30.0,
                            closed_loop=ClosedLoopSpec(closed=False),
                            loop_kwargs={"pose": "slack"})
    session.start()  # the camera's process first: on a busy machine it takes a while
    with live_server(session) as srv:
        srv.session = session
        yield srv


def test_close_the_loop_watch_the_camera_and_click_a_target_on_it(browser, server):
    tab = Page(browser, server.url)
    page = tab.page

    def wait(expr):
        return tab.wait(expr, timeout=WAIT_S)

    try:
        wait("window.softcath.config && window.softcath.config.camera && "
             "window.softcath.state && window.softcath.state.servo")
        assert page.locator("#camera-panel").is_visible()
        assert page.locator("#btn-loop").inner_text() == "Close the loop"
        # the camera's image arrives and keeps coming
        wait("window.softcath.cameraImages >= 2")
        n0, f0 = page.evaluate("[window.softcath.cameraImages, window.softcath.cameraFrame]")
        wait(f"window.softcath.cameraImages >= {n0 + 3}")
        assert page.evaluate("window.softcath.cameraFrame") > f0
        # closed with the page's toggle
        page.click("#btn-loop")
        wait("window.softcath.state.servo.closed_loop === true")
        wait("document.getElementById('btn-loop').textContent === 'Open the loop'")
        # a click on the image where the camera sees (-5, 4) mm at the model's tip height
        u, v = server.session.servo.target_to_pixel([-5e-3, 4e-3])
        # (a slow camera's banner may move the image: the click is made until it is taken)
        size = page.evaluate("window.softcath.camera.size")
        click_view(page, "#camera", u / size[0], v / size[1], timeout=WAIT_S)
        pu, pv = page.evaluate("window.softcath.cameraTargetSent")
        # the pixel under the pointer: a click is rounded to a screen pixel (~1 image pixel)
        assert np.hypot(pu - u, pv - v) < 1.0
        # the target is the point the server sees at the pixel the page sent
        expected = server.session.servo.pixel_to_target_m(pu, pv) * 1e3
        wait(f"Math.hypot(window.softcath.state.target_mm[0] - {expected[0]}, "
             f"window.softcath.state.target_mm[1] - {expected[1]}) < 0.01")
        # within a screen pixel or so of the point aimed at (a pixel is ~0.3 mm at the tip)
        assert np.hypot(expected[0] + 5.0, expected[1] - 4.0) < 0.6
        # the target drawn on the image moves to the click
        wait(f"window.softcath.camera.meta.target_px && "
             f"Math.hypot(window.softcath.camera.meta.target_px[0] - {pu}, "
             f"window.softcath.camera.meta.target_px[1] - {pv}) < 0.5")
        # the line under the image says what the loop does and where the camera sees the tip
        wait("document.getElementById('readout-camera').textContent.startsWith('closed loop')")
        # the mark hidden: the banner says what the controller does
        server.session.servo.hide_marker(5.0)  # long enough for a slow camera's frames
        wait("window.softcath.state.servo.tracking === 'lost'")
        wait("document.getElementById('banner').textContent.startsWith('TRACKING LOST')")
        assert "tracking_lost" in tab.state()["flags"]
        wait("window.softcath.state.servo.tracking === 'ok'")
        # opened again with the toggle
        page.click("#btn-loop")
        wait("window.softcath.state.servo.closed_loop === false")
        assert tab.console_errors == []  # includes any content-security-policy violation
        port = server.port
        assert all(u.startswith(f"http://127.0.0.1:{port}/") or u.startswith(
            f"ws://127.0.0.1:{port}/") or u.startswith("data:") for u in tab.requests)
    finally:
        tab.close()
        httpx.post(server.url + "api/closed-loop", json={"on": False})
