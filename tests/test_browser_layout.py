"""The page's layout in a real browser (Debian's chromium, Playwright): what fits on a
phone, where the knob is, what is drawn where a clamped target lands, what the link
chip says when the server is gone, and what a click or a drag does when a banner
pushes the page down under the pointer."""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

pytest.importorskip("fastapi", reason="needs the web extra: pip install 'softcath[web]'")
httpx = pytest.importorskip("httpx", reason="needs httpx (the dev extra)")
playwright = pytest.importorskip("playwright.sync_api")

from support.app import live_server, make_session, wait_for  # noqa: E402
from support.browser import Page, click_view  # noqa: E402

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def server():
    with live_server(make_session(silence_s=30.0)) as srv:
        yield srv


@contextlib.contextmanager
def open_page(browser, server, width=1280, height=800):
    """A tab on the reset server (Playwright's page), closed after the block."""
    httpx.post(server.url + "api/reset")
    with Page(browser, server.url, width=width, height=height) as p:
        yield p.page


def box(page, selector):
    return page.locator(selector).bounding_box()


def centre(b):
    return b["x"] + b["width"] / 2, b["y"] + b["height"] / 2


def test_phone_shows_stick_and_gauges_above_the_fold(browser, server):
    with open_page(browser, server, 375, 667) as page:  # an iPhone SE-sized screen
        for sel in ("#stick", "#gauges", "#btn-estop", "#view3d"):
            b = box(page, sel)
            assert b["y"] >= 0 and b["y"] + b["height"] <= 667, (sel, b)
            assert b["x"] >= 0 and b["x"] + b["width"] <= 375, (sel, b)
        assert box(page, "#stick")["width"] > 120  # still big enough for a thumb
        # With the E-stop banner up too (it pushes the page down).
        page.keyboard.press("Escape")
        wait_for(lambda: page.locator("#banner").is_visible())
        b = box(page, "#gauges")
        assert b["y"] + b["height"] <= 667, b


def test_arrow_keys_move_the_knob_not_only_the_ghost(browser, server):
    with open_page(browser, server) as page:
        pad = box(page, "#stick")
        page.keyboard.down("ArrowRight")
        wait_for(lambda: page.evaluate("() => window.softcath.lastSent && "
                                       "window.softcath.lastSent[0] > 300"))
        page.keyboard.up("ArrowRight")
        kx, ky = centre(box(page, "#stick-knob"))
        px, py = centre(pad)
        x = page.evaluate("() => window.softcath.lastSent[0]")
        # The knob sits where the keys put the stick: x / 512 of its travel (39 % of the pad).
        assert kx - px == pytest.approx(x / 512 * 0.39 * pad["width"], abs=2)
        assert ky == pytest.approx(py, abs=1)


def press_stick(page):
    """The mouse pressed at the stick pad's centre: the pad's box and that centre."""
    pad = box(page, "#stick")
    cx, cy = centre(pad)
    page.mouse.move(cx, cy)
    page.mouse.down()
    return pad, cx, cy


def test_knob_at_full_deflection_stays_on_its_pad(browser, server):
    with open_page(browser, server) as page:
        pad, _, _ = press_stick(page)
        page.mouse.move(pad["x"] + pad["width"] + 40, pad["y"] + pad["height"] + 40, steps=8)
        wait_for(lambda: page.evaluate("() => window.softcath.lastSent && "
                                       "window.softcath.lastSent[0] === 512 && "
                                       "window.softcath.lastSent[1] === -512"))
        knob = box(page, "#stick-knob")
        assert knob["x"] >= pad["x"] - 0.5 and knob["y"] >= pad["y"] - 0.5
        assert knob["x"] + knob["width"] <= pad["x"] + pad["width"] + 0.5
        assert knob["y"] + knob["height"] <= pad["y"] + pad["height"] + 0.5
        page.mouse.up()


def _distance_to_polygon(q, poly) -> float:
    a = np.asarray(poly, float)
    b = np.roll(a, -1, axis=0)
    a, b = a[np.any(a != b, axis=1)], b[np.any(a != b, axis=1)]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", q - a, ab) / np.einsum("ij,ij->i", ab, ab), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - q, axis=1)))


def test_clamped_target_lands_on_the_drawn_outline(browser, server):
    with open_page(browser, server) as page:
        ws = httpx.get(server.url + "api/workspace").json()
        outline = ws["outline_mm"]
        for fx, fy in ((0.97, 0.5), (0.5, 0.97), (0.05, 0.1)):  # well outside, three sides
            click_view(page, "#front", fx, fy)
            st = wait_for(lambda: (s := page.evaluate("() => window.softcath.state"))
                          ["clamped"] and s["stick"] is None and s)
            reached = np.array(st["reached_mm"])
            # On the outline the page draws (drawn to 1 um; the pair tables hold the
            # model to 0.00023 mm). The straight hexagon misses it by up to ~0.3 mm here.
            assert _distance_to_polygon(reached, outline) < 0.01
            httpx.post(server.url + "api/reset")


def test_link_chip_not_left_ok_when_the_server_is_gone(browser):
    with live_server(make_session(silence_s=5.0)) as srv:
        p = Page(browser, srv.url)
        page = p.page
        assert page.locator("#chip-link").inner_text() == "link: ok"
    with p:
        wait_for(lambda: page.locator("#chip-ws").inner_text() == "server: disconnected")
        chip = page.locator("#chip-link")
        assert chip.inner_text() == "link: unknown"
        assert "bad" in chip.get_attribute("class")


def test_3d_axes_are_not_in_the_muscles_colours(browser, server):
    with open_page(browser, server) as page:
        wait_for(lambda: page.evaluate("() => window.softcath.framesDrawn > 5"))
        # The colour of the canvas along the x and y axes, 60-80 % of the way out (the
        # grid lines and muscles are elsewhere there): neutral grey, not red or green.
        colours = page.evaluate("""() => {
          const v = window.softcath.view, c = document.getElementById('view3d');
          const ctx = c.getContext('2d'), R = (v.design ? v.design.backbone_length_mm : 45) * 0.75;
          const out = [];
          for (const dir of [[1, 0], [0, 1]]) {
            let best = [0, 0, 0], sat = -1;
            for (let f = 0.6; f <= 0.8; f += 0.02) {
              const p = v.project([dir[0] * R * f, dir[1] * R * f, 0]);
              const d = ctx.getImageData(Math.round(p[0]), Math.round(p[1]), 1, 1).data;
              const s = Math.max(d[0], d[1], d[2]);
              if (s > sat) { sat = s; best = [d[0], d[1], d[2]]; }
            }
            out.push(best);
          }
          return out;
        }""")
        for r, g, b in colours:
            assert max(r, g, b) > 80  # the axis was found
            assert max(r, g, b) - min(r, g, b) < 40, (r, g, b)  # grey: not #a33 / #3a3


#: Shows a message in the banner, which pushes everything below it down (what an
#: E-stop, a lost mark or a slow camera does), as the page itself would.
PUSH_DOWN = """
  const b = document.getElementById('banner');
  b.hidden = false; b.className = 'banner warn'; b.textContent = 'a message above the views';
"""


def test_a_click_on_a_view_that_was_just_pushed_sets_no_target(browser, server):
    with open_page(browser, server) as page:
        top = box(page, "#front")["y"]
        # the push and the click in one task: the press comes within the settling time
        out = page.evaluate("() => {" + PUSH_DOWN + """
          const c = document.getElementById('front'), r = c.getBoundingClientRect();
          const at = {bubbles: true, clientX: r.left + r.width / 2, clientY: r.top + r.height / 4};
          c.dispatchEvent(new PointerEvent('pointerdown', at));
          c.dispatchEvent(new PointerEvent('pointerup', at));
          c.dispatchEvent(new MouseEvent('click', at));
          return [r.top, window.softcath.clicksRefused];
        }""")
        assert out[0] > top + 10  # the banner did push the view down
        assert out[1] == 1
        assert "moved as you clicked" in page.locator("#banner").inner_text()
        # a few states later the target is still the reset's centre (the click was at +y)
        n = page.evaluate("() => window.softcath.statesReceived")
        wait_for(lambda: page.evaluate("() => window.softcath.statesReceived") > n + 5)
        st = page.evaluate("() => window.softcath.state")
        assert st["target_mm"] == [0, 0], st
        # once the view has stayed in place, the same click sets the target
        wait_for(lambda: page.evaluate("() => window.softcath.settled()"))
        click_view(page, "#front", 0.5, 0.25)
        st = wait_for(lambda: (s := page.evaluate("() => window.softcath.state"))
                      ["target_mm"][1] > 5 and s)
        assert st["target_mm"][1] > 5 and abs(st["target_mm"][0]) < 1.0


def test_a_banner_under_a_held_stick_does_not_make_it_jump(browser, server):
    with open_page(browser, server) as page:
        pad, cx, cy = press_stick(page)
        x0, y0 = cx + 0.2 * pad["width"], cy - 0.2 * pad["height"]
        page.mouse.move(x0, y0, steps=4)
        sent = page.evaluate("() => window.softcath.lastSent")
        assert sent[0] > 100 and sent[1] > 100
        # an E-stop from elsewhere (the HTTP route): its banner stays up and pushes the pad
        # down under the held finger
        httpx.post(server.url + "api/estop")
        wait_for(lambda: page.locator("#banner").is_visible())
        assert box(page, "#stick")["y"] > pad["y"] + 10
        page.mouse.move(x0 + 1, y0)  # the finger hardly moves
        wait_for(lambda: page.evaluate("() => window.softcath.lastSent[0]") != sent[0])
        now = page.evaluate("() => window.softcath.lastSent")
        # one pixel of a ~200 px pad is ~7 stick units; the push (tens of pixels) is not seen
        assert now[1] == sent[1] and 0 < now[0] - sent[0] < 20, (sent, now)
        page.mouse.up()
