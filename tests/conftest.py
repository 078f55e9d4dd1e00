"""Rules for the whole test run.

``make test`` installs everything the tests need (Debian packages, extras,
the firmware build) and sets ``SOFTCATH_NO_SKIP=1``: there, a test that skips
itself because a tool or package is missing is reported as a failure, so a
green run means every test ran. A plain ``pytest`` on a partial install
skips such tests with their reason: a test of an extra calls
``support.extras.need("plot")`` (or ``pytest.importorskip``) before it imports
the extra, and ``make test-core`` (scripts/test-core.sh, run by .ci/run) holds
the suite to that on a core-only install.
"""

from __future__ import annotations

import os

import pytest

_NO_SKIP = os.environ.get("SOFTCATH_NO_SKIP", "") not in ("", "0")


def _fail_skip(report) -> None:
    if _NO_SKIP and report.skipped and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = (f"skipped, but SOFTCATH_NO_SKIP=1 requires every test to run "
                           f"(make test installs what tests need): {reason}")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    _fail_skip(outcome.get_result())


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    _fail_skip(outcome.get_result())
