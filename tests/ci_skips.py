"""Under ``CI=true`` a skipped test fails the run: CI installs everything the suite needs (the
``[test]`` extra, a headless Chromium, see ``.ci/run``), so a skip there is a test that never ran,
e.g. a broken import turned into a silent ``importorskip``. The two hooks are imported by
``tests/conftest.py``; with pytest-xdist they run in the workers, whose reports carry the
failure back. Outside CI a skip stays a skip (a machine without a browser)."""

from __future__ import annotations

import os

import pytest


def skips_fail() -> bool:
    return os.environ.get("CI") == "true"


def _reason(longrepr) -> str:
    return str(longrepr[2]) if isinstance(longrepr, tuple) and len(longrepr) == 3 else str(longrepr)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if skips_fail() and report.skipped and not hasattr(report, "wasxfail"):
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true, where every test must run: {_reason(report.longrepr)}"


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector):
    outcome = yield
    report = outcome.get_result()
    if skips_fail() and report.skipped:
        report.outcome = "failed"
        report.longrepr = f"skipped under CI=true, where every test must run: {_reason(report.longrepr)}"
