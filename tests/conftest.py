"""Fixtures shared by every test: where the repository and ../shared (the real HoloLens and EyeNavGS traces) are;
and, under CI, no skip but the allowed ones (tests/needs.py)."""

from __future__ import annotations

from pathlib import Path

import pytest
from needs import ALLOWED_SKIPS, allowed_skip, in_ci, require

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_DIR = REPO_ROOT.parent / "shared"
HOLOLENS_DIR = SHARED_DIR / "traces" / "hololens"
EYENAVGS_DIR = SHARED_DIR / "traces" / "eyenavgs"
ANCHORS_DIR = SHARED_DIR / "anchors"
SHARED_HOW = "../shared beside the checkout provides it"


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    """Under CI a skip whose reason is not one of tests/needs.py's ALLOWED_SKIPS fails, with its reason: a skip
    there means the install is broken or a test skips for something CI has."""
    outcome = yield
    report = outcome.get_result()
    if not (in_ci() and report.skipped) or hasattr(report, "wasxfail"):
        return
    reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
    if allowed_skip(reason):
        return
    _fail(report, reason)


@pytest.hookimpl(hookwrapper=True)
def pytest_make_collect_report(collector: pytest.Collector):
    """The same rule for a whole module skipped while it is collected."""
    outcome = yield
    report = outcome.get_result()
    if in_ci() and report.skipped:
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else str(report.longrepr)
        if not allowed_skip(reason):
            _fail(report, reason)


def _fail(report: pytest.TestReport | pytest.CollectReport, reason: str) -> None:
    report.outcome = "failed"
    reason = reason.removeprefix("Skipped: ")
    report.longrepr = f"CI allows no skip for this reason: {reason} (allowed: {', '.join(ALLOWED_SKIPS)})"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def hololens_dir() -> Path:
    """The real HoloLens traces in ../shared/traces/hololens (read in place, never copied)."""
    require(HOLOLENS_DIR.is_dir(), f"the real HoloLens traces at {HOLOLENS_DIR}", SHARED_HOW)
    return HOLOLENS_DIR


@pytest.fixture(scope="session")
def eyenavgs_dir() -> Path:
    """The real EyeNavGS recordings (Meta Quest Pro) in ../shared/traces/eyenavgs: scene folders and
    scene_setting.csv (read in place, never copied)."""
    require(EYENAVGS_DIR.is_dir(), f"the real EyeNavGS recordings at {EYENAVGS_DIR}", SHARED_HOW)
    return EYENAVGS_DIR


@pytest.fixture(scope="session")
def anchors_dir() -> Path:
    """The published evaluation code's own results, in ../shared/anchors."""
    require(ANCHORS_DIR.is_dir(), f"the reference results at {ANCHORS_DIR}", SHARED_HOW)
    return ANCHORS_DIR
