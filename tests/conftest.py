"""Rules for the whole test run.

``make test`` installs everything the tests need (Debian packages, extras,
the firmware build) and sets ``SOFTCATH_NO_SKIP=1``: there, a test that skips
itself because a tool or package is missing is reported as a failure, so a
green run means every test ran. A plain ``pytest`` on a partial install
skips such tests with their reason: a test of an extra calls
``support.extras.need("plot")`` (or ``pytest.importorskip``) before it imports
the extra, and ``make test-core`` (scripts/test-core.sh, run by .ci/run) holds
the suite to that on a core-only install. A test module or test that still
stops on a missing extra (softcath's ``MissingExtraError``, or a
``ModuleNotFoundError`` of a module an extra provides) is reported as skipped
with the extra to install, not as an error; any other import error stays one.
"""

from __future__ import annotations

import os
import re

import pytest

from softcath.extras import EXTRAS, extra_for_module, missing_modules

#: Fixtures every test may ask for: ``browser`` (Debian's chromium; support/browser.py).
pytest_plugins = ["support.browser"]

_NO_SKIP = os.environ.get("SOFTCATH_NO_SKIP", "") not in ("", "0")


def _fail_skip(report) -> None:
    if _NO_SKIP and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = (f"skipped, but SOFTCATH_NO_SKIP=1 requires every test to run "
                           f"(make test installs what tests need): {reason}")


def _missing_extra(text: str) -> str | None:
    """The skip reason if ``text`` (a failure's report) is a missing optional extra, else None.

    Three forms: the library's MissingExtraError, a ModuleNotFoundError of a module an
    extra provides, and the command line's one line naming the extra to install (a
    command run by the test). Each counts only if that extra really is missing here.
    """
    m = re.search(r"ModuleNotFoundError: No module named '([\w.]+)'", text)
    if m:
        what, extra = m.group(1), extra_for_module(m.group(1))
    else:
        m = re.search(r"needs the optional packages? ([^\n;]*);[^\n]*?"
                      r"pip install 'softcath\[(\w+)\]'", text)
        what, extra = (m.group(1), m.group(2)) if m else ("", None)
    if extra in EXTRAS and missing_modules(extra):
        return f"needs the {extra} extra ({what} missing): pip install 'softcath[{extra}]'"
    return None


def _skip_missing_extra(report, path: str) -> None:
    if report.failed:
        reason = _missing_extra(str(report.longrepr))
        if reason:
            report.outcome = "skipped"
            report.longrepr = (path, 0, f"Skipped: {reason}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    _skip_missing_extra(report, str(item.path))
    _fail_skip(report)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    _skip_missing_extra(report, str(getattr(collector, "path", "")))
    _fail_skip(report)
