"""What the browser tests share: Debian's chromium through Playwright, and a tab on the page.

The ``browser`` fixture (one chromium per test module) reaches every test
through ``pytest_plugins`` in tests/conftest.py; Playwright is imported only
when a test asks for it, so a run without the browser skips just those tests.
"""

from __future__ import annotations

import contextlib
import shutil

import pytest

__all__ = ["CHROMIUM_ARGS", "chromium_args", "chromium", "browser", "Page", "click_view"]

#: Debian's chromium with the flags it needs to run headless as root in a container
#: (no sandbox, no GPU, no background network traffic).
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]

#: The page has drawn its first state and read its configuration, and the views a click
#: aims at have stayed in place long enough to take a click (static/place.js).
READY = ("window.softcath && window.softcath.state && window.softcath.state.step >= 0 && "
         "window.softcath.config && window.softcath.settled()")


def chromium_args():
    """(executable, args) for Playwright, or skip when Debian's chromium is missing."""
    exe = shutil.which("chromium")
    if exe is None:
        pytest.skip("Debian's chromium is not installed (scripts/setup-system.sh installs it)")
    return exe, CHROMIUM_ARGS


@contextlib.contextmanager
def chromium():
    """Debian's chromium launched through Playwright (skip when either is missing)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    exe, args = chromium_args()
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=exe, args=args)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="module")
def browser():
    """One chromium for the tests of a module."""
    with chromium() as b:
        yield b


class Page:
    """One tab on the page at ``url``, with what it requested and logged; a context manager
    that closes the tab."""

    def __init__(self, browser, url, init_script=None, *, width=1280, height=800):
        self.context = browser.new_context(viewport={"width": width, "height": height})
        if init_script:
            self.context.add_init_script(init_script)
        self.page = self.context.new_page()
        self.requests: list[str] = []
        self.console_errors: list[str] = []
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("console", lambda m: m.type == "error" and self.console_errors.append(m.text))
        self.page.on("pageerror", lambda e: self.console_errors.append(str(e)))
        self.page.goto(url)
        self.wait(READY)

    def js(self, expr):
        return self.page.evaluate(expr)

    def state(self):
        return self.js("window.softcath.state")

    def wait(self, expr, timeout=10.0):
        """Poll a JS expression until truthy. (Playwright's wait_for_function polls with
        eval() inside the page, which the page's CSP rightly forbids.)"""
        from .app import wait_for

        return wait_for(lambda: self.page.evaluate(f"() => !!({expr})"), timeout=timeout,
                        interval=0.02)

    def close(self):
        self.context.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def click_view(page, selector, fx, fy, tries=5, timeout=10.0):
    """Click the view ``selector`` (the front view, the camera image) of a Playwright page
    at (fx, fy) of its box (0..1, y down) until the page takes the click.

    The page refuses a click on a view that has just moved (static/place.js): on a
    busy machine a banner comes and goes (CAMERA TOO SLOW, a stalled loop) and
    pushes the views down. The click is then made again where the view is.
    """
    from .app import wait_for

    def js(expr):
        return page.evaluate(f"() => ({expr})")

    for _ in range(tries):
        wait_for(lambda: js("window.softcath.settled()"), timeout=timeout)
        taken, refused = js("[window.softcath.clicksTaken, window.softcath.clicksRefused]")
        b = page.locator(selector).bounding_box()
        page.mouse.click(round(b["x"] + fx * b["width"]), round(b["y"] + fy * b["height"]))
        answered = (f"window.softcath.clicksTaken > {taken} || "
                    f"window.softcath.clicksRefused > {refused}")
        wait_for(lambda: js(answered), timeout=timeout)  # noqa: B023 (used at once)
        if js("window.softcath.clicksTaken") > taken:
            return
    raise AssertionError(f"the page refused {tries} clicks on {selector}: it kept moving")
