"""Runs a GL check module in a fresh Python process per backend.

PYOPENGL_PLATFORM is read once at import, so EGL and OSMesa cannot share one process; this way the main test
process never loads GL at all. Check modules are not named test_*, so the main run never collects them.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from server.render.backend import probe_egl, probe_osmesa

REPO = Path(__file__).resolve().parents[2]


def require(backend: str) -> None:
    """Skip (saying why) when the native library for ``backend`` is absent on this machine."""
    problem = probe_egl() if backend == "egl" else probe_osmesa()
    if problem is not None:
        pytest.skip(f"{backend} is not usable here: {problem}")


def run_checks(module: Path, backend: str, timeout_s: float = 240.0) -> None:
    """Run pytest on ``module`` with VVCAST_TEST_BACKEND=``backend``; fail with its output unless all pass."""
    require(backend)
    env = dict(os.environ, VVCAST_TEST_BACKEND=backend)
    env.pop("PYOPENGL_PLATFORM", None)
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-x", str(module)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    if proc.returncode != 0:
        pytest.fail(f"{module.name} on {backend} failed:\n{proc.stdout[-6000:]}\n{proc.stderr[-3000:]}")
