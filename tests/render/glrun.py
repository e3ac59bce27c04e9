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
from needs import require as require_part

from server.render.backend import probe_egl, probe_osmesa

REPO = Path(__file__).resolve().parents[2]


def require(backend: str) -> None:
    """Skip (saying why; under CI fail) when the native library for ``backend`` is not usable on this machine."""
    problem = probe_egl() if backend == "egl" else probe_osmesa()
    require_part(
        problem is None, f"a usable {backend} ({problem})", "scripts/install.sh installs Mesa's EGL and OSMesa"
    )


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
