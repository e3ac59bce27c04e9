"""Fixtures shared by every test: where the repository and ../shared (the real HoloLens and EyeNavGS traces) are."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_DIR = REPO_ROOT.parent / "shared"
HOLOLENS_DIR = SHARED_DIR / "traces" / "hololens"
EYENAVGS_DIR = SHARED_DIR / "traces" / "eyenavgs"
ANCHORS_DIR = SHARED_DIR / "anchors"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO_ROOT


@pytest.fixture(scope="session")
def hololens_dir() -> Path:
    """The real HoloLens traces in ../shared/traces/hololens (read in place, never copied)."""
    if not HOLOLENS_DIR.is_dir():
        pytest.skip(f"the real HoloLens traces are not at {HOLOLENS_DIR} (../shared is absent on this machine)")
    return HOLOLENS_DIR


@pytest.fixture(scope="session")
def eyenavgs_dir() -> Path:
    """The real EyeNavGS recordings (Meta Quest Pro) in ../shared/traces/eyenavgs: scene folders and
    scene_setting.csv (read in place, never copied)."""
    if not EYENAVGS_DIR.is_dir():
        pytest.skip(f"the real EyeNavGS recordings are not at {EYENAVGS_DIR} (../shared is absent on this machine)")
    return EYENAVGS_DIR


@pytest.fixture(scope="session")
def anchors_dir() -> Path:
    """The published evaluation code's own results, in ../shared/anchors."""
    if not ANCHORS_DIR.is_dir():
        pytest.skip(f"the reference results are not at {ANCHORS_DIR} (../shared is absent on this machine)")
    return ANCHORS_DIR
